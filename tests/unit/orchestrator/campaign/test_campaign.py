"""Campaigns: validated before any run, resumable, with a table and a report."""

from __future__ import annotations

import csv
import shutil

import yaml

from tests.conftest import CONFIGS
from zenfdi.cli import main


def write_campaign(tmp_path, **changes) -> str:
    spec = {
        "name": "tiny",
        "base": str(CONFIGS / "paper-simulation.yaml"),
        "runner": "lockstep",
        "seeds": [0],
        "set": {"duration": 26.0},
        "sweep": {"network.default.delay": [0.0, 0.1]},
        "margins": [0.8, 1.0, 1.5],
        **changes,
    }
    path = tmp_path / "campaign.yaml"
    path.write_text(yaml.safe_dump(spec))
    return str(path)


def test_campaign_runs_resumes_and_reports(tmp_path, capsys):
    campaign, out = write_campaign(tmp_path), tmp_path / "out"
    assert main(["campaign", campaign, "--out", str(out), "--jobs", "2"]) == 0
    assert "2 runs (2 run now), 0 failed" in capsys.readouterr().out
    rows = list(csv.DictReader((out / "campaign.csv").open()))
    assert {(r["network.default.delay"], r["fault_robot"]) for r in rows} == {
        ("0.0", "3"),
        ("0.0", "2"),
        ("0.1", "3"),
        ("0.1", "2"),
    }
    delayed = next(r for r in rows if r["network.default.delay"] == "0.1" and r["fault_robot"] == "3")
    assert abs(float(delayed["measured_delay_p50_s"]) - 0.1) < 2e-4  # a quantile sketch: within 0.1 %
    report = (out / "report.md").read_text()
    assert "Threshold margin against false alarms" in report and (out / "figures" / "margin-sweep.png").exists()
    # resumable: nothing to do again; a lost (or half-written) run is the only one run again
    assert main(["campaign", campaign, "--out", str(out)]) == 0
    assert "2 runs (0 run now)" in capsys.readouterr().out
    run_folder = next((out / "runs").glob("p01-*")) / "seed-0"
    shutil.rmtree(run_folder)
    (run_folder.parent / ".tmp-seed-0").mkdir()
    assert main(["campaign", campaign, "--out", str(out)]) == 0
    assert "2 runs (1 run now)" in capsys.readouterr().out


def test_a_sweep_of_a_field_that_does_not_exist_fails_before_any_run(tmp_path, capsys):
    campaign = write_campaign(tmp_path, sweep={"network.default.dealy": [0.0, 0.1]})
    assert main(["campaign", campaign, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "network.default.dealy" in err, err
    assert not (tmp_path / "out" / "runs").exists()


def test_a_bad_value_or_campaign_key_names_the_field(tmp_path, capsys):
    assert (
        main(
            [
                "campaign",
                write_campaign(tmp_path, sweep={"network.default.loss": [0.1, 1.5]}),
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "network.default.loss" in err and "loss=1.5" in err, err
    assert main(["campaign", write_campaign(tmp_path, seeds=[]), "--out", str(tmp_path / "o")]) == 2
    assert "seeds" in capsys.readouterr().err
    assert main(["campaign", write_campaign(tmp_path, colour="red"), "--out", str(tmp_path / "o")]) == 2
    assert "colour" in capsys.readouterr().err


def test_a_killed_campaign_loses_nothing_finished(tmp_path, processes):
    import json
    import signal

    from tests.support.processes import Zenfdi, wait_until

    campaign = write_campaign(tmp_path, seeds=[0, 1, 2], sweep={"network.default.delay": [0.0, 0.1]})
    out = tmp_path / "out"
    first = Zenfdi("campaign", campaign, "--out", str(out), "--jobs", "1", registry=processes)
    assert wait_until(lambda: any((out / "runs").glob("*/seed-*/summary.json")), 120)
    first.signal(signal.SIGINT)
    assert first.wait(timeout=60) == 130
    assert "finished and kept; rerun the same command to resume" in first.lines[-1]
    finished = {p.parent for p in (out / "runs").glob("*/seed-*/summary.json")}
    assert 1 <= len(finished) < 6
    stamps = {p: (p / "summary.json").stat().st_mtime_ns for p in finished}
    for folder in finished:  # what finished is complete and readable
        assert json.loads((folder / "summary.json").read_text())["faults"]
    second = Zenfdi("campaign", campaign, "--out", str(out), "--jobs", "2", registry=processes)
    assert second.wait(timeout=300) == 0, second.lines[-5:]
    assert f"6 runs ({6 - len(finished)} run now), 0 failed" in "\n".join(second.lines)
    assert all((p / "summary.json").stat().st_mtime_ns == stamp for p, stamp in stamps.items())  # not run again


def test_an_emulator_report_says_how_many_ticks_its_agents_missed():
    from zenfdi.orchestrator.campaign.report import point_table

    def row(runner: str, seed: int, missed: float) -> dict:
        return {
            "point": "p00",
            "seed": seed,
            "runner": runner,
            "false_alarms": 0,
            "age_proven": True,
            "missed_tick_fraction": missed,
            "measured_loss": 0.0,
            "measured_delay_p50_s": 0.001,
            "y_age_p99_s": 0.02,
        }

    emulator = point_table([row("emulator", 0, 0.001), row("emulator", 1, 0.0312)])
    assert emulator[0].endswith("| missed ticks (worst seed) |")
    assert emulator[2].endswith("| 3.12% |")  # the worst seed, so that one loaded run cannot hide
    lockstep = point_table([row("lockstep", 0, 0.0)])
    assert "missed ticks" not in lockstep[0] and lockstep[2].count("|") == lockstep[0].count("|")


def test_a_campaign_table_gives_what_recovery_cost_in_runs_that_recover(tmp_path):
    from zenfdi.orchestrator.campaign.report import table_rows
    from zenfdi.orchestrator.campaign.spec import load_campaign
    from zenfdi.orchestrator.lockstep.runner import simulate

    spec = tmp_path / "c.yaml"
    spec.write_text(
        f"name: c\nbase: {CONFIGS / 'paper-simulation.yaml'}\nrunner: lockstep\nseeds: [0]\n"
        "set: {duration: 6.0, faults: [], network.default.delay: 0.03, network.default.loss: 0.3,"
        " agents.reception: fixed_lag}\n"
        "variants: {off: {}, on: {agents.recovery.enabled: true, agents.recovery.slack: auto}}\n"
    )
    _, runs = load_campaign(spec, "lockstep")
    rows = {}
    for run in runs:
        simulate(run.scenario, tmp_path / run.name, figures=False)
        rows[run.params["variant"]] = table_rows([run], [tmp_path / run.name])[0]
    assert "recovery_requests" not in rows["off"]
    on = rows["on"]
    assert on["recovery_requests"] > 0 and on["recovery_request_bytes"] > on["recovery_requests"]
    assert 0 < on["recovery_in_time"] <= on["recovery_replies"]
