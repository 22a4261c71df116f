"""Benchmark: what the ROS 2 adapter costs, a real run with a fake ROS 2 team (tests/support/fake_ros2.py).

    python bench/ros2.py                          # N=5 out side on, off, on, off; then N=25 on; 20 s runs
    python bench/ros2.py --duration 10 --repeat 1 --large 0

Each run is ``zenfdi run configs/paper-experiment-ros2.yaml`` (no faults) with the fake team publishing
every robot's PoseStamped at 50 Hz and integrating the Twists it gets. Measured in the same run:

- the pose's way to an agent, A/B: a probe (its own Zenoh client, as an agent is) receives every pose
  both as the ROS 2 sample the team sends (the direct path, team -> router -> probe) and as the
  ``robot/<i>/pose`` the adapter makes of it (team -> router -> adapter -> router -> probe), each
  counted from the pose's source time (its header stamp); the adapter adds the difference, and so
  much to the age of the pose an agent uses (an agent uses the newest pose stamped at or before its
  tick: a pose later by that much is used by that much older);
- the adapter's CPU, from /proc/<pid>/stat between 2 s after t = 0 and 1 s before the end, in cores
  (fraction of one), with its out side (estimates, diagnostics, alarms to ROS 2) on and off;
- the agents' pose age p99 (their summary's ``pose_age_s``), for the record, and the team's phase
  (``team_phase_ms``: how long after the start of an agent period, t = k dt, its poses are stamped,
  median, in (-dt/2, dt/2]): an agent ticks a little after t = k dt (agents/process.py's stagger, 0-4 ms
  at N = 5) and uses the newest pose stamped at or before its tick that has arrived, so a team stamping
  just before the agents' ticks has its poses arrive just after them, and they are used a period older.

Runs alternate out side on, off, on, off, ... so that drifts of the machine's load hit both alike.
``--against DIR`` also runs another checkout's code (with its own ``.venv`` if it has one), run for run
interleaved with this one's, for an A/B of two versions of the adapter in the same minutes:

    python bench/ros2.py --duration 15 --repeat 2 --large 25 --against ../main

The adapter's CPU is also given by thread, in cores: its main thread (the command loop, the outlet;
``main_thread_cores`` is its steps alone, from its final statistics) and the others (Zenoh's one
worker, which also runs the pose callbacks), with the process's context switches a second.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.support.fake_ros2 import POSE_STAMPED, STORE, FakeTeam, key_of  # noqa: E402
from zenfdi.endpoints import free_port  # noqa: E402
from zenfdi.orchestrator.run.status import START_LOG, wall_of  # noqa: E402
from zenfdi.placement import initial_positions  # noqa: E402
from zenfdi.scenario import load_scenario, parse_yaml, scenario_from_dict, set_dotted  # noqa: E402
from zenfdi.wire import messages as msg  # noqa: E402

SCENARIO = ROOT / "configs" / "paper-experiment-ros2.yaml"
TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def threads(pid: int) -> dict[int, tuple[float, int]]:
    """Each thread's CPU s and context switches (voluntary or not), by thread id."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            status = (task / "status").read_text().splitlines()
        except OSError:
            continue  # the thread ended meanwhile
        switches = sum(int(line.split()[1]) for line in status if "ctxt_switches:" in line)
        out[int(task.name)] = ((int(fields[11]) + int(fields[12])) / TICKS, switches)
    return out


class RunFailedError(Exception):
    """A run that did not go to its end (on an overloaded machine: a process starved past its lease)."""


