"""Benchmark: the floor of zenoh-python under the ROS 2 adapter's message flow, without the adapter's Python.

    python bench/ros2_floor.py                                   # 3 arms x 3 runs of 20 s, 5 robots at 50 Hz
    python bench/ros2_floor.py --duration 10 --repeat 1 --robots 25

How much of what bench/ros2.py measures of the adapter (its CPU, and the p99 it adds to a pose's age at
an agent) is the stack's own: a Python Zenoh client with one runtime thread (``ZENOH_RUNTIME`` set to
``zenfdi.bus.zenoh_bus.ONE_THREAD_RUNTIME``, as the adapter runs) that moves the same messages and does
nothing else. Each of these is a child process of this script (the same file, ``--role``), tied to it
by a parent-death signal and killed by PID at the end:

- a router (a Zenoh session in router mode, Zenoh's default runtime as the project's router) on a free
  loopback TCP port; every session here is configured by zenfdi.bus.zenoh_bus.zenoh_config;
- the team (one runtime thread too): every period each robot's ``geometry_msgs/msg/PoseStamped`` on its
  rmw_zenoh data key, real CDR bytes (zenfdi.ros2.messages) with the header stamped just before the put
  and the 33-byte rmw_zenoh attachment, then each robot's zenfdi ``Command`` on ``robot/<i>/cmd`` (real
  msgpack, standing for the agents' commands), each at its agent's tick: robot i (i - 1) ms after the
  grid's tick k / rate (the agents' stagger step of agents/process.py, in robot order rather than the
  agents' graph order: the same five arrivals a period the adapter sees), the poses half a period after
  it; the forwarder's Twist loop keeps the same grid, as the adapter's does in a run;
  it also subscribes to the Twists, as a team does;
- the probe (its own client, the default runtime, as bench/ros2.py's probe): every pose both on the
  ROS 2 key (the direct path, team -> router -> probe) and on the zenfdi key the forwarder republishes
  it on (team -> router -> forwarder -> router -> probe), each aged from its header stamp;
- the forwarder, the measured process, in one of three arms:
  ``idle``    the session only;
  ``forward`` a callback subscriber per robot's pose (``Callback(..., indirect=False)``, as the adapter's)
              that republishes the payload's bytes on ``zenfdi/<run>/robot/<i>/pose``;
  ``full``    forward, and a main thread at the rate (zenfdi.shell.FixedRate) that drains one
              ``FifoChannel`` subscription per robot's command and puts one Twist (its CDR size) with an
              rmw_zenoh attachment per robot: the adapter's flow, without its decoding, state and outlet;
  ``commanded`` forward, and each robot's Twist put from its command's callback as the command comes
              (no main thread, no command period): the other design, for comparison.

Measured per arm over ``--duration`` s after ``--warmup`` s: the forwarder's CPU in cores (fraction of
one; utime + stime of /proc/<pid>/stat, every thread, counted in clock ticks: at 100 a second, 0.1 % of
a core over a 10 s window), its context switches a second (all its threads) and its threads, the
pose's p50 / p99 age at the probe on each path, and ``added_p99_ms``, the through path's p99 minus the
direct path's, as bench/ros2.py defines what the adapter adds. The through path's poses and the Twists
a second are there to show the flow was whole. Arms are interleaved, their order rotated run by run,
so that drifts of the machine's load hit all alike; the router, team and probe stay up across runs,
each arm gets a new forwarder.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import math
import os
import queue
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, NoReturn

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from zenfdi.agents.process import STAGGER_SPREAD, STAGGER_STEP  # noqa: E402
from zenfdi.bus.zenoh_bus import ONE_THREAD_RUNTIME, zenoh_config  # noqa: E402
from zenfdi.endpoints import free_port  # noqa: E402
from zenfdi.processes.linux import set_parent_death_signal  # noqa: E402
from zenfdi.ros2 import attachment  # noqa: E402
from zenfdi.ros2.messages import POSE_STAMPED, TWIST, StampedPose, decode_pose, encode_pose_stamped, encode_twist  # noqa: E402
from zenfdi.ros2.topics import data_key  # noqa: E402
from zenfdi.shell import FixedRate, StopFlag  # noqa: E402
from zenfdi.wire import messages as msg  # noqa: E402
from zenfdi.wire.codec import Header  # noqa: E402
from zenfdi.wire.keys import Keys  # noqa: E402

ARMS = ("idle", "forward", "full", "commanded")
RUN = "bench-ros2-floor"  # the run id of the zenfdi keys
DOMAIN = 0
READY = "ready"
START_WITHIN_S = 30.0  # s a child has to say it is ready, a probe to answer
_STAMP_AT = 4  # the header stamp (int32 sec, uint32 nanosec) right after the CDR encapsulation header


def pose_key(robot: int) -> str:
    return data_key(DOMAIN, f"/robot{robot}/pose", POSE_STAMPED)


def twist_key(robot: int) -> str:
    return data_key(DOMAIN, f"/robot{robot}/cmd_vel", TWIST)


def gid_of(name: str) -> bytes:
    """A 16-byte GID for an attachment (which GID it is costs nothing here)."""
    return hashlib.blake2b(name.encode(), digest_size=16).digest()


def client(endpoint: str) -> zenoh.Session:
    return zenoh.open(zenoh_config("client", connect=[endpoint]))


def say(line: str) -> None:
    print(line, flush=True)


def sleep_for_ever() -> NoReturn:
    """Until the parent kills this process (or dies: the parent-death signal)."""
    while True:
        time.sleep(3600.0)


# --- the children ----------------------------------------------------------------------------------


def run_router(endpoint: str) -> None:
    session = zenoh.open(zenoh_config("router", listen=[endpoint]))
    say(READY)
    try:
        sleep_for_ever()
    finally:
        session.close()


POSE_PHASE = 0.5  # of a period: when the team stamps its poses after the grid's ticks


def on_grid(period: float) -> float:
    """The next wall time k * period: the team's commands (the agents' ticks) and the forwarder's Twist
    loop (the adapter's) keep the same grid, as they do in a run, in every run of the bench."""
    return math.ceil(time.time() / period) * period


def let_go(_sample: zenoh.Sample) -> None:
    """A sample received and not looked at."""


def run_team(endpoint: str, robots: int, rate: float) -> None:
    """Each period: every robot's PoseStamped (stamped just before its put) with its attachment, then every
    robot's Command; the Twists are received and let go."""
    session = client(endpoint)
    keys = Keys(RUN)
    template = encode_pose_stamped(StampedPose(0, "map", 1.0, 2.0, 0.3))
    poses = [(session.declare_publisher(pose_key(i)), gid_of(f"team/pose/{i}")) for i in range(1, robots + 1)]
    commands = [session.declare_publisher(keys.cmd(i)) for i in range(1, robots + 1)]
    kept = [
        session.declare_subscriber(twist_key(i), zenoh.handlers.Callback(let_go, indirect=False))
        for i in range(1, robots + 1)
    ]
    say(READY)
    period = 1.0 / rate
    # the agents' ticks' spread (agents/process.py), within the half period before the next poses
    stagger = min(STAGGER_STEP, STAGGER_SPREAD * period / robots, POSE_PHASE * period / robots)
    clock = FixedRate(start=on_grid(period) + POSE_PHASE * period, period=period, stop=StopFlag())
    u = np.array([0.1, -0.05])
    while (tick := clock.next_tick()) is not None:
        payload = bytearray(template)
        for publisher, gid in poses:
            now = time.time_ns()
            sec, nanosec = divmod(now, 1_000_000_000)
            payload[_STAMP_AT : _STAMP_AT + 8] = sec.to_bytes(4, "little") + nanosec.to_bytes(4, "little")
            publisher.put(bytes(payload), attachment=attachment.encode(tick + 1, now, gid))
        ticked = clock.start - POSE_PHASE * period + (tick + 1) * period  # the agents' next tick
        for robot, publisher in enumerate(commands, start=1):
            time.sleep(max(0.0, ticked + (robot - 1) * stagger - time.time()))  # each agent ticks at its phase
            publisher.put(msg.encode(msg.Command(Header(robot, tick, tick * period, time.time()), u)))
    del kept  # held until here: the Twists are subscribed to as long as the team publishes


class TwistOut:
    """One robot's Twist, put from its command's callback (the ``commanded`` arm)."""

    def __init__(self, publisher: zenoh.Publisher, gid: bytes) -> None:
        self.publisher, self.gid, self.sent = publisher, gid, 0
        self.twist = encode_twist(0.1, 0.0, -0.05)

    def on_command(self, sample: zenoh.Sample) -> None:
        sample.payload.to_bytes()
        self.sent += 1
        self.publisher.put(self.twist, attachment=attachment.encode(self.sent, time.time_ns(), self.gid))


def run_forwarder(endpoint: str, robots: int, rate: float, arm: str) -> None:
    """The measured client: see the module's docstring for what each arm does."""
    session = client(endpoint)
    keys = Keys(RUN)
    kept: list[zenoh.Subscriber] = []
    if arm in ("forward", "full", "commanded"):
        for robot in range(1, robots + 1):
            out = session.declare_publisher(keys.pose(robot))

            def forward(sample: zenoh.Sample, out: zenoh.Publisher = out) -> None:
                out.put(sample.payload.to_bytes())

            kept.append(session.declare_subscriber(pose_key(robot), zenoh.handlers.Callback(forward, indirect=False)))
    if arm == "commanded":
        for robot in range(1, robots + 1):
            twist_out = TwistOut(session.declare_publisher(twist_key(robot)), gid_of(f"adapter/twist/{robot}"))
            callback = zenoh.handlers.Callback(twist_out.on_command, indirect=False)
            kept.append(session.declare_subscriber(keys.cmd(robot), callback))
    if arm != "full":
        say(READY)
        sleep_for_ever()
    fifos = [session.declare_subscriber(keys.cmd(i), zenoh.handlers.FifoChannel(10_000)) for i in range(1, robots + 1)]
    twists = [(session.declare_publisher(twist_key(i)), gid_of(f"adapter/twist/{i}")) for i in range(1, robots + 1)]
    twist = encode_twist(0.1, 0.0, -0.05)
    say(READY)
    clock = FixedRate(start=on_grid(1.0 / rate), period=1.0 / rate, stop=StopFlag())
    while (tick := clock.next_tick()) is not None:
        for fifo in fifos:
            while fifo.try_recv() is not None:
                pass
        for publisher, gid in twists:
            publisher.put(twist, attachment=attachment.encode(tick + 1, time.time_ns(), gid))


class Ages:
    """The ages (s) of the poses one path delivered while recording."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.recording = False
        self.ages: list[float] = []

    def on_pose(self, sample: zenoh.Sample) -> None:
        now = time.time_ns()
        stamp = decode_pose(sample.payload.to_bytes(), POSE_STAMPED).stamp_ns
        with self.lock:
            if self.recording:
                self.ages.append(1e-9 * (now - stamp))

    def start(self) -> None:
        with self.lock:
            self.ages, self.recording = [], True

    def stop(self) -> list[float]:
        with self.lock:
            self.recording = False
            return self.ages


class Count:
    """The samples one subscription delivered while recording (the Twists: counted, not aged)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.recording = False
        self.count = 0

    def on_sample(self, _sample: zenoh.Sample) -> None:
        with self.lock:
            self.count += self.recording

    def start(self) -> None:
        with self.lock:
            self.count, self.recording = 0, True

    def stop(self) -> int:
        with self.lock:
            self.recording = False
            return self.count


def run_probe(endpoint: str, robots: int) -> None:
    """Answers ``start`` (record from now) and ``stop`` (a JSON line of what was recorded) on stdin."""
    session = client(endpoint)
    keys = Keys(RUN)
    direct, through, twists = Ages(), Ages(), Count()
    cb = zenoh.handlers.Callback
    kept = [
        session.declare_subscriber(f"{keys.root}/robot/*/pose", cb(through.on_pose, indirect=False)),
        *(session.declare_subscriber(pose_key(i), cb(direct.on_pose, indirect=False)) for i in range(1, robots + 1)),
        *(session.declare_subscriber(twist_key(i), cb(twists.on_sample, indirect=False)) for i in range(1, robots + 1)),
    ]
    say(READY)
    began = time.monotonic()
    for line in sys.stdin:
        command = line.strip()
        if command == "start":
            began = time.monotonic()
            for path in (direct, through, twists):
                path.start()
        elif command == "stop":
            span = time.monotonic() - began
            ages = np.array(direct.stop()), np.array(through.stop())
            say(json.dumps(figures_of_paths(*ages, twists.stop(), span)))
        else:
            say(json.dumps({"error": f"expected start or stop but found {command!r}"}))
    del kept
    session.close()


def figures_of_paths(direct: np.ndarray, through: np.ndarray, twists: int, span: float) -> dict[str, float | None]:
    def ms(ages: np.ndarray, q: float) -> float | None:
        return 1e3 * float(np.percentile(ages, q)) if ages.size else None

    d99, f99 = ms(direct, 99), ms(through, 99)
    return {
        "direct_p50_ms": ms(direct, 50),
        "direct_p99_ms": d99,
        "through_p50_ms": ms(through, 50),
        "through_p99_ms": f99,
        "added_p99_ms": None if d99 is None or f99 is None else f99 - d99,
        "direct_per_s": direct.size / span,
        "through_per_s": through.size / span,
        "twists_per_s": twists / span,
    }


# --- the parent ------------------------------------------------------------------------------------


TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """CPU s (user + system) of a process, every thread, from /proc/<pid>/stat (as bench/ros2.py reads it)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def switches(pid: int) -> int:
    """Context switches (voluntary or not) of a process's threads, from /proc/<pid>/task/*/status."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            status = (task / "status").read_text().splitlines()
        except OSError:
            continue  # the thread ended meanwhile
        total += sum(int(line.split()[1]) for line in status if "ctxt_switches:" in line)
    return total


def sample(pid: int) -> tuple[float, int]:
    return cpu_seconds(pid), switches(pid)


class BenchError(Exception):
    """A child that did not start or answer as expected."""


class Child:
    """A child process of this script in one role: its stdout lines read by a thread into a queue."""

    def __init__(self, name: str, role_args: list[str], one_thread: bool = False) -> None:
        self.name = name
        env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}  # the default runtime ...
        if one_thread:
            env["ZENOH_RUNTIME"] = ONE_THREAD_RUNTIME  # ... or the adapter's
        self.process = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), *role_args, "--parent", str(os.getpid())],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            preexec_fn=set_parent_death_signal,  # noqa: PLW1509 - prctl only: async-signal-safe
        )
        self.pid = self.process.pid
        self.lines: queue.Queue[str | None] = queue.Queue()
        assert self.process.stdout is not None
        threading.Thread(target=self._read, args=(self.process.stdout,), daemon=True).start()

    def _read(self, stream: IO[str]) -> None:
        with stream:
            for line in stream:
                self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def next_line(self, timeout: float = START_WITHIN_S) -> str:
        try:
            line = self.lines.get(timeout=timeout)
        except queue.Empty:
            raise BenchError(f"{self.name}: expected a line within {timeout:.0f} s but found none") from None
        if line is None:
            raise BenchError(f"{self.name}: expected a line but it ended (exit code {self.process.wait()})")
        return line

    def wait_ready(self) -> None:
        line = self.next_line()
        if line != READY:
            raise BenchError(f"{self.name}: expected {READY!r} but found {line!r}")

    def send(self, line: str) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(line + "\n")
        self.process.stdin.flush()

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        if self.process.stdin is not None:
            self.process.stdin.close()


