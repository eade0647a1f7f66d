"""A client of a real sacd child process over Zenoh on loopback."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

import sac
from conftest import REPO, Daemon, actions_digest, free_port, paper_case, wait_until


def test_lockstep_through_sacd_gives_the_rust_runs_actions_bit_for_bit(daemon):
    row = paper_case("cp-1khz")
    with daemon.client() as client:
        # A lockstep session never adapts t_calc to the measured latency.
        s = client.create("cart-pendulum-reduced", "paper-1khz", clock="lockstep")
        assert s.nx == 2 and s.nu == 1 and s.server == daemon.id
        assert s.parameters["server.adapt_t_calc"] is False
        assert s.parameters["sac.sample_time"] == 0.001
        plant = sac.Plant("cart-pendulum-reduced", "paper-1khz", metric_q=[1000.0, 10.0], metric_r=[0.3])
        schedule = sac.ActionSchedule(s.nu)
        ts, actions = 0.001, []
        for k in range(10000):
            t = k * ts
            a = s.step(t, plant.x, plant.q)
            assert a.seq == k + 1 and a.t0 == t
            schedule.insert(a, t)
            actions.append(a)
            plant.advance((k + 1) * ts, schedule=schedule)
            schedule.prune_before(t)
        assert actions_digest(actions) == row["actions_digest"]
        assert plant.metric == pytest.approx(row["cost"], rel=1e-12)
        lat = s.latency()
        assert lat["count"] > 0 and lat["p50"] > 0
        st = s.status()
        assert st["session"] == s.id and st["counters"]["states"] >= 10000
        s.close()
        s.close()  # closing twice does nothing


def test_the_clock_is_checked_and_a_lockstep_session_refuses_to_adapt(daemon):
    with daemon.client() as client:
        with pytest.raises(ValueError):
            client.create("cart-pendulum", "paper-10hz", clock="wall")
        with pytest.raises(sac.ParameterError) as e:
            client.create("cart-pendulum", "paper-10hz", {"server.adapt_t_calc": True}, clock="lockstep")
        assert e.value.field == "server.adapt_t_calc"
        with client.create("cart-pendulum", "paper-10hz", clock="real_time") as s:
            assert s.parameters["server.adapt_t_calc"] is True
            a = s.step(0.0, np.array([0.0, np.pi, 0.0, 0.0]), 0)
            # τ_m, the time eq. 17 chose, travels beside the window.
            assert a.tau_m == a.tau_m and a.t0 <= a.tau_m


def test_models_servers_sessions_update_and_status_read_as_dicts(daemon):
    with daemon.client() as client:
        names = [m["name"] for m in client.models()]
        assert "cart-pendulum" in names
        (server,) = client.servers()
        assert server["server"] == daemon.id
        with client.create("cart-pendulum", "paper-10hz") as s:
            listing = client.sessions()
            assert any(x["session"] == s.id for srv in listing for x in srv["sessions"])
            p = s.update({"sac.horizon": 1.1})
            assert p["sac.horizon"] == 1.1
            assert client.session_status(s.id)["session"] == s.id


def test_each_refusal_raises_its_own_class(daemon):
    with daemon.client() as client:
        with pytest.raises(sac.UnknownModel) as e:
            client.create("no-such-model")
        assert e.value.code == "unknown_model"
        with pytest.raises(sac.UnknownPreset):
            client.create("cart-pendulum", "no-such-preset")
        with pytest.raises(sac.ParameterError) as e:
            client.create("cart-pendulum", overrides={"cost.q": [1.0]})
        assert e.value.code == "invalid_params" and e.value.field == "cost.q"
        with pytest.raises(sac.ModelFileError) as e:
            client.create("broken", model_text='{ name: "broken" ')
        assert e.value.code == "bad_model"
        s = client.create("cart-pendulum")
        with pytest.raises(sac.DimensionError):
            s.step(0.0, [0.0])
        with pytest.raises(sac.NonFiniteState):
            s.step(0.0, [float("nan"), 0.0, 0.0, 0.0])
        with pytest.raises(sac.Timeout):
            s.next_action(timeout=0.2)
        with pytest.raises(sac.ParameterError):
            s.update({"sac.horizon": -1.0})
        # After all that the session still answers.
        assert s.step(0.0, [3.0, 0.0, 0.0, 0.0]).seq is not None
        s.close()
        with pytest.raises(sac.ClientError):
            s.step(0.0, [3.0, 0.0, 0.0, 0.0])


def test_no_server_is_a_clear_error():
    port = free_port()
    with sac.Client(f"tcp/127.0.0.1:{port}", namespace="py-nobody") as client:
        t0 = time.monotonic()
        with pytest.raises(sac.NoServer):
            client.wait_for_server(timeout=0.5)
        assert time.monotonic() - t0 < 5.0
    with pytest.raises(sac.ParameterError):
        sac.Client(mode="router")


def test_a_model_file_sent_inline_swings_up_through_sacd(daemon):
    text = (REPO / "examples" / "models" / "pendulum.json5").read_text()
    with daemon.client() as client:
        s = client.create("pendulum", "swing-up", {"server.adapt_t_calc": False}, model_text=text)
        local = sac.Controller(sac.load_model(text), "swing-up")
        plant = sac.Plant(sac.load_model(text), "swing-up")
        for k in range(50):
            t = k * 0.02
            remote = s.step(t, plant.x)
            mine = local.step(t, plant.x)
            assert remote.status == mine.status
            if mine.u is not None:
                assert remote.u[0] == mine.u[0] and remote.tau == mine.tau
            plant.advance((k + 1) * 0.02, local)
        s.close()


def test_streaming_with_an_iterator_and_a_callback(daemon):
    with daemon.client() as client:
        # A callback, called from the package's thread: one state at a time
        # (states faster than the sample time would be skipped, newest wins).
        s = client.create("cart-pendulum", "paper-10hz")
        got = []
        listener = s.on_action(got.append)
        seqs = []
        for k in range(5):
            seqs.append(s.publish(0.1 * k, [3.0, 0.0, 0.0, 0.0]))
            wait_until(lambda: len(got) > k, 10.0, f"the action answering state {k}")
        listener.stop()
        assert not listener.running and listener.error is None
        assert [a.seq for a in got] == seqs
        s.close()
        # An iterator, while another thread publishes.
        s = client.create("cart-pendulum", "paper-10hz")
        it = s.actions(timeout=5.0)

        def publish():
            for k in range(3):
                s.publish(0.1 * k, [3.0, 0.0, 0.0, 0.0])
                time.sleep(0.15)

        pub = threading.Thread(target=publish)
        pub.start()
        seen = [next(it).seq for _ in range(3)]
        pub.join()
        assert seen == [1, 2, 3]
        s.close()


def test_a_daemon_killed_under_streaming_clients_raises_within_a_bounded_time():
    d = Daemon()
    try:
        client = d.client()
        iterated = client.create("cart-pendulum", "paper-10hz")
        listened = client.create("cart-pendulum", "paper-10hz")
        errors = []
        listener = listened.on_action(lambda a: None, on_error=errors.append)
        it = iterated.actions(timeout=30.0)
        iterated.publish(0.0, [3.0, 0.0, 0.0, 0.0])
        assert next(it).seq == 1
        d.kill()
        t0 = time.monotonic()
        with pytest.raises(sac.ServerGone):
            for k in range(1000):
                iterated.publish(0.1 * (k + 1), [3.0, 0.0, 0.0, 0.0])
                next(it)
        waited = time.monotonic() - t0
        # The Zenoh lease is 1 s: a few of them at most, never the 30 s timeout.
        assert waited < 10.0, waited
        wait_until(lambda: not listener.running, 10.0, "the listener to end")
        assert len(errors) == 1 and isinstance(errors[0], sac.ServerGone)
        assert isinstance(listener.error, sac.ServerGone)
        with pytest.raises(sac.ServerGone):
            iterated.step(9.0, [3.0, 0.0, 0.0, 0.0], timeout=1.0)
        client.close()
    finally:
        d.kill()


def test_an_action_schedule_answers_what_control_applies_when(daemon):
    with daemon.client() as client:
        s = client.create("cart-pendulum", "paper-10hz", {"server.adapt_t_calc": False})
        sched = sac.ActionSchedule(s.nu)
        a = s.step(0.0, [3.0, 0.0, 0.0, 0.0])
        assert sched.insert(a, 0.0) == ("applied" if a.u is not None else "empty")
        if a.u is not None:
            mid = 0.5 * (a.start + a.end)
            assert sched.control(mid)[0] == a.u[0]
            assert sched.window_at(mid) == (a.start, a.end, a.seq)
            assert sched.control(a.end + 1.0)[0] == 0.0
        assert sched.insert(a, 1e6) == ("late" if a.u is not None else "empty")
        with pytest.raises(TypeError):
            sched.insert(sac.Controller("cart-pendulum").step(0.0, [3.0, 0.0, 0.0, 0.0]), 0.0)
        with pytest.raises(sac.ParameterError):
            sac.ActionSchedule(0)
        s.close()
        assert isinstance(np.zeros(1), np.ndarray)


def test_a_refusal_without_a_class_of_its_own_is_rejected_with_its_code():
    d = Daemon(extra=("--max-sessions", "1"))
    try:
        with d.client() as client:
            first = client.create("cart-pendulum")
            with pytest.raises(sac.Rejected) as e:
                client.create("cart-pendulum")
            assert e.value.code == "too_many_sessions"
            first.close()
    finally:
        d.stop()


def test_a_zenoh_configuration_file_connects_like_an_endpoint(daemon, tmp_path):
    cfg = tmp_path / "zenoh.json5"
    cfg.write_text(
        "{ mode: 'peer', connect: { endpoints: ['%s'] }, listen: { endpoints: [] },"
        " scouting: { multicast: { enabled: false } } }" % daemon.endpoint
    )
    with sac.Client(config=cfg, namespace=daemon.namespace) as client:
        assert client.wait_for_server(timeout=15.0)["server"] == daemon.id
    with pytest.raises(sac.ClientError):
        sac.Client(config=tmp_path / "missing.json5", namespace=daemon.namespace)


def test_a_gateway_drives_several_plants_to_the_rust_runs_actions_bit_for_bit(daemon):
    """Four cp-1khz plants through one gateway, lockstep batches: each plant's
    committed actions hash to the paper case's digest, as one session's do."""
    row = paper_case("cp-1khz")
    n, steps, ts = 4, 10000, 0.001
    with daemon.client() as client:
        gw = client.gateway()
        assert gw.server == daemon.id and len(gw) == 0
        sessions = [client.create("cart-pendulum-reduced", "paper-1khz", clock="lockstep") for _ in range(n)]
        plants = [gw.add(s) for s in sessions]
        assert plants == list(range(n)) and len(gw) == n
        # The session object itself now refuses to stream: the gateway does.
        with pytest.raises(sac.ClientError, match="belongs to a Gateway"):
            sessions[0].publish(0.0, [0.0, 0.0])
        sims = [
            sac.Plant("cart-pendulum-reduced", "paper-1khz", metric_q=[1000.0, 10.0], metric_r=[0.3])
            for _ in range(n)
        ]
        schedules = [sac.ActionSchedule(1) for _ in range(n)]
        actions = [[] for _ in range(n)]
        for k in range(steps):
            t = k * ts
            seqs = gw.publish([(p, t, sims[p].x) for p in plants])
            assert seqs == [k + 1] * n
            got = 0
            while got < n:
                for p, a in gw.next_events(timeout=5.0):
                    assert isinstance(a, sac.Action), (p, a)
                    assert a.seq == k + 1 and a.t0 == t
                    schedules[p].insert(a, t)
                    actions[p].append(a)
                    got += 1
            for p in plants:
                sims[p].advance((k + 1) * ts, schedule=schedules[p])
                schedules[p].prune_before(t)
        for p in plants:
            assert actions_digest(actions[p]) == row["actions_digest"], p
            assert sims[p].metric == pytest.approx(row["cost"], rel=1e-12)
        st = gw.status(2)
        assert st["session"] == sessions[2].id and st["counters"]["states"] == steps
        assert gw.update(1, {"sac.k_max": 4})["sac.k_max"] == 4
        assert gw.forged_samples == 0
        gw.close()
        gw.close()  # closing twice does nothing
        assert [s for srv in client.sessions() for s in srv["sessions"]] == []


def test_a_gateway_refuses_bad_states_before_sending_and_reports_a_plants_error(daemon):
    with daemon.client() as client:
        with client.gateway(daemon.id) as gw:
            p = gw.add(client.create("cart-pendulum", "paper-10hz"))
            # Checked here: nothing is sent.
            with pytest.raises(sac.DimensionError):
                gw.publish([(p, 0.0, [1.0, 2.0])])
            with pytest.raises(sac.ParameterError, match="plant 7"):
                gw.publish([(7, 0.0, [3.0, 0.0, 0.0, 0.0])])
            with pytest.raises(sac.ParameterError):
                gw.publish([(p, 0.0)])
            with pytest.raises(sac.Timeout):
                gw.next_events(timeout=0.2)
            # A NaN reaches the server, which refuses it on the plant's key.
            gw.publish([(p, 0.0, [float("nan"), 0.0, 0.0, 0.0])])
            (plant, err), *rest = gw.next_events(timeout=5.0)
            assert plant == p and isinstance(err, sac.NonFiniteState) and rest == []
            # The next good state is answered.
            (seq,) = gw.publish([(p, 0.1, [3.0, 0.0, 0.0, 0.0])])
            (plant, a), *rest = gw.next_events(timeout=5.0)
            assert plant == p and isinstance(a, sac.Action) and a.seq == seq == 2
            # A session on another server, or closed, is refused.
            closed = client.create("cart-pendulum", "paper-10hz")
            closed.close()
            with pytest.raises(sac.ClientError):
                gw.add(closed)


def test_a_gateway_fails_over_with_every_plant_when_its_server_is_killed(tmp_path):
    """Two sacd; the client listens and the second daemon connects to it, so
    the client reaches both directly. The gateway's server is SIGKILLed: the
    fleet moves to the other one as a whole and goes on being answered."""
    cfg = tmp_path / "sacd.json5"
    # Two daemons that cannot see each other's sessions must not call them unknown.
    cfg.write_text("{ answer_unknown_sessions: false }")
    a = Daemon(extra=("--config", str(cfg)))
    listen = f"tcp/127.0.0.1:{free_port()}"
    b = None
    try:
        with sac.Client(a.endpoint, namespace=a.namespace, listen=[listen]) as client:
            b = Daemon(extra=("--config", str(cfg), "--connect", listen), namespace=a.namespace)
            deadline = time.monotonic() + 15.0
            while {a.id, b.id} - {s["server"] for s in client.servers()}:
                assert time.monotonic() < deadline, "both servers answer"
                time.sleep(0.1)
            gw = client.gateway(a.id)
            plants = [gw.add(client.create("cart-pendulum-reduced", "paper-1khz", server=a.id)) for _ in range(3)]
            x = [3.0, 0.0]

            def lockstep(k: int) -> None:
                seqs = gw.publish([(p, 0.001 * k, x) for p in plants])
                got = {}
                while len(got) < len(plants):
                    for plant, ev in gw.next_events(timeout=5.0):
                        assert isinstance(ev, sac.Action), ev
                        got[plant] = ev.seq
                assert got == dict(zip(plants, seqs))

            for k in range(5):
                lockstep(k)
            a.kill()
            with pytest.raises(sac.ServerGone):
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    gw.next_events(timeout=1.0)
            assert gw.failover(timeout=10.0) == b.id
            assert (gw.server, gw.failovers, len(gw)) == (b.id, 1, 3)
            for k in range(5, 10):
                lockstep(k)
            assert all(gw.status(p)["server"] == b.id for p in plants)
            gw.close()
            assert sum(len(s["sessions"]) for s in client.sessions()) == 0
    finally:
        a.stop()
        if b is not None:
            b.stop()
