"""The controller in this process: registry, parameters, bit-identity with the
Rust run, model files, errors and threads."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest

import sac
from conftest import REPO, actions_digest, paper_case


def test_the_registry_lists_every_model_with_its_states_controls_and_presets():
    names = [m.name for m in sac.models()]
    for expected in ["cart-pendulum", "cart-pendulum-reduced", "pendubot", "acrobot", "slip", "walker"]:
        assert expected in names
    cp = sac.model("cart-pendulum")
    assert cp.nx == 4 and cp.nu == 1 and not cp.hybrid
    assert [s["name"] for s in cp.states][0] == "theta"
    assert cp.states[0]["angle"] is True
    assert cp.controls[0]["min"] < 0 < cp.controls[0]["max"]
    assert "paper-10hz" in cp.presets
    assert cp.origin == "built-in"
    assert sac.model("slip").hybrid
    assert "Model(" in repr(cp)


def test_parameters_are_the_dotted_keys_and_overrides_take_effect():
    p = sac.model("cart-pendulum").parameters("paper-10hz", {"sac.horizon": 1.25, "cost.r": [0.5]})
    assert p["sac.horizon"] == 1.25
    assert p["cost.r"] == [0.5]
    ctl = sac.Controller("cart-pendulum", "paper-10hz", {"sac.horizon": 1.25})
    assert ctl.parameters["sac.horizon"] == 1.25
    assert ctl.sample_time == p["sac.sample_time"]
    # A matrix given as a 2-D array is read row-major, like every other client.
    q = np.diag([200.0, 0.0, 0.0, 50.0])
    p2 = sac.model("cart-pendulum").parameters("paper-10hz", {"cost.q": q})
    assert p2["cost.q"] == list(q.ravel())


def test_cp_1khz_in_python_gives_the_rust_runs_actions_bit_for_bit():
    row = paper_case("cp-1khz")
    ctl = sac.Controller("cart-pendulum-reduced", "paper-1khz")
    plant = sac.Plant("cart-pendulum-reduced", "paper-1khz", metric_q=[1000.0, 10.0], metric_r=[0.3])
    run = sac.simulate(ctl, plant, 10.0)
    assert len(run.actions) == row["steps"] == 10000
    assert actions_digest(run.actions) == row["actions_digest"]
    # The same loop, the same plant: the same cost.
    assert run.metric == pytest.approx(row["cost"], rel=1e-12)
    assert abs(math.remainder(run.x[-1][0], 2 * math.pi)) < 0.05


def test_an_action_carries_the_wire_fields():
    ctl = sac.Controller("cart-pendulum-reduced", "paper-1khz")
    a = ctl.step(0.0, ctl.x0)
    assert a.status == "applied"
    assert a.u.shape == (1,) and abs(a.u[0]) <= 25.0
    assert a.lambda_ > 0 and a.start == pytest.approx(a.tau - a.lambda_ / 2)
    assert a.j_pred < a.j_init
    assert a.dj_dlambda < 0
    assert a.compute_us > 0 and a.iterations >= 1
    assert a.seq is None
    # The action is in the controller's schedule.
    assert ctl.control(a.start + 1e-9)[0] == a.u[0]
    (start, end, u) = ctl.schedule()[0]
    assert start == a.start and end == a.end and u[0] == a.u[0]


def test_each_bad_input_raises_its_own_class():
    with pytest.raises(sac.UnknownModel) as e:
        sac.Controller("no-such-model")
    assert e.value.code == "unknown_model" and isinstance(e.value, LookupError)
    with pytest.raises(sac.UnknownPreset):
        sac.Controller("cart-pendulum", "no-such-preset")
    with pytest.raises(sac.ParameterError) as e:
        sac.Controller("cart-pendulum", overrides={"sac.no_such_key": 1.0})
    assert e.value.field == "sac.no_such_key" and isinstance(e.value, ValueError)
    with pytest.raises(sac.ParameterError) as e:
        sac.Controller("cart-pendulum", overrides={"cost.q": [1.0, 2.0]})
    assert e.value.field == "cost.q"
    with pytest.raises(sac.ParameterError):
        sac.Controller("cart-pendulum", overrides={"sac.horizon": -1.0})
    with pytest.raises(sac.ParameterError):
        sac.Controller("cart-pendulum", overrides={"sac.horizon": object()})
    ctl = sac.Controller("cart-pendulum")
    with pytest.raises(sac.DimensionError):
        ctl.step(0.0, [0.0, 0.0])
    with pytest.raises(sac.DimensionError):
        ctl.step(0.0, "abcd")
    with pytest.raises(sac.DimensionError):
        ctl.step(0.0, [0.0] * 4, q=7)
    with pytest.raises(sac.NonFiniteState):
        ctl.step(0.0, [float("nan"), 0.0, 0.0, 0.0])
    with pytest.raises(sac.NonFiniteState):
        ctl.step(float("inf"), [0.0] * 4)
    with pytest.raises(sac.StepError):
        ctl.step(1e300, [0.0] * 4)
    with pytest.raises(sac.ParameterError):
        ctl.set_t_calc(-1.0)
    plant = sac.Plant("cart-pendulum")
    with pytest.raises(sac.DimensionError):
        plant.advance(0.1, u=[1.0, 2.0])
    with pytest.raises(TypeError):
        plant.advance(0.1, ctl, u=[1.0])
    with pytest.raises(sac.DimensionError):
        plant.advance(0.1, sac.Controller("cart-pendulum-reduced"))
    with pytest.raises(sac.ModelFileError) as e:
        sac.load_model('{ name: "x", states: [ }')
    assert e.value.code is not None and "line" in str(e.value)
    # Every class is a SacError.
    for cls in [sac.ParameterError, sac.UnknownModel, sac.DimensionError, sac.NonFiniteState, sac.StepError,
                sac.ModelFileError, sac.Rejected, sac.Timeout, sac.NoServer, sac.ServerGone, sac.ClientError]:
        assert issubclass(cls, sac.SacError)
    # A controller that raised keeps working.
    assert ctl.step(0.0, [math.pi, 0.0, 0.0, 0.0]).status in ("applied", "deferred", "no_improvement")


def test_a_model_file_swings_up_in_process():
    m = sac.load_model_file(REPO / "examples" / "models" / "pendulum.json5")
    assert m.name == "pendulum" and m.origin.startswith("file ")
    assert m.presets[0] == "swing-up"
    ctl = sac.Controller(m, "swing-up")
    plant = sac.Plant(m, "swing-up")
    run = sac.simulate(ctl, plant, 8.0)
    assert abs(math.remainder(run.x[-1][0], 2 * math.pi)) < 0.2, run.x[-1]
    # The same text loaded twice steps the same bits.
    text = (REPO / "examples" / "models" / "pendulum.json5").read_text()
    a = sac.Controller(sac.load_model(text), "swing-up").step(0.0, [3.0, 0.0])
    b = sac.Controller(m, "swing-up").step(0.0, [3.0, 0.0])
    assert a.u[0] == b.u[0] and a.tau == b.tau


def test_the_plant_integrates_a_constant_control_and_reports_its_nodes():
    plant = sac.Plant("cart-pendulum", "paper-10hz")
    x0 = plant.x
    x1 = plant.advance(0.1, u=[1.0])
    assert plant.t == pytest.approx(0.1)
    assert not np.array_equal(x0, x1)
    t, x, u = plant.last_nodes()
    assert x.shape == (len(t), 4) and u.shape == (len(t), 1)
    assert np.all(u == 1.0)
    plant.set_state(0.0, [0.0, 0.0, 0.0, 0.0])
    assert np.all(plant.x == 0.0)


def test_threads_step_separate_controllers_at_once_with_the_same_results():
    def run(out, k):
        ctl = sac.Controller("pendubot")
        plant = sac.Plant("pendubot")
        out[k] = actions_digest(sac.simulate(ctl, plant, 1.0).actions)

    alone = {}
    run(alone, 0)
    together = {}
    threads = [threading.Thread(target=run, args=(together, k)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert together == {0: alone[0], 1: alone[0], 2: alone[0]}


def test_one_controller_used_from_two_threads_at_once_is_refused_not_corrupted():
    ctl = sac.Controller("slip")
    errors = []

    def hammer():
        for _ in range(20):
            try:
                ctl.step(0.0, ctl.x0)
            except RuntimeError as e:  # PyO3's "Already borrowed"
                errors.append(e)

    threads = [threading.Thread(target=hammer) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # Whatever interleaving happened, the controller still steps.
    assert ctl.step(0.0, ctl.x0).status in ("applied", "deferred", "no_improvement", "no_descent")


def test_help_explains_the_arguments():
    assert "overrides" in sac.Controller.__doc__
    assert "GIL" in sac.Controller.__doc__
    assert "schedule" in sac.Plant.advance.__doc__
    assert Path(sac.__file__).with_name("_sac.pyi").exists()
    assert Path(sac.__file__).with_name("py.typed").exists()


def test_reprs_show_what_they_hold():
    ctl = sac.Controller("cart-pendulum")
    assert repr(ctl) == 'Controller("cart-pendulum", preset="paper-10hz", nx=4, nu=1)'
    assert repr(sac.Plant("cart-pendulum")).startswith("Plant(t=0")
    assert "status=" in repr(ctl.step(0.0, ctl.x0))
