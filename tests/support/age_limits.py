"""What no threshold can beat: the worst fault-free residual of the newest-message observer for a given
age pattern (docs/math.md, "how far any bound can go").

For a fixed pattern of lags the residual is linear in the noise, so its supremum over admissible noise
is the l1 norm of its coefficients (attained by sign-aligned noise at the bounds): a lower bound on
every sound threshold of that age bound. The coefficients come from one backward (adjoint) pass
through the observer's own update rule, block k, initial errors left out.
"""

from __future__ import annotations

import itertools

import numpy as np

Switches = dict[tuple[int, int], int]  # (sender j, receiver i) 0-based -> tick from which the link is fresh


def worst_response(
    adj: np.ndarray, target: int, switch: Switches, lags: int, ticks: int, k_o: float, dt: float, nu: float, eta: float
) -> np.ndarray:
    """(observers,) m: sup over admissible noise of |rho_i^T| on block ``target`` when link (j, i) has
    lag ``lags`` before tick switch[(j, i)] and 0 from then on (a monotone, newest-message pattern),
    for every observer i, in one backward pass."""
    count = adj.shape[0]
    senders, receivers = np.nonzero(adj.T)  # arc j -> i as (sender j, receiver i)
    weights = adj[receivers, senders]
    switches = np.array([switch.get((int(j), int(i)), 0) for j, i in zip(senders, receivers, strict=True)])
    self_weight = adj.sum(axis=1) + np.eye(count)[target]
    gain = k_o * dt
    last = ticks - 1
    observers = np.arange(count)
    adjoint_next = np.zeros((count, count))  # [observer, robot]: d out / d Y^(n+1)
    reads = np.zeros((ticks + 1, count, count))  # d out / d Y_j^m through the later reads of Y_j^m
    adjoint_y_next = np.zeros(count)  # d out / d y^(n+1)
    total_nu, total_w = np.zeros(count), np.zeros(count)
    for n in range(last, -1, -1):
        g = np.eye(count) if n == last else gain * adjoint_next  # d out / d rho^n, per observer
        read = np.maximum(0, n - np.where(n < switches, lags, 0))
        np.add.at(reads, (read[:, None], observers[None, :], senders[:, None]), (g[:, receivers] * weights).T)
        total_nu += np.abs(g[:, target])
        total_w += np.abs(dt * adjoint_y_next)
        adjoint_y_next = adjoint_y_next + g[:, target]
        adjoint_next = adjoint_next - g * self_weight[None, :] + reads[n]
    return nu * total_nu + eta * total_w


def lower_bound(
    adj: np.ndarray,
    target: int,
    lags: int,
    ticks: int,
    k_o: float,
    dt: float,
    nu: float,
    eta: float,
    window: int = 100,
    step: int = 10,
    sweeps: int = 1,
) -> np.ndarray:
    """(observers,) m: per observer, the largest worst-case residual found over patterns that hold
    every link ``lags`` ticks stale and release links fresh at ticks in the last ``window`` (coordinate
    search); at least the lag-0 value."""
    count = adj.shape[0]
    arcs = [(j, i) for i in range(count) for j in range(count) if adj[i, j]]
    candidates = list(range(ticks - window, ticks + 1, step))

    def response(switch: Switches) -> np.ndarray:
        return worst_response(adj, target, switch, lags, ticks, k_o, dt, nu, eta)

    best = response({})
    for observer in range(count):
        switch = dict.fromkeys(arcs, ticks)  # stale to the end: a constant lag
        value = response(switch)[observer]
        for _sweep, arc in itertools.product(range(sweeps), arcs):
            for tick in candidates:
                trial = {**switch, arc: tick}
                got = response(trial)[observer]
                if got > value:
                    value, switch = got, trial
        best[observer] = max(best[observer], value)
    return best
