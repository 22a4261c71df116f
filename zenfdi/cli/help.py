"""What ``zenfdi COMMAND --help`` says above and below the options: a description of the command and
examples that work as written from the repository's root. Kept apart from the options so that each
command's text reads as a whole."""

from __future__ import annotations

import argparse
import textwrap
from typing import Any

TOP = """\
Decentralized observer-based fault detection and isolation (Arrichiello, Marino and Pierri, IEEE
TCST 2015) for multi-robot teams: one OS process per robot over Zenoh (run), or the same code in
one deterministic process (simulate)."""

TOP_EXAMPLES = """\
examples:
  zenfdi run configs/paper-simulation.yaml --out results/paper-simulation
  zenfdi simulate configs/paper-simulation.yaml --out results/sim --seed 3
  zenfdi campaign configs/campaigns/delay-loss.yaml --out results/delay-loss --runner lockstep
  zenfdi COMMAND --help"""

COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": (
        "Run a scenario in the lockstep runner: the agents' and the plant's code on an in-memory bus in "
        "one process, deterministic for a seed, faster than real time. Writes the results folder "
        "(scenario.yaml, summary.json, alarms.jsonl, traces/, figures/, run.mcap) and prints the detection table.",
        "zenfdi simulate configs/paper-simulation.yaml --out results/sim\n"
        "zenfdi simulate configs/paper-simulation.yaml --out results/sim --force --seed 3 --threshold paper\n"
        "zenfdi simulate configs/paper-simulation.yaml --out results/d --set network.default.delay=0.1\n"
        "zenfdi simulate configs/paper-simulation.yaml --out results/live --force --live 0 --pace 2",
    ),
    "run": (
        "Run a scenario on the emulator: an orchestrator (here also the Zenoh router, policing every "
        "process with rules from the graph), a plant process and one agent process per robot, in real "
        "time. Writes the same results folder as simulate and prints the detection table.",
        "zenfdi run configs/paper-simulation.yaml --out results/paper-simulation\n"
        "zenfdi run configs/paper-simulation.yaml --out results/x --check\n"
        "zenfdi run configs/paper-simulation.yaml --out results/x --launch none --listen tcp/0.0.0.0:7447\n"
        "zenfdi run configs/paper-simulation.yaml --out results/live --live 0",
    ),
    "inject": (
        "Change a live emulator run: add a fault (it starts now unless it says start), end a fault by its "
        "index, or change a link. The orchestrator validates the request and answers.",
        "zenfdi inject --run live --connect tcp/127.0.0.1:7447 fault '{robot: 2, kind: stop}'\n"
        "zenfdi inject --run live --connect tcp/127.0.0.1:7447 end-fault 0\n"
        "zenfdi inject --run live --connect tcp/127.0.0.1:7447 link '{from: 1, to: 2, loss: 0.3}'",
    ),
    "compose": (
        "Write a docker-compose file for a scenario: one router service, the plant, the orchestrator "
        "and one service per robot, all from one image. `docker compose up --abort-on-container-exit "
        "--exit-code-from orchestrator` then runs the scenario once and ends with it.",
        "zenfdi acl configs/paper-simulation.yaml --run-id paper-simulation --out acl\n"
        "zenfdi compose configs/paper-simulation.yaml --run-id paper-simulation --force",
    ),
    "acl": (
        "Write the access control of a deployment: each router's configuration, the password "
        "dictionary and one credentials file per process (the folder holds every password: keep it "
        "private).",
        "zenfdi acl configs/paper-simulation.yaml --run-id x --out acl\n"
        "zenfdi acl configs/paper-simulation.yaml --run-id x --routers a b --tls mutual --out acl",
    ),
    "agent": (
        "Run one robot's agent process by hand (another host, compose): it joins the run's router, "
        "fetches the scenario from the orchestrator and runs until the stop.",
        "zenfdi agent --robot 3 --run x --connect tcp/localhost:7447 --credentials acl/credentials/robot-3",
    ),
    "plant": (
        "Run the plant process by hand (another host, compose): it integrates every robot and publishes "
        "their noisy poses.",
        "zenfdi plant --run x --connect tcp/localhost:7447 --credentials acl/credentials/plant",
    ),
    "ros2": (
        "Run the ROS 2 adapter by hand (another host, compose): it speaks rmw_zenoh's conventions, "
        "publishing each robot's estimate, FDI state and alarms as ROS 2 topics and, with a scenario's "
        "plant kind ros2, taking a real team's poses in and sending its cmd_vel out (docs/ros2.md).",
        "zenfdi ros2 --run x --connect tcp/localhost:7447 --credentials acl/credentials/ros2\n"
        "zenfdi ros2 --run x --connect tcp/localhost:7447 --ros-connect tcp/ROBOTS_HOST:7447",
    ),
    "router": (
        "Run a Zenoh router (a Python session in router mode). With --acl it polices its clients with "
        "the rules of a zenfdi acl folder; with --connect it joins another router as an edge.",
        "zenfdi router --listen tcp/0.0.0.0:7447 --acl acl\n"
        "zenfdi router --acl acl --name b --listen tcp/localhost:7447 --connect tcp/HOST_A:7447",
    ),
    "calibrate": (
        "Make the calibration file of the 'calibrated' threshold mode: the scenario without its faults, "
        "run --runs times in the lockstep runner on seeds from 1000000; the largest residual of each "
        "observer and target after --transient s, times --margin.",
        "zenfdi calibrate configs/paper-experiment.yaml --runs 5 --margin 1.5 --transient 10",
    ),
    "export": (
        "Write the run.mcap of a results folder (its Foxglove/Lichtblick recording: poses, paths, "
        "estimates, residuals against thresholds, alarms) from its traces, alarm log and summary, for a "
        "folder recorded before runs wrote one (docs/foxglove.md).",
        "zenfdi export results/paper-simulation\n"
        "zenfdi export results/paper-simulation --output /tmp/paper.mcap --start 1797600000",
    ),
    "plot": (
        "Draw the figures of a results folder again (into DIR/figures) from its traces, summary and "
        "alarm log, and print the files written.",
        "zenfdi plot results/paper-simulation",
    ),
    "thresholds": (
        "Print the largest admissible max_age of a scenario's graph and gains, the age bound the "
        "scenario asks for on a runner, and the steady thresholds mu_ik (row: observer i, column: "
        "target k) at it.",
        "zenfdi thresholds configs/paper-simulation.yaml\n"
        "zenfdi thresholds configs/paper-simulation.yaml --threshold paper\n"
        "zenfdi thresholds configs/paper-simulation.yaml --runner emulator --set network.default.delay=0.1",
    ),
    "campaign": (
        "Run a campaign: a base scenario, fixed overrides (set), variants and a grid of sweeps over any "
        "scenario field, times seeds; then DIR/campaign.csv, DIR/report.md and DIR/figures. Rerunning the "
        "same command resumes (only what is missing runs); a folder made by another runner, scenario or "
        "zenfdi release is refused. Key reference: docs/campaigns.md.",
        "zenfdi campaign configs/campaigns/delay-loss.yaml --out results/delay-loss --runner lockstep\n"
        "zenfdi campaign configs/campaigns/delay-loss.yaml --check\n"
        "zenfdi campaign configs/campaigns/delay-loss.yaml --out results/dl --scheduler tcp://HOST:8786",
    ),
}


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions wrapped, examples kept as written, and every option's default shown (those with
    a default worth saying: not None, False or an empty list)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("examples:"):
            return super()._fill_text(text, width, indent)
        return argparse.HelpFormatter._fill_text(self, text, width, indent)

    def _split_lines(self, text: str, width: int) -> list[str]:
        # never break inside a path or a name such as docker-compose.yml
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default: Any = action.default
        if (
            "%(default)" not in text
            and action.option_strings
            and default not in (None, False, [], argparse.SUPPRESS)
            and not isinstance(action, argparse._VersionAction)
        ):
            text += " (default: %(default)s)"
        return text


def examples(text: str) -> str:
    return "examples:\n" + "\n".join(f"  {line}" for line in text.splitlines())


def describe(parser: argparse.ArgumentParser, subcommands: dict[str, argparse.ArgumentParser]) -> None:
    """Put the descriptions and examples on the top parser and on every command's parser."""
    parser.description, parser.epilog = TOP, TOP_EXAMPLES
    for name, sub in subcommands.items():
        description, example = COMMANDS[name]
        sub.description, sub.epilog = description, examples(example)