class Code:
    """The checkout whose ``zenfdi run`` is measured, and the Python that runs it."""

    def __init__(self, root: Path) -> None:
        self.root = root.resolve()
        venv = self.root / ".venv" / "bin" / "python"
        self.python = str(venv) if venv.exists() else sys.executable
        found = subprocess.run(
            [self.python, "-c", "import zenfdi; print(zenfdi.__file__)"],
            cwd=self.root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        if not Path(found).resolve().is_relative_to(self.root):
            raise SystemExit(
                f"--against: expected {self.python} to import zenfdi from {self.root} but it imports {found}"
            )
        self.name = self.root.name


class Probe:
    """A client session receiving the ROS 2 poses and the adapter's zenfdi poses, each timed from its source."""

    def __init__(self, endpoint: str, run: str, count: int, period: float) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("client"))
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        self.count, self.start_wall = count, None
        self.direct: list[float] = []
        self.phases: list[float] = []  # s, a pose's stamp after the last agent period's start (t = k dt)
        self.period = period
        self.adapted: list[float] = []
        self.lock = threading.Lock()
        cb = zenoh.handlers.Callback
        self.subs = [
            self.session.declare_subscriber(f"zenfdi/{run}/robot/*/pose", cb(self._on_pose, indirect=False)),
            *(
                self.session.declare_subscriber(
                    key_of(0, f"/robot{i}/pose", POSE_STAMPED), cb(self._on_ros, indirect=False)
                )
                for i in range(1, count + 1)
            ),
        ]

    def _on_ros(self, sample: zenoh.Sample) -> None:
        now = time.time()
        stamp = STORE.deserialize_cdr(sample.payload.to_bytes(), POSE_STAMPED).header.stamp
        if self.start_wall is not None:
            source = stamp.sec + stamp.nanosec * 1e-9
            with self.lock:
                self.direct.append(now - source)
                # centred on the period's start: a phase jittering about 0 is not read as half a period
                half = self.period / 2
                self.phases.append((source - self.start_wall + half) % self.period - half)

    def _on_pose(self, sample: zenoh.Sample) -> None:
        now = time.time()
        pose = msg.decode(msg.Pose, sample.payload.to_bytes(), msg.Expect.process(self.count))
        if self.start_wall is not None and pose.header.t > 0.0:
            with self.lock:
                self.adapted.append(now - (self.start_wall + pose.header.t))

    def close(self) -> None:
        self.session.close()


