"""Integration tests: real local Zenoh processes (router in the orchestrator, clients for the rest).

They wait on events (a line of output, a liveliness change, a message), never on fixed sleeps, and
every one is bounded in time and leaves no process behind (the ``processes`` fixture checks).
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections import Counter

import msgpack
import numpy as np
import pytest

from tests.conftest import CONFIGS, scenario_variant
from tests.support.processes import RunProbe, Zenfdi, pid_alive, run_args, wait_until
from zenfdi.cli.runs import ENDED_EARLY
from zenfdi.endpoints import free_port
from zenfdi.errors import WireError
from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.orchestrator.results.alarm_log import read_alarm_log
from zenfdi.orchestrator.results.summary import AlarmRecord
from zenfdi.orchestrator.run.status import START_LOG, wall_of
from zenfdi.scenario import load_scenario
from zenfdi.wire.codec import Header, pack, unpack

pytestmark = pytest.mark.integration

SCENARIO = str(CONFIGS / "paper-simulation.yaml")
SHORT_FAULTS = "[{robot: 3, kind: additive, vector: [0.3, 0.3], start: 10.0}, {robot: 2, kind: stop, start: 12.0}]"
SHORT = ["--set", "duration=24", "--set", f"faults={SHORT_FAULTS}"]


def summary_of(path) -> dict:
    return json.loads((path / "summary.json").read_text())


def started_at(run: Zenfdi) -> float:
    return wall_of(run.expect(START_LOG, 60).group(1))


def test_emulator_flags_both_faulty_robots_like_the_lockstep_runner(tmp_path, processes):
    run = Zenfdi("run", SCENARIO, "--out", str(tmp_path / "emulator"), *SHORT, registry=processes)
    run.child_pids()
    assert run.wait(timeout=120) == 0, "\n".join(run.lines[-20:])
    emulated = summary_of(tmp_path / "emulator")
    assert emulated["runner"] == "emulator" and emulated["interrupted"] is None
    assert emulated["false_alarms"] == []
    assert all(f["detected_by_all"] for f in emulated["faults"]), [f["detected_by"] for f in emulated["faults"]]

    scenario = scenario_variant(
        duration=24.0,
        faults=[
            {"robot": 3, "kind": "additive", "vector": [0.3, 0.3], "start": 10.0},
            {"robot": 2, "kind": "stop", "start": 12.0},
        ],
    )
    lockstep = simulate(scenario, tmp_path / "lockstep", figures=False)
    for e, s in zip(emulated["faults"], lockstep.faults, strict=False):
        assert e["robot"] == s.robot
        assert abs(e["delay"]["median"] - s.delay.median) < 1.0, (e["delay"], s.delay)
    lock_files = {p.relative_to(tmp_path / "lockstep") for p in (tmp_path / "lockstep").rglob("*") if p.is_file()}
    emu_files = {p.relative_to(tmp_path / "emulator") for p in (tmp_path / "emulator").rglob("*") if p.is_file()}
    assert lock_files <= emu_files
    for name, link in emulated["network"]["links"].items():
        assert link["delivered"] >= 0.98 * link["sent"], (name, link)
    assert emulated["timing"]["missed_tick_fraction"] < 0.05


def live_run(tmp_path, processes, *settings: str, run_id: str = "live") -> tuple[Zenfdi, dict[str, int], RunProbe]:
    """``zenfdi run`` on a known endpoint and run id, its children's PIDs, and a probe of its telemetry
    (without access control: the probe is a client no role of the run allows to read telemetry)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = run_args(SCENARIO, tmp_path, run_id=run_id, listen=endpoint, no_acl=True, sets=settings)
    run = Zenfdi(*args, registry=processes)
    pids = run.child_pids()
    started_at(run)
    return run, pids, RunProbe(endpoint, run_id)


def test_kill_9_of_an_agent_is_seen_within_a_second_and_the_run_goes_on(tmp_path, processes):
    run, pids, probe = live_run(tmp_path, processes, "duration=8", "faults=[]")
    with probe:
        probe.wait_run_time(1.0)
    killed_at = time.time()
    os.kill(pids["agent-3"], signal.SIGKILL)
    run.expect(r"agent 3 lost at t = ", 5)
    assert run.wait(timeout=60) == 0
    summary = summary_of(tmp_path)
    assert [entry["robot"] for entry in summary["lost_agents"]] == [3]
    start = wall_of(run.expect(START_LOG, 1).group(1))
    assert start + summary["lost_agents"][0]["t"] - killed_at < 1.0
    assert summary["recorded_until"] > 7.0  # the others went on to the end
    assert {"what": "command_timeout", "robot": 3} in [
        {k: e[k] for k in ("what", "robot")} for e in summary["plant_events"]
    ]


