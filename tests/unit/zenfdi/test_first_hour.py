"""What a newcomer meets in the first hour: help that explains, errors that point to the fix, a
summary a person reads, and a campaign folder that never mixes runs of two kinds."""

from __future__ import annotations

import argparse
import json
import re

import pytest
import yaml

from tests.conftest import CONFIGS
from zenfdi import __version__
from zenfdi.cli import build_parser, main


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"zenfdi {__version__}"


@pytest.mark.parametrize("name", sorted(subcommands()))
def test_every_command_explains_itself_with_examples_and_every_option_with_help_and_default(name):
    parser = subcommands()[name]
    text = parser.format_help()
    assert parser.description and len(parser.description) > 60, name
    examples = text.split("examples:\n", 1)[1].splitlines()
    assert all(line.startswith("  zenfdi ") for line in examples if line.strip()), examples
    assert any(line.startswith(f"  zenfdi {name} ") for line in examples), examples
    for action in parser._actions:
        assert action.help, (name, action.option_strings or action.dest)
        if action.option_strings and action.default not in (None, False, [], argparse.SUPPRESS):
            assert f"(default: {action.default})" in " ".join(text.split()), (name, action.option_strings)


def test_the_examples_of_the_help_parse(capsys):
    """Every example line of every command's help is accepted by the parser as written."""
    parser = build_parser()
    for sub in subcommands().values():
        for line in sub.epilog.splitlines()[1:]:
            argv = [a.strip("'") for a in re.findall(r"'[^']*'|\S+", line.strip())][1:]
            parser.parse_args(argv)  # exits 2 on a bad example


@pytest.mark.parametrize(
    ("field", "near"),
    [
        ("agents.rat=3", "'rate'"),
        ("agent.rate=3", "'agents'"),
        ("network.default.dely=0.1", "'delay'"),
        ("thresholds.max_ag=0.1", "'max_age'"),
        ("faults.0.vectr=[1, 1]", "'vector'"),
        ("network.links=[{from: 1, to: 2, los: 0.3}]", "'loss'"),
    ],
)
def test_an_unknown_key_suggests_the_nearest_known_one(tmp_path, capsys, field, near):
    scenario = str(CONFIGS / "paper-simulation.yaml")
    assert main(["simulate", scenario, "--out", str(tmp_path / "o"), "--set", field, "--check"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"unknown key (did you mean {near}?)" in err, err


def test_an_unknown_key_with_nothing_near_says_so(tmp_path, capsys):
    scenario = str(CONFIGS / "paper-simulation.yaml")
    assert main(["simulate", scenario, "--out", str(tmp_path / "o"), "--set", "zzz=1", "--check"]) == 2
    assert "zzz: unknown key (expected one of the documented fields)" in capsys.readouterr().err


def test_the_summary_has_rounded_floats_and_one_alarm_count(tmp_path, capsys):
    out = tmp_path / "run"
    scenario = str(CONFIGS / "paper-simulation.yaml")
    assert main(["simulate", scenario, "--out", str(out), "--set", "duration=22", "--no-figures"]) == 0
    text = (out / "summary.json").read_text()
    data = json.loads(text)
    assert "alarms" not in data and data["alarms_raised"] >= 5  # robot 3 flagged by every observer
    mantissas = re.findall(r"(\d+\.\d+)(?:e[-+]?\d+)?", text)
    digits = [len(m.replace(".", "").lstrip("0")) for m in mantissas]
    assert digits and max(digits) <= 6, max(digits)
    assert data["faults"][0]["delay"]["median"] == round(data["faults"][0]["delay"]["median"], 2)
    capsys.readouterr()
    assert main(["plot", str(out)]) == 0  # and plot says what it wrote
    printed = capsys.readouterr().out
    assert "figures written to" in printed and "residuals-robot-3.png" in printed


# --- resuming a campaign --------------------------------------------------------------------------


def tiny_campaign(tmp_path, file: str = "campaign.yaml", **changes) -> str:
    spec = {
        "name": "tiny",
        "base": str(CONFIGS / "paper-simulation.yaml"),
        "runner": "lockstep",
        "seeds": [0],
        "set": {"duration": 21.0},
        "sweep": {"network.default.delay": [0.0]},
        "margins": [1.0],
        **changes,
    }
    path = tmp_path / file
    path.write_text(yaml.safe_dump(spec))
    return str(path)


def test_resuming_a_campaign_refuses_another_runner_scenario_or_release(tmp_path, capsys):
    campaign, out = tiny_campaign(tmp_path), tmp_path / "out"
    assert main(["campaign", campaign, "--out", str(out), "--jobs", "1"]) == 0
    report = (out / "report.md").read_text()
    capsys.readouterr()

    assert main(["campaign", campaign, "--out", str(out), "--runner", "emulator"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "expected a folder of emulator runs to resume but found 1 lockstep runs" in err
    assert (out / "report.md").read_text() == report  # nothing rewritten

    changed = tiny_campaign(tmp_path, "changed.yaml", set={"duration": 21.0, "agents.k_o": 2.5})
    assert main(["campaign", changed, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "ran another scenario" in err, err

    recorded = yaml.safe_load((out / "campaign.yaml").read_text())
    assert recorded["runner"] == "lockstep" and recorded["zenfdi"] == __version__
    (out / "campaign.yaml").write_text(yaml.safe_dump({**recorded, "zenfdi": "0.0.1"}))
    assert main(["campaign", campaign, "--out", str(out)]) == 2
    assert "found runs of zenfdi 0.0.1" in capsys.readouterr().err

    (out / "campaign.yaml").write_text(yaml.safe_dump(recorded))
    assert main(["campaign", campaign, "--out", str(out)]) == 0  # the same campaign resumes
    assert "1 runs (0 run now)" in capsys.readouterr().out