def one_run(count: int, out_side: bool, duration: float, work: Path, code: Code | None = None) -> dict[str, float]:
    code = code or Code(ROOT)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run_id = f"bench-ros2-{count}-{int(out_side)}-{os.getpid()}-{free_port()}"
    sets = [f"duration={duration}", "faults=[]", f"ros2.publish={str(out_side).lower()}"]
    if count != 5:
        sets += [f"robots.count={count}", "graph={kind: ring}", "robots.placement.size=[6.0, 6.0]"]
    scenario = load_scenario(SCENARIO)
    data = scenario.model_dump(mode="json")
    for setting in sets:
        path, _, value = setting.partition("=")
        data = set_dotted(data, path, parse_yaml(value))
    scenario = scenario_from_dict(data)
    scenario_file = code.root / SCENARIO.relative_to(ROOT)
    argv = [code.python, "-m", "zenfdi", "run", str(scenario_file), "--out", str(work / run_id), "--no-figures"]
    argv += ["--run-id", run_id, "--listen", endpoint, "--no-acl"]
    argv += [arg for setting in sets for arg in ("--set", setting)]
    process = subprocess.Popen(argv, cwd=code.root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert process.stdout is not None
    adapter_pid = None
    team = probe = None
    cpu: list[tuple[float, float, dict[int, tuple[float, int]]]] = []
    log: list[str] = []
    try:
        for line in process.stdout:
            log.append(line)
            if (match := re.search(r"spawned (.*)", line)) and adapter_pid is None:
                pids = dict(item.split("=") for item in match.group(1).split())
                adapter_pid = int(pids["ros2"])
                points = initial_positions(scenario.robots, scenario.seed)
                probe = Probe(endpoint, run_id, count, scenario.agent_dt)
                team = FakeTeam(endpoint, points, scenario.robots.heading, scenario.plant.offset)
            if match := re.search(START_LOG, line):
                start = wall_of(match.group(1))
                assert probe is not None and adapter_pid is not None
                probe.start_wall = start

                def sample(at: float, start: float = start, pid: int = adapter_pid) -> None:
                    time.sleep(max(0.0, start + at - time.time()))
                    with contextlib.suppress(FileNotFoundError):  # the adapter is gone already: the run says why
                        cpu.append((time.time(), cpu_seconds(pid), threads(pid)))

                for at in (2.0, duration - 1.0):
                    threading.Thread(target=sample, args=(at,), daemon=True).start()
        process.wait(timeout=60)
    finally:
        if team is not None:
            team.close()
        if probe is not None:
            probe.close()
        if process.poll() is None:
            process.kill()
    summary_file = work / run_id / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else {}
    if len(cpu) != 2 or not summary.get("plant"):
        tail = "".join(log[-15:])
        stopped = (summary.get("plant") or {}).get("loop", {}).get("stopped_by")
        why = stopped or "no summary"
        raise RunFailedError(f"expected a whole run but the adapter stopped ({why}); the run's end:\n{tail}")
    loop = summary["plant"]["loop"]  # the adapter's, in the plant's place: its main thread per command period
    main_thread = loop["cpu_per_step_s"]["p50"] * scenario.plant.team.command_rate
    pose_age = max(a["pose_age_s"]["p99"] for a in summary["agents"].values())
    (t0, c0, before), (t1, c1, after) = cpu
    span = t1 - t0
    main_cpu = (after[adapter_pid][0] - before[adapter_pid][0]) / span
    switches = sum(s for _, s in after.values()) - sum(s for _, s in before.values())
    direct, adapted = np.array(probe.direct), np.array(probe.adapted)
    return {
        "cores": (c1 - c0) / span,
        "main_thread_cores": main_thread,
        "thread_main_cores": main_cpu,
        "threads_other_cores": (c1 - c0) / span - main_cpu,
        "switches_per_s": switches / span,
        "direct_p50_ms": 1e3 * float(np.percentile(direct, 50)),
        "direct_p99_ms": 1e3 * float(np.percentile(direct, 99)),
        "adapted_p50_ms": 1e3 * float(np.percentile(adapted, 50)),
        "adapted_p99_ms": 1e3 * float(np.percentile(adapted, 99)),
        "added_p99_ms": 1e3 * float(np.percentile(adapted, 99) - np.percentile(direct, 99)),
        "poses": float(len(adapted)),
        "agent_pose_age_p99_ms": 1e3 * pose_age,
        "team_phase_ms": 1e3 * float(np.median(probe.phases)),
        "false_alarms": float(len(summary["false_alarms"])),
    }


def show(name: str, figures: dict[str, float]) -> None:
    text = ", ".join(f"{k} {v:.3g}" for k, v in figures.items())
    print(f"{name}: {text}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeat", type=int, default=2, help="N = 5 runs per arm (out side on, off)")
    parser.add_argument("--large", type=int, default=25, help="robots of the large run (0: none)")
    parser.add_argument("--against", type=Path, help="another checkout, run interleaved with this one (A/B)")
    args = parser.parse_args()
    codes = [Code(ROOT)] + ([Code(args.against)] if args.against else [])
    for code in codes:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=code.root, capture_output=True, text=True, check=False
        )
        print(f"{code.name}: commit {commit.stdout.strip() or '?'}", flush=True)
    print(time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), flush=True)
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        arms: dict[tuple[str, bool], list[dict[str, float]]] = {}
        for index in range(args.repeat):
            for out_side in (True, False):
                for code in codes if index % 2 == 0 else codes[::-1]:
                    name = f"{label(code, codes)}N=5 out side {'on' if out_side else 'off'} #{index + 1}"
                    try:
                        figures = one_run(5, out_side, args.duration, work, code)
                    except RunFailedError as exc:
                        print(f"{name}: {exc}", flush=True)
                        continue
                    arms.setdefault((code.name, out_side), []).append(figures)
                    show(name, figures)
        for (name, out_side), runs in arms.items():
            medians = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
            code = next(c for c in codes if c.name == name)
            show(f"{label(code, codes)}N=5 out side {'on' if out_side else 'off'} median", medians)
        if args.large:
            for code in codes:
                show(
                    f"{label(code, codes)}N={args.large} out side on",
                    one_run(args.large, True, args.duration, work, code),
                )
    print(f"load average after: {os.getloadavg()[0]:.1f}", flush=True)


def label(code: Code, codes: list[Code]) -> str:
    return f"[{code.name}] " if len(codes) > 1 else ""


if __name__ == "__main__":
    main()