def test_losing_an_agent_ends_the_run_when_the_scenario_says_so(tmp_path, processes):
    run, pids, probe = live_run(tmp_path, processes, "duration=60", "faults=[]", "emulator.on_agent_loss=stop")
    with probe:
        probe.wait_run_time(1.0)
    os.kill(pids["agent-2"], signal.SIGKILL)
    assert run.wait(timeout=30) == ENDED_EARLY
    summary = summary_of(tmp_path)
    assert summary["interrupted"] == "agent 2 lost"
    assert summary["recorded_until"] < 10.0 and [e["robot"] for e in summary["lost_agents"]] == [2]
    assert wait_until(lambda: not any(pid_alive(p) for p in pids.values()), 5.0)


def test_ctrl_c_stops_every_child_within_5_s_and_leaves_valid_results(tmp_path, processes):
    run, pids, probe = live_run(tmp_path, processes, "duration=60")
    with probe:
        probe.wait_run_time(1.5)
    interrupted = time.monotonic()
    run.signal(signal.SIGINT)
    assert wait_until(lambda: not any(pid_alive(p) for p in pids.values()), 5.0)
    assert time.monotonic() - interrupted < 5.0
    assert run.wait(timeout=30) == 130
    summary = summary_of(tmp_path)
    assert summary["interrupted"] == "SIGINT"
    assert 1.0 < summary["recorded_until"] < 30.0
    with np.load(tmp_path / "traces" / "observer-1.npz") as trace:
        assert len(trace["t"]) > 50 and np.isfinite(trace["residual"]).all()


def test_children_exit_by_themselves_when_the_orchestrator_dies(tmp_path, processes):
    # a small start box and a big fault at 0.5 s: alarms are raised (and logged) before the kill
    run, pids, probe = live_run(
        tmp_path,
        processes,
        "duration=60",
        "robots.placement.size=[0.1, 0.1]",
        "faults=[{robot: 3, kind: additive, vector: [3.0, 3.0], start: 0.5}]",
    )
    with probe:
        probe.wait_run_time(1.5)
    run.signal(signal.SIGKILL)
    assert wait_until(lambda: not any(pid_alive(p) for p in pids.values()), 5.0)
    run.wait(timeout=10)
    # what was recorded so far is on disk, in the run's partial folder beside --out (which a killed run
    # leaves as it was): the resolved scenario, and every alarm, flushed as it came
    (partial,) = tmp_path.parent.glob(f".{tmp_path.name}.partial-*")
    assert load_scenario(partial / "scenario.yaml").duration == 60.0
    alarms = [a for a in read_alarm_log(partial / "alarms.jsonl") if isinstance(a, AlarmRecord)]  # not link alarms
    assert {(a.target, a.raised) for a in alarms} >= {(3, True)}


def _junk_for(key: str) -> list[bytes]:
    kind = key.rsplit("/", 1)[-1]
    return [
        b"\xc1\xc1 not msgpack",
        msgpack.packb({"v": 1, "k": "nonsense"}),
        pack(kind, Header(1, 10**9, 0.0, 0.0), {"y": np.zeros(3), "x": np.zeros(3), "u": np.zeros(3)}),  # wrong lengths
        pack(
            kind,
            Header(1, 10**9, 0.0, 0.0),
            {"y": np.full((5, 2), np.nan), "x": np.full(2, np.inf), "u": np.full(2, np.nan)},
        ),
    ]


