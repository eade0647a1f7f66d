"""Sequential Action Control (Ansari and Murphey) for Python.

SAC computes, at every sample, one control action (u, λ, τ) in closed form: a
nominal prediction, its adjoint, the schedule of optimal infinitesimal
actions, the best time to act, saturation and a line search for the duration.
This package is the Rust implementation behind a Python API:

In process:
    sac.models(), sac.model(name)      the model registry (states, controls,
                                       parameters, presets)
    sac.load_model(text)               a model of your own from a model file
    sac.Controller(model, preset, overrides)
                                       .step(t, x) -> sac.Action
    sac.Plant(model, preset, overrides)
                                       .advance(t_end, controller)
    sac.simulate(controller, plant, duration)
                                       the closed loop paper-cases runs

Over the network (a client of the `sacd` daemon, through the Rust SDK):
    sac.Client(endpoint)               .create(model, ...) -> sac.Session
    sac.Session                        .step(t, x) (lockstep), .publish(t, x),
                                       .actions(), .on_action(callback),
                                       .update({...}), .status(), .close()
    sac.Gateway                        client.gateway(server): many sessions'
                                       states in one message (.add(session),
                                       .publish([(plant, t, x), ...]),
                                       .next_events()), their actions batched
    sac.ActionSchedule(nu)             which control applies at time t

Parameters everywhere are the dotted keys every SAC tool takes:
"sac.horizon", "sac.sample_time", "cost.q", "params.m", ... (see
`Model.parameters()`). Errors are `sac.SacError` subclasses (see `sac._errors`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, List, Optional

import numpy as np

from ._errors import (
    ClientError,
    DimensionError,
    ModelFileError,
    NonFiniteState,
    NoServer,
    ParameterError,
    Rejected,
    SacError,
    ServerGone,
    StepError,
    Timeout,
    UnknownModel,
    UnknownPreset,
)
from ._sac import (
    PROTOCOL_VERSION,
    Action,
    ActionIterator,
    ActionSchedule,
    Client,
    Controller,
    Gateway,
    Listener,
    Model,
    Plant,
    Session,
    __version__,
    load_model,
    load_model_file,
    model,
    models,
)


@dataclass
class Run:
    """A closed-loop run: the state at every sample and every step's action."""

    t: np.ndarray
    """Sample times, (k + 1,): 0, t_s, 2 t_s, ..."""
    x: np.ndarray
    """The plant's state at each sample, (k + 1, n)."""
    u: np.ndarray
    """The control the plant applied at the start of each sample interval, (k, m)."""
    actions: List[Action] = field(default_factory=list)
    """Every step's action, in order."""
    metric: float = 0.0
    """The plant's integrated metric at the end."""


def simulate(
    controller: Controller,
    plant: Plant,
    duration: float,
    *,
    on_step: Optional[Callable[[int, Action], None]] = None,
) -> Run:
    """Runs `controller` on `plant` for `duration` seconds of plant time.

    At sample k (t = k * t_s, never an accumulated sum, so long runs do not
    drift) the controller steps from the plant's state, then the plant
    integrates to (k + 1) * t_s under what the controller has committed. This
    is the loop `paper-cases` runs, so the same model, preset and duration
    give the same actions bit for bit. `on_step(k, action)` is called after
    each step.
    """
    ts = controller.sample_time
    steps = int(round(duration / ts))
    n, m = plant.nx, plant.nu
    t = np.empty(steps + 1)
    x = np.empty((steps + 1, n))
    u = np.empty((steps, m))
    t[0], x[0] = plant.t, plant.x
    actions = []
    for k in range(steps):
        t0 = k * ts
        a = controller.step(t0, x[k], plant.q)
        actions.append(a)
        if on_step is not None:
            on_step(k, a)
        u[k] = controller.control(t0)
        x[k + 1] = plant.advance((k + 1) * ts, controller)
        t[k + 1] = plant.t
    return Run(t=t, x=x, u=u, actions=actions, metric=plant.metric)


__all__ = [
    "PROTOCOL_VERSION",
    "Action",
    "ActionIterator",
    "ActionSchedule",
    "Client",
    "ClientError",
    "Controller",
    "DimensionError",
    "Gateway",
    "Listener",
    "Model",
    "ModelFileError",
    "NoServer",
    "NonFiniteState",
    "ParameterError",
    "Plant",
    "Rejected",
    "Run",
    "SacError",
    "ServerGone",
    "Session",
    "StepError",
    "Timeout",
    "UnknownModel",
    "UnknownPreset",
    "__version__",
    "load_model",
    "load_model_file",
    "model",
    "models",
    "simulate",
]
