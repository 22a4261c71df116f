"""Per-link statistics of a run: what was configured beside what the receivers measured."""

from __future__ import annotations

from collections.abc import Mapping

from zenfdi.network import cut_windows
from zenfdi.orchestrator.results.summary import LinkFigures, NetworkFigures
from zenfdi.scenario import Scenario
from zenfdi.stats import AgentStats


def link_statistics(scenario: Scenario, agents: Mapping[int, AgentStats]) -> NetworkFigures:
    """Per directed link j -> i: its configured settings and cut windows, and the counts and
    latencies measured at the receiver i (None where the receiver reported nothing)."""
    links: dict[str, LinkFigures] = {}
    for j, i in scenario.listened_arcs():
        receiver = agents[i].links.get(str(j)) if i in agents else None
        windows = [[a, None if b == float("inf") else b] for a, b in cut_windows(scenario.network, j, i)]
        configured = {**scenario.network.settings(j, i).model_dump(mode="json"), "cut_windows": windows}
        dropped = (receiver.dropped_cut + receiver.dropped_loss) if receiver else 0
        links[f"{j}->{i}"] = LinkFigures(
            configured=configured,
            sent=agents[j].published if j in agents else None,
            offered=receiver.offered if receiver else None,
            dropped=dropped,
            dropped_cut=receiver.dropped_cut if receiver else None,
            dropped_loss=receiver.dropped_loss if receiver else None,
            measured_loss=dropped / receiver.offered if receiver and receiver.offered else None,
            duplicated=receiver.duplicated if receiver else None,
            delivered=receiver.received if receiver else None,
            stale=receiver.stale if receiver else None,
            latency_s=receiver.latency_s if receiver else None,
            delay_s=receiver.delay_s if receiver else None,
            age_s=receiver.age_s if receiver else None,
        )
    return NetworkFigures(links=links)
