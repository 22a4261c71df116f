"""Network impairments and runtime injection, measured on real Zenoh runs."""

from __future__ import annotations

import json

import pytest

from tests.conftest import CONFIGS
from tests.support.processes import RunProbe, Zenfdi, run_args
from zenfdi.endpoints import free_port

pytestmark = pytest.mark.integration

SCENARIO = str(CONFIGS / "paper-simulation.yaml")
# arcs: 1->2, 2->3, 3->4, 4->5, 5->1, 4->2. The partition {1,2,3} | {4,5} cuts 3->4 one way and
# 5->1, 4->2 the other; 1->2 (loss) and 2->3 (delay) are inside a group; 4->5 is left alone.
NETWORK = (
    "network={links: [{from: 1, to: 2, loss: 0.3}, {from: 2, to: 3, delay: 0.1}], "
    "partitions: [{groups: [[1, 2, 3], [4, 5]], start: 3.0, end: 6.0}]}"
)


def test_loss_delay_and_partition_do_what_they_say_on_their_links_only(tmp_path, processes):
    # newest-message reception: each link's age is its own (fixed-lag, the default under delay, plays
    # every link out at the same lag, which would hide what the untouched link does)
    sets = ["duration=10", "faults=[]", NETWORK, "agents.reception=newest"]
    run = Zenfdi(*run_args(SCENARIO, tmp_path, sets=sets), registry=processes)
    assert run.wait(timeout=120) == 0, "\n".join(run.lines[-20:])
    links = json.loads((tmp_path / "summary.json").read_text())["network"]["links"]
    lossy = links["1->2"]
    assert lossy["configured"]["loss"] == 0.3
    assert abs(lossy["measured_loss"] - 0.3) < 0.07, lossy  # 500 messages: sd 2 %
    assert lossy["dropped_cut"] == 0
    delayed = links["2->3"]
    assert 0.099 <= delayed["delay_s"]["p50"] <= 0.11, delayed["delay_s"]
    # at least the delay (within the sketch's 0.1 %: staggered ticks use a Y as soon as it is 5 periods
    # old, so the age is often exactly the delay) plus up to one period
    assert 0.1 * (1 - 1e-3) <= delayed["age_s"]["p50"] <= 0.1 + 0.02 + 0.01, delayed["age_s"]
    assert (
        links["3->4"]["configured"]["cut_windows"] == [[3.0, 6.0]] and links["1->2"]["configured"]["cut_windows"] == []
    )
    for name in ("3->4", "5->1", "4->2"):  # cut both ways for 3 s = 150 messages, then healed
        assert 140 <= links[name]["dropped_cut"] <= 160, (name, links[name])
        assert links[name]["delivered"] >= links[name]["offered"] - 160 - 2, (name, links[name])
    untouched = links["4->5"]
    assert untouched["dropped"] == 0 and untouched["age_s"]["p50"] < 0.03


def test_inject_adds_and_ends_a_fault_and_changes_a_link_in_a_live_run(tmp_path, processes):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    # --no-acl: the probe and the injector are clients without credentials
    args = run_args(SCENARIO, tmp_path, run_id="live", listen=endpoint, no_acl=True, sets=["duration=20", "faults=[]"])
    run = Zenfdi(*args, registry=processes)
    run.expect(r"t = 0 at ([0-9.]+)", 60)
    probe = RunProbe(endpoint, "live")
    probe.wait_run_time(2.0)
    common = ["--run", "live", "--connect", endpoint]
    added = Zenfdi("inject", *common, "fault", "{robot: 3, kind: additive, vector: [0.3, 0.3]}", registry=processes)
    assert added.wait(timeout=30) == 0, added.lines
    assert "fault 0 (additive on robot 3)" in added.lines[-1]
    link = Zenfdi("inject", *common, "link", "{from: 1, to: 2, loss: 1.0}", registry=processes)
    assert link.wait(timeout=30) == 0, link.lines
    bad = Zenfdi("inject", *common, "fault", "{robot: 9, kind: stop}", registry=processes)
    assert bad.wait(timeout=30) == 2 and "expected a robot in 1..5 but found 9" in bad.lines[-1]
    probe.wait_run_time(8.0)
    probe.close()
    ended = Zenfdi("inject", *common, "end-fault", "0", registry=processes)
    assert ended.wait(timeout=30) == 0, ended.lines
    assert run.wait(timeout=60) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    fault = summary["faults"][0]
    assert fault["injected"] and 2.0 <= fault["start"] < 4.0 and 8.0 <= fault["end"] < 10.0
    assert fault["detected_by_all"], fault["detected_by"]
    assert all(c is not None for c in fault["cleared_by"].values())
    assert [e["what"] for e in summary["timeline"]] == ["fault_injected", "link_changed", "fault_ended"]
    assert summary["network"]["links"]["1->2"]["dropped_loss"] > 300  # 1.0 loss from about t = 2.5 s