def one_run(arm: str, endpoint: str, probe: Child, args: argparse.Namespace) -> dict[str, float | None]:
    """One forwarder in ``arm``: warm up, then its CPU and switches and the probe's ages over the window."""
    role = ["--role", "forwarder", "--endpoint", endpoint, "--arm", arm, "--robots", str(args.robots)]
    forwarder = Child(f"forwarder ({arm})", [*role, "--rate", str(args.rate)], one_thread=True)
    try:
        forwarder.wait_ready()
        time.sleep(args.warmup)
        probe.send("start")
        t0, c0, s0 = time.monotonic(), *sample(forwarder.pid)
        time.sleep(args.duration)
        t1, c1, s1 = time.monotonic(), *sample(forwarder.pid)
        probe.send("stop")
        paths = json.loads(probe.next_line())
        if "error" in paths:
            raise BenchError(f"probe: {paths['error']}")
        if forwarder.process.poll() is not None:
            raise BenchError(f"forwarder ({arm}): expected it running but it ended ({forwarder.process.returncode})")
        threads = len(list(Path(f"/proc/{forwarder.pid}/task").iterdir()))
    finally:
        forwarder.kill()
    span = t1 - t0
    return {"cores": (c1 - c0) / span, "switches_per_s": (s1 - s0) / span, "threads": float(threads), **paths}