def test_malformed_bytes_on_every_key_are_dropped_counted_and_harmless(tmp_path, processes):
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config
    from zenfdi.wire.keys import Keys

    port = free_port()
    sets = ["duration=12", "faults=[{robot: 3, kind: additive, vector: [0.3, 0.3], start: 6.0}]"]
    # --no-acl: junk from a client that may publish on every key is what access control is there to stop
    listen = f"tcp/127.0.0.1:{port}"
    args = run_args(SCENARIO, tmp_path, run_id="malformed", listen=listen, no_acl=True, figures=True, sets=sets)
    run = Zenfdi(*args, registry=processes)
    run.child_pids()
    started_at(run)
    keys = Keys("malformed")
    listened = [k for i in range(1, 6) for k in (keys.pose(i), keys.y(i), keys.cmd(i))]
    sent: Counter = Counter()
    with ZenohBus.open(zenoh_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as bus:
        subscriptions = {key: bus.subscribe(key, depth=256) for key in listened}
        for key in (keys.start, keys.stop, keys.alarm(1), keys.telemetry(2), keys.stats(3)):
            for junk in _junk_for(key)[:2]:
                bus.publish(key, junk)
        deadline = time.monotonic() + 20
        while min(sent[k] for k in listened) < 40 and time.monotonic() < deadline:
            for key, subscription in subscriptions.items():
                for _key, payload, _ in subscription.drain():
                    kind = key.rsplit("/", 1)[-1]
                    try:
                        unpack(payload, kind)  # answer each genuine message with junk right behind it
                    except WireError:
                        continue
                    junk = _junk_for(key)
                    bus.publish(key, junk[sent[key] % len(junk)])
                    sent[key] += 1
            time.sleep(0.002)
    assert min(sent[k] for k in listened) >= 40, sent
    assert run.wait(timeout=60) == 0
    summary = summary_of(tmp_path)
    assert all(how.startswith("exited (0)") for how in summary["process_exit"].values()), summary["process_exit"]
    for robot, dropped in summary["dropped"]["agents"].items():
        assert dropped["by_kind"].get("pose", 0) > 0 and dropped["by_kind"].get("y", 0) > 0, (robot, dropped)
        assert dropped["by_kind"].get("control", 0) > 0
    assert summary["dropped"]["plant"]["by_kind"].get("cmd", 0) > 0
    assert summary["dropped"]["recorder"]["total"] >= 3
    assert summary["faults"][0]["detected_by_all"] and summary["false_alarms"] == []


def _topology(tmp_path, processes, duration: str):
    """router, orchestrator (--launch none), plant and agents: separate processes, all clients of the router."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = Zenfdi("router", "--listen", endpoint, registry=processes)
    router.expect("router | listening", 30)
    orchestrator = Zenfdi(
        "run",
        SCENARIO,
        "--out",
        str(tmp_path),
        "--launch",
        "none",
        "--run-id",
        "topology",
        "--connect",
        endpoint,
        "--set",
        f"duration={duration}",
        "--set",
        "faults=[]",
        registry=processes,
    )
    orchestrator.expect("orchestrator \\| run topology: client", 30)
    common = ["--run", "topology", "--connect", endpoint]
    others = [Zenfdi("plant", *common, registry=processes)]
    others += [Zenfdi("agent", "--robot", str(i), *common, registry=processes) for i in range(1, 6)]
    return router, orchestrator, others, endpoint


def test_compose_topology_runs_as_separate_client_processes(tmp_path, processes):
    router, orchestrator, others, _ = _topology(tmp_path, processes, "6")
    started_at(orchestrator)
    assert orchestrator.wait(timeout=60) == 0, "\n".join(orchestrator.lines[-20:])
    for process in others:
        assert process.wait(timeout=10) == 0
    summary = summary_of(tmp_path)
    assert summary["false_alarms"] == [] and len(summary["agents"]) == 5
    assert all(link["delivered"] > 0 for link in summary["network"]["links"].values())
    router.signal(signal.SIGINT)
    assert router.wait(timeout=10) == 0


def test_remote_processes_exit_when_the_orchestrator_dies(tmp_path, processes):
    router, orchestrator, others, endpoint = _topology(tmp_path, processes, "60")
    started_at(orchestrator)
    with RunProbe(endpoint, "topology") as probe:
        probe.wait_run_time(1.0)
    orchestrator.signal(signal.SIGKILL)  # not their parent: only its liveliness token tells them
    assert wait_until(lambda: not any(pid_alive(p.process.pid) for p in others), 5.0)
    router.signal(signal.SIGINT)
    router.wait(timeout=10)
    orchestrator.wait(timeout=10)
    for process in others:
        process.wait(timeout=5)
