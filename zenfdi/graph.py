"""Communication graph: adjacency, Laplacian and connectivity (paper Sec. II-A).

Convention (docs/math.md): ``a_ij = 1`` when there is an arc ``j -> i``, i.e. robot i *receives* from
robot j. Indices here are 0-based; robot numbers shown to users are 1-based.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from zenfdi.errors import ScenarioError

GRAPH_KINDS = ("arcs", "directed_ring", "ring", "complete", "line", "star")


def named_arcs(kind: str, count: int) -> list[tuple[int, int]]:
    """Arcs ``(j, i)`` (1-based, j -> i) of a named graph kind on ``count`` robots."""
    robots = range(1, count + 1)
    if kind == "directed_ring":
        return [(i - 1 if i > 1 else count, i) for i in robots]
    if kind == "ring":
        arcs = [(i, i % count + 1) for i in robots]
        return both_ways(arcs)
    if kind == "complete":
        return [(j, i) for i in robots for j in robots if i != j]
    if kind == "line":
        return both_ways([(i, i + 1) for i in range(1, count)])
    if kind == "star":
        return both_ways([(1, i) for i in range(2, count + 1)])
    raise ScenarioError(f"graph.kind: expected one of {', '.join(GRAPH_KINDS)} but found {kind!r}")


def both_ways(arcs: Iterable[tuple[int, int]]) -> list[tuple[int, int]]:
    """Every arc and its reverse, each once, in order of first appearance (a dict as an ordered set:
    a list's ``in`` made an undirected complete graph on 200 robots take a minute)."""
    out: dict[tuple[int, int], None] = {}
    for j, i in arcs:
        out[(j, i)] = None
        out[(i, j)] = None
    return list(out)


def adjacency(arcs: Sequence[tuple[int, int]], count: int) -> np.ndarray:
    """Adjacency ``A`` (count, count), ``A[i-1, j-1] = 1`` for each arc ``(j, i)``."""
    matrix = np.zeros((count, count))
    for j, i in arcs:
        matrix[i - 1, j - 1] = 1.0
    return matrix


def laplacian(adjacency_matrix: np.ndarray) -> np.ndarray:
    """In-degree Laplacian ``L = D_in - A`` (count, count)."""
    return np.diag(adjacency_matrix.sum(axis=1)) - adjacency_matrix


def _reached(adjacency_matrix: np.ndarray, start: int, forward: bool) -> set[int]:
    # forward: follow arcs j -> i (who hears start); backward: who start hears, transitively
    links = adjacency_matrix.T if forward else adjacency_matrix
    seen = {start}
    frontier = [start]
    while frontier:
        node = frontier.pop()
        for other in np.flatnonzero(links[node]):
            if int(other) not in seen:
                seen.add(int(other))
                frontier.append(int(other))
    return seen


def check_strongly_connected(adjacency_matrix: np.ndarray) -> None:
    """Raise :class:`ScenarioError` naming the robots whose information cannot reach everyone.

    The observer converges only if every robot's data reaches every other robot (Sec. III).
    """
    count = adjacency_matrix.shape[0]
    everyone = set(range(count))
    unreached = everyone - _reached(adjacency_matrix, 0, forward=True)
    if unreached:
        names = ", ".join(str(r + 1) for r in sorted(unreached))
        raise ScenarioError(
            f"graph: expected a strongly connected graph but robots {names} cannot be reached from robot 1"
        )
    unheard = everyone - _reached(adjacency_matrix, 0, forward=False)
    if unheard:
        names = ", ".join(str(r + 1) for r in sorted(unheard))
        raise ScenarioError(
            f"graph: expected a strongly connected graph but robot 1 cannot be reached from robots {names}"
        )