def show(name: str, figures: dict[str, float | None]) -> None:
    text = ", ".join(f"{k} {'-' if v is None else f'{v:.3g}'}" for k, v in figures.items())
    print(f"{name}: {text}", flush=True)


def median_of(runs: list[dict[str, float | None]]) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for key in runs[0]:
        values = [v for r in runs if (v := r[key]) is not None]
        out[key] = statistics.median(values) if values else None
    return out


def measure(args: argparse.Namespace) -> None:
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, check=False, capture_output=True, text=True
    )
    print(f"commit {commit.stdout.strip() or '?'}", flush=True)
    print(time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), flush=True)
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    print(
        f"{args.robots} robots at {args.rate:g} Hz; forwarder ZENOH_RUNTIME={ONE_THREAD_RUNTIME}; "
        f"{args.warmup:g} s warm-up, {args.duration:g} s window",
        flush=True,
    )
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    flow = ["--endpoint", endpoint, "--robots", str(args.robots), "--rate", str(args.rate)]
    children: list[Child] = []
    try:
        router = Child("router", ["--role", "router", "--endpoint", endpoint])
        children.append(router)
        router.wait_ready()
        team = Child("team", ["--role", "team", *flow], one_thread=True)
        children.append(team)
        team.wait_ready()
        probe = Child("probe", ["--role", "probe", *flow])
        children.append(probe)
        probe.wait_ready()
        arms: dict[str, list[dict[str, float | None]]] = {arm: [] for arm in ARMS}
        for index in range(args.repeat):
            shift = index % len(ARMS)
            for arm in ARMS[shift:] + ARMS[:shift]:
                figures = one_run(arm, endpoint, probe, args)
                arms[arm].append(figures)
                show(f"{arm} #{index + 1}", figures)
        for arm, runs in arms.items():
            show(f"{arm} median of {len(runs)}", median_of(runs))
    finally:
        for child in reversed(children):
            with contextlib.suppress(OSError):
                child.kill()
    print(f"load average after: {os.getloadavg()[0]:.1f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="s measured per run of an arm")
    parser.add_argument("--repeat", type=int, default=3, help="runs per arm, interleaved")
    parser.add_argument("--robots", type=int, default=5)
    parser.add_argument("--rate", type=float, default=50.0, help="Hz of the poses, commands and Twists")
    parser.add_argument("--warmup", type=float, default=2.0, help="s from a forwarder's start to its window")
    parser.add_argument("--role", choices=("router", "team", "probe", "forwarder"), help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    parser.add_argument("--arm", choices=ARMS, default="idle", help=argparse.SUPPRESS)
    parser.add_argument("--parent", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.parent is not None and os.getppid() != args.parent:
        raise SystemExit(f"expected to run under the bench (pid {args.parent}) but it is gone")  # before prctl took
    if args.robots < 1 or args.rate <= 0 or args.duration <= 0 or args.repeat < 1 or args.warmup < 0:
        parser.error(f"expected robots >= 1, rate > 0, duration > 0, repeat >= 1, warmup >= 0 but found {vars(args)}")
    if args.role is None:
        measure(args)
    elif args.role == "router":
        run_router(args.endpoint)
    elif args.role == "team":
        run_team(args.endpoint, args.robots, args.rate)
    elif args.role == "probe":
        run_probe(args.endpoint, args.robots)
    else:
        run_forwarder(args.endpoint, args.robots, args.rate, args.arm)


if __name__ == "__main__":
    main()
