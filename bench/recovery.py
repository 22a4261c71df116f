"""Benchmark: what recovery (docs/recovery.md) costs in CPU, A/B in one run: recovery off, then on,
alternately, on the same scenario (N robots on an undirected ring, fixed-lag reception, Bernoulli loss
on every link).

    python bench/recovery.py                       # N = 25 at 10 Hz, 30 % loss, 20 s, twice each
    python bench/recovery.py --robots 25 --rate 10 --loss 0.3 --duration 20 --repeat 2 --window auto
    python bench/recovery.py --lockstep-repeat 5 --skip-emulator   # the lockstep runner only, 5 pairs

For each run it prints, for the emulator (``zenfdi run``, real processes and Zenoh): the agents' steady
CPU (user + system, sampled from /proc between t = 3 s and 1 s before the end, in cores), the whole
command's CPU from the summary (children + orchestrator, start-up included), and the recovery's
figures (requests, answers, bytes, recovered in time, too late, redundant); for the lockstep runner:
the process CPU of ``simulate`` (thresholds from the cache), ``--lockstep-repeat`` pairs (its runs are
short, so more of them), and the CPU spent inside the recovery's methods in as many runs (``Inside``:
its own work, which the load blurs less than the difference of two runs). Then the ratio on / off of
the medians, and the load average at the end.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from emulator import WARMUP_S, cpu_seconds, launch, launchers_of, scenario
from machine import describe

from zenfdi.agents.recovery import Recovery
from zenfdi.orchestrator.lockstep.runner import simulate
from zenfdi.orchestrator.results.summary import Summary, read_summary
from zenfdi.scenario import scenario_from_dict

END_MARGIN_S = 1.0


def spec(robots: int, rate: float, duration: float, loss: float, recovery: bool, window: str = "0") -> dict:
    out = scenario(robots, rate, duration)
    out["name"] = f"bench-recovery-{robots}"
    out["agents"] = {**out["agents"], "reception": "fixed_lag", "recovery": {"enabled": recovery}}
    out["network"] = {"default": {"delay": 0.05, "loss": loss}}
    lag_window = window if window == "auto" else float(window)
    out["thresholds"] = {**out["thresholds"], "max_age": 0.5, "lag_window": lag_window}  # slack for a round trip
    return out


def figures(summary: Summary) -> str:
    """How far the run was beyond the bound (runs of ticks one sender's Y was used beyond it, and the
    ticks at which some agent was) and what recovery did."""
    rec, guarantee = summary.recovery, summary.guarantee
    outside = "no guarantee"
    if guarantee is not None:
        outside = (
            f"{guarantee.violation_runs} runs beyond the bound, at {100 * guarantee.violation_fraction:.1f} % of "
            "the ticks"
        )
    if rec is None:
        return outside
    return (
        f"{outside}; {rec.requests} requests ({rec.request_bytes / 1e3:.0f} kB), {rec.replies} answers "
        f"({rec.reply_bytes / 1e3:.0f} kB), {rec.in_time} in time, {rec.too_late} too late, "
        f"{rec.redundant} redundant, lost {rec.lost_request} + {rec.lost_reply} on the legs"
    )


def emulator_run(data: dict, duration: float) -> tuple[float, float, Summary] | None:
    """(agents' steady CPU in cores, the command's CPU in cores, summary)."""
    with tempfile.TemporaryDirectory(prefix="zenfdi-bench-") as tmp:
        path = Path(tmp) / "scenario.yaml"
        path.write_text(yaml.safe_dump(data))
        out = Path(tmp) / "out"
        argv = [sys.executable, "-m", "zenfdi", "run", str(path), "--out", str(out), "--wait", "300", "--no-figures"]
        process, watched, reader = launch(argv)
        steady = 0.0
        if watched.start_wall is not None:
            pids = {"orchestrator": process.pid, **watched.pids}
            pids.update({f"launcher-{pid}": pid for pid in launchers_of(process.pid, watched.pids)})
            time.sleep(max(0.0, watched.start_wall - time.time()) + min(WARMUP_S, duration / 4))
            first, t0 = cpu_seconds(pids), time.monotonic()
            time.sleep(max(0.0, watched.start_wall + duration - END_MARGIN_S - time.time()))
            last, window = cpu_seconds(pids), time.monotonic() - t0
            agents = [n for n in last if n.startswith("agent-") and n in first]
            steady = sum(last[n] - first[n] for n in agents) / window
        code = process.wait(timeout=duration + 600)
        reader.join(timeout=5)
        if code != 0 or watched.start_wall is None:
            print("  run failed: " + "\n".join(watched.lines[-15:]))
            return None
        summary = read_summary(out / "summary.json")
    timing = summary.timing
    total = (timing.cpu_s.children + timing.cpu_s.orchestrator) / timing.wall_s if timing else float("nan")
    return steady, total, summary


class Inside:
    """CPU time spent inside the recovery's per-tick methods (``Recovery.carry``, ``ask``, ``collect``,
    ``published``), summed over the team, while installed: a figure of the recovery's own work that
    the load of a shared machine blurs far less than the difference of two runs. Each call costs two
    ``time.process_time`` readings more (about 0.2 us each), counted in."""

    METHODS = ("carry", "ask", "collect", "published")

    def __init__(self) -> None:
        self.seconds = 0.0
        self._saved: dict[str, Any] = {}

    def __enter__(self) -> Inside:
        for name in self.METHODS:
            original = self._saved[name] = getattr(Recovery, name)
            setattr(Recovery, name, self._timed(original))
        return self

    def __exit__(self, *_exc: object) -> None:
        for name, original in self._saved.items():
            setattr(Recovery, name, original)

    def _timed(self, method: Callable[..., Any]) -> Callable[..., Any]:
        clock = time.process_time

        def timed(*args: Any, **kwargs: Any) -> Any:
            started = clock()
            try:
                return method(*args, **kwargs)
            finally:
                self.seconds += clock() - started

        return timed


def lockstep_run(data: dict, inside: Inside | None = None) -> tuple[float, Summary]:
    scenario_ = scenario_from_dict(data)
    with tempfile.TemporaryDirectory(prefix="zenfdi-bench-") as tmp:
        started = time.process_time()
        if inside is None:
            summary = simulate(scenario_, Path(tmp) / "out", figures=False)
        else:
            with inside:
                summary = simulate(scenario_, Path(tmp) / "out", figures=False)
        return time.process_time() - started, summary


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--robots", type=int, default=25)
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--loss", type=float, default=0.3)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeat", type=int, default=2, help="emulator runs of each side, alternating")
    parser.add_argument("--lockstep-repeat", type=int, default=5, help="lockstep runs of each side, alternating")
    parser.add_argument("--window", default="0", help="thresholds.lag_window: s, or auto (0: every loss asked for)")
    parser.add_argument("--skip-emulator", action="store_true")
    args = parser.parse_args()
    print(describe())
    print(f"command: {' '.join(['python', *sys.argv])}")
    sides = {False: "off", True: "on"}
    print(
        f"lockstep, N = {args.robots} at {args.rate:g} Hz, {100 * args.loss:g} % loss, lag window {args.window}, "
        f"{args.duration:g} s:"
    )
    lockstep_run(spec(args.robots, args.rate, args.duration, args.loss, True, args.window))  # fills the threshold cache
    cpu: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(args.lockstep_repeat):
        for side in (False, True):
            seconds, summary = lockstep_run(spec(args.robots, args.rate, args.duration, args.loss, side, args.window))
            cpu[side].append(seconds)
            print(f"  recovery {sides[side]:>3}: {seconds:.2f} s CPU; {figures(summary)}")
    print(f"  on / off: {statistics.median(cpu[True]) / statistics.median(cpu[False]):.3f} (medians)")
    shares = []
    for _ in range(args.lockstep_repeat):
        inside = Inside()
        data = spec(args.robots, args.rate, args.duration, args.loss, True, args.window)
        seconds, _summary = lockstep_run(data, inside)
        shares.append(inside.seconds / (seconds - inside.seconds))
        print(f"  inside recovery's methods: {inside.seconds:.3f} s of {seconds:.2f} s CPU")
    print(f"  recovery's own CPU / the rest of the run: {statistics.median(shares):.3f} (median)")
    if args.skip_emulator:
        print(f"load at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        return
    print(f"emulator, same scenario (agents' steady CPU, t = {WARMUP_S:g} s to {END_MARGIN_S:g} s before the end):")
    agents: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(args.repeat):
        for side in (False, True):
            done = emulator_run(
                spec(args.robots, args.rate, args.duration, args.loss, side, args.window), args.duration
            )
            if done is None:
                continue
            steady, total, summary = done
            agents[side].append(steady)
            print(
                f"  recovery {sides[side]:>3}: agents {steady:.3f} cores, command {total:.2f} cores; {figures(summary)}"
            )
    if agents[False] and agents[True]:
        ratio = statistics.median(agents[True]) / statistics.median(agents[False])
        print(f"  on / off (agents' steady CPU, medians): {ratio:.3f}")
    print(f"load at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
