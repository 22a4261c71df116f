"""Nothing lost, nothing absurd accepted: results folders on disk, absurd scenarios, forged messages on
a live bus, scoring of what could not be observed. Each test tries the bad thing for real."""

from __future__ import annotations

import json
import subprocess
import sys

import msgpack
import pytest

from tests.conftest import CONFIGS
from tests.support.processes import ROOT, RunProbe, Zenfdi, run_args
from zenfdi.endpoints import free_port
from zenfdi.wire import messages as msg
from zenfdi.wire.codec import SCHEMA_VERSION, Header, pack
from zenfdi.wire.keys import Keys

SCENARIO = str(CONFIGS / "paper-simulation.yaml")
QUICK = ["--set", "duration=2", "--set", "faults=[]", "--no-figures"]


def zenfdi(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "zenfdi", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def one_line_error(result: subprocess.CompletedProcess[str]) -> str:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert len(lines) == 1, result.stderr
    return lines[0]


def snapshot(folder) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# --- results folders ------------------------------------------------------------------------------


def test_an_earlier_run_is_never_replaced_without_force_and_force_replaces_it_whole(tmp_path):
    out = tmp_path / "out"
    assert zenfdi("simulate", SCENARIO, "--out", str(out), *QUICK).returncode == 0
    (out / "my-notes.txt").write_text("mine")
    before = snapshot(out)

    error = one_line_error(zenfdi("simulate", SCENARIO, "--out", str(out), *QUICK, "--set", "seed=3"))
    assert "--out" in error and "--force" in error
    assert snapshot(out) == before

    smaller = ["--set", "robots.count=3", "--set", "graph={kind: ring}"]
    result = zenfdi("simulate", SCENARIO, "--out", str(out), *QUICK, *smaller, "--force")
    assert result.returncode == 0, result.stderr
    after = snapshot(out)
    assert "my-notes.txt" not in after  # replaced whole: nothing of the earlier run is left beside it
    assert json.loads(after["summary.json"])["robots"] == 3
    assert not [name for name in after if "robot-4" in name or "robot-5" in name]
    assert not [p for p in tmp_path.iterdir() if p.name != "out"]  # no temporary folder left behind


def test_an_input_inside_the_results_folder_is_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    scenario = out / "mine.yaml"
    scenario.write_text((CONFIGS / "paper-simulation.yaml").read_text().replace("../", str(CONFIGS.parent) + "/"))
    error = one_line_error(zenfdi("simulate", str(scenario), "--out", str(out), *QUICK, "--force"))
    assert "mine.yaml" in error
    assert scenario.exists()


@pytest.mark.integration
def test_a_run_that_fails_at_start_up_leaves_the_existing_results_untouched(tmp_path):
    out = tmp_path / "out"
    assert zenfdi("simulate", SCENARIO, "--out", str(out), *QUICK).returncode == 0
    before = snapshot(out)
    # --launch none: nobody joins, the start times out after --wait
    result = zenfdi("run", SCENARIO, "--out", str(out), *QUICK, "--force", "--launch", "none", "--wait", "1")
    assert result.returncode == 2, result.stderr
    assert "agent" in result.stderr.strip().splitlines()[-1]
    assert snapshot(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


# --- absurd values --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("override", "field", "expected"),
    [
        ("task.centroid.omega=.nan", "omega", "finite"),
        ("plant.measurement_noise=.inf", "measurement_noise", "finite"),
        ("thresholds.initial_error_bound=.nan", "initial_error_bound", "finite"),
        ("faults.0.start=.inf", "start", "finite"),
        ("network.default.delay=.nan", "delay", "finite"),
        ("agents.k_o=1e300", "agents.k_o", "less than or equal"),
        ("duration=1e12", "duration", "a week"),
        ("duration=.inf", "duration", "finite"),
        ("agents.rate=1e9", "agents.rate", "fixed rate"),
        ("agents.rate=0.001", "duration", "agent period"),
        ("robots.count=500", "robots.count", "200"),
        ("name=", "name", "expected"),
    ],
)
def test_absurd_values_are_refused_at_check_with_one_line_naming_the_field(tmp_path, override, field, expected):
    for command in ("simulate", "run"):
        error = one_line_error(zenfdi(command, SCENARIO, "--out", str(tmp_path / "o"), "--set", override, "--check"))
        assert field in error and expected in error, error
    assert not (tmp_path / "o").exists()


def test_check_refuses_what_a_real_start_would_refuse(tmp_path):
    missing = ["--set", "thresholds.mode=calibrated", "--set", "thresholds.calibration=nowhere.json"]
    for command in ("simulate", "run"):
        error = one_line_error(zenfdi(command, SCENARIO, "--out", str(tmp_path / "o"), *missing, "--check"))
        assert "nowhere.json" in error
    calibration = str(CONFIGS / "paper-simulation.calibration.json")
    other_rate = ["--set", "thresholds.mode=calibrated", "--set", f"thresholds.calibration={calibration}"]
    other_rate += ["--set", "agents.rate=25"]
    error = one_line_error(zenfdi("simulate", SCENARIO, "--out", str(tmp_path / "o"), *other_rate, "--check"))
    assert "agent_rate" in error and "25" in error


def test_a_binary_scenario_and_a_yaml_error_say_where(tmp_path):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)))
    assert "binary" in one_line_error(zenfdi("simulate", str(binary), "--out", str(tmp_path / "o"), "--check"))
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: x\nrobots: {count: 5\nduration: 3\n")
    error = one_line_error(zenfdi("simulate", str(broken), "--out", str(tmp_path / "o"), "--check"))
    assert "line 3" in error, error


# --- scoring --------------------------------------------------------------------------------------


def test_a_fault_after_the_end_is_warned_about_and_reported_not_observed(tmp_path):
    late = ["--set", "faults=[{robot: 3, kind: stop, start: 5.0}]", "--set", "duration=2", "--no-figures"]
    result = zenfdi("simulate", SCENARIO, "--out", str(tmp_path / "o"), *late)
    assert result.returncode == 0, result.stderr
    assert "not observed" in result.stderr and "faults.0" in result.stderr
    assert "not observed" in result.stdout
    fault = json.loads((tmp_path / "o" / "summary.json").read_text())["faults"][0]
    assert fault["observed"] is False and fault["detected_by_all"] is False


# --- forged messages on a live bus ----------------------------------------------------------------


def forged(kind: str, sender: int, **fields) -> bytes:
    return pack(kind, Header(sender, 0, 0.0, 0.0), fields)


@pytest.mark.integration
def test_forged_messages_on_a_live_run_are_refused_counted_and_harmless(tmp_path, processes):
    """Well-formed msgpack with wrong contents on the control, stats and inject keys: an empty stats
    map, faults naming robots 9 and 0, a stop whose version is ``true``, an end_fault with index
    ``true``, inject bodies that are a list or a string. The run must go to its end unharmed."""
    from zenfdi.bus.zenoh_bus import ZenohBus, zenoh_config

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    sets = ["duration=6", "faults=[{robot: 3, kind: additive, vector: [0.3, 0.3], start: 3.0}]"]
    # --no-acl: the forger speaks as a process the run trusts; without credentials ACL stops it at the door
    run = Zenfdi(
        *run_args(SCENARIO, tmp_path, run_id="forged", listen=endpoint, no_acl=True, sets=sets), registry=processes
    )
    keys = Keys("forged")
    fault = {"robot": 9, "kind": "stop", "start": 0.0}
    robot_zero = {"robot": 0, "kind": "stop", "start": 0.0}
    version_true = msgpack.packb({"v": True, "k": "stop", "s": 0, "q": 0, "t": 0.0, "w": 0.0})
    assert version_true != forged("stop", 0) and SCHEMA_VERSION == 1
    with RunProbe(endpoint, "forged") as probe:
        probe.wait_run_time(0.5)
        with ZenohBus.open(zenoh_config("client", connect=[endpoint])) as bus:
            bus.publish(keys.stats(3), forged("agent_stats", 3, stats={}))
            bus.publish(keys.fault_control, forged("fault", 0, action="add", fault=fault))
            bus.publish(keys.fault_control, forged("fault", 0, action="add", fault=robot_zero))
            bus.publish(keys.stop, version_true)
            answers = []
            for request in (
                forged("inject", 0, action="end_fault", index=True),
                forged("inject", 0, action="fault", entry=[3, "stop"]),
                forged("inject", 0, action="fault", entry="robot 3 stop"),
                forged("inject", 0, action="link", entry={"from": 1, "to": 9, "loss": 0.5}),
                forged("inject", 0, action="fault", entry={"robot": 3, "kind": "stop", "start": float("nan")}),
            ):
                reply = bus.fetch(keys.inject, timeout=10.0, payload=request)
                assert reply is not None
                answers.append(msg.decode(msg.InjectAnswer, reply, msg.Expect.process(5)))
    assert [a.ok for a in answers] == [False] * len(answers), answers
    assert all("expected" in a.message and "\n" not in a.message for a in answers), answers
    assert run.wait(timeout=60) == 0, "\n".join(run.lines[-20:])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is None and summary["lost_agents"] == []
    assert summary["recorded_until"] >= 6.0 - 0.05
    assert all(how.startswith("exited (0)") for how in summary["process_exit"].values()), summary["process_exit"]
    assert summary["agents"]["3"]["ticks"] > 0  # the real final statistics, not the forged empty map
    assert summary["dropped"]["recorder"]["total"] >= 1
    assert summary["dropped"]["plant"]["by_kind"]["control"] >= 3  # two faults and the stop
    assert all(summary["dropped"]["agents"][str(i)]["by_kind"]["control"] >= 3 for i in range(1, 6))
    assert all(fault["robot"] == 3 for fault in summary["faults"])
    assert summary["faults"][0]["detected_by_all"]
