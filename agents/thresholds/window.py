"""Thresholds of fixed-lag reception with a lag window (docs/math.md, "the lag window").

The receiver plays out ``Y_j^(n - D)`` at tick n (base lag D) and, when that one is late or lost, the
newest it holds, of lag d in [D, D + K]. Relative to the constant-lag-D observer the residual then
carries the movement of Y over the window, ``W_i^n = dt sum_j a_ij sum_{q=n-d}^{n-D-1} rho_j^q``
(at most K terms), which enters the constant-lag system as the residual input ``-k_o W``. Its
response goes through the kernel ``Psi(s) = (Phi(s+1) - Phi(s)) / (k_o dt)`` of the constant-lag
system (Phi its fundamental matrix), and bootstrapping over the window alone gives

    mu^n = exact_D^n + k_o B^n + k_o^2 dt sum_{m<n} |Psi(n-1-m)| B^m,
    B_i^m = dt sum_j a_ij sum_{q=m-D-K}^{m-D-1} mu_j^q,

which bounds every fault-free residual by induction over ticks (B^m needs mu only up to m - D - 1).
Arrays are indexed (target k, observer i, ...) unless said otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MAX_HEAD = 200_000  # ticks: the kernel must have settled its sign by then


@dataclass(frozen=True)
class WindowKernels:
    """``Psi(s)`` of the constant-lag-D observer, every target: the positive parts of its head, and what
    the tail needs.

    ``Delta(s) = Phi(s+1) - Phi(s)`` follows the positive delayed recursion of Phi, so once it is
    entrywise <= 0 on D + 1 consecutive ticks it stays so: from ``head`` on, ``|Psi| = -Psi``, and a
    convolution with ``|Psi|`` is the head's ``|Psi| + Psi`` minus the convolution with ``Psi`` itself,
    which is ``A X^(n-D) - Delta_k X^n`` for the driven state ``X^(n+1) = alpha o X^n + k_o dt A X^(n-D) + B^n``.
    """

    lags: int  # D
    positive: np.ndarray  # (head, K, N, N): |Psi(s)| + Psi(s) = 2 max(Psi(s), 0), s < head
    alpha: np.ndarray  # (K, N): 1 - k_o dt (d_i + delta_ik)
    self_weight: np.ndarray  # (K, N): d_i + delta_ik
    gain: np.ndarray  # (K, N, N): G = dt sum_s |Psi(s)| = I / k_o + 2 dt sum_{s<head} max(Psi(s), 0)

    @property
    def head(self) -> int:
        return len(self.positive)


def window_kernels(adjacency: np.ndarray, k_o: float, dt: float, lags: int) -> WindowKernels:
    """The kernels of the constant-lag-``lags`` observer, stepped until their sign settles."""
    count = adjacency.shape[0]
    g = k_o * dt
    degree = adjacency.sum(axis=1).astype(float)
    self_weight = degree[None, :] + np.eye(count)  # (K, N)
    alpha = 1.0 - g * self_weight
    if (alpha < 0).any():
        raise ValueError(f"k_o dt = {g:g} is too large for this graph: an Euler step overshoots")
    history = [np.zeros((count, count, count))] * lags + [np.broadcast_to(np.eye(count), (count, count, count)).copy()]
    # history[-1] = Phi(s), history[-1 - lags] = Phi(s - D): per target k, (K, N, N)
    positive: list[np.ndarray] = []
    nonpositive_run = 0
    s = 0
    while True:
        phi, late = history[-1], history[-1 - lags]
        following = alpha[:, :, None] * phi + g * np.einsum("ij,kjl->kil", adjacency, late)
        delta = following - phi
        positive.append(2.0 * np.maximum(delta, 0.0) / g)
        nonpositive_run = nonpositive_run + 1 if (delta <= 0.0).all() else 0
        history.append(following)
        if len(history) > lags + 1:
            history.pop(0)
        s += 1
        if nonpositive_run == lags + 1:
            break
        if s > MAX_HEAD:
            raise ValueError(f"the lag-{lags} kernels have not settled their sign after {MAX_HEAD} ticks")
    head = s - (lags + 1)  # Delta(q) <= 0 for every q >= head
    kept = np.stack(positive[:head]) if head else np.zeros((0, count, count, count))
    gain = np.eye(count)[None] / k_o + dt * kept.sum(axis=0)
    return WindowKernels(lags=lags, positive=kept, alpha=alpha, self_weight=self_weight, gain=gain)


def window_gain(kernels: WindowKernels, adjacency: np.ndarray, k_o: float, dt: float) -> np.ndarray:
    """(K,): spectral radius, per target, of ``dt (k_o I + k_o^2 G) A``: the loop gain of one tick of
    window, so that a window of K ticks is admissible iff ``K * gain < 1`` for every target."""
    count = adjacency.shape[0]
    loops = dt * (k_o * np.eye(count)[None] + k_o**2 * kernels.gain) @ adjacency[None]
    return np.array([max(abs(np.linalg.eigvals(loop))) for loop in loops])


def widest_window(gains: np.ndarray) -> int:
    """The largest K with ``K * gain < 1`` for every target (the small-gain condition)."""
    worst = float(np.max(gains))
    return math.ceil(1.0 / worst) - 1 if worst > 0 else 10**9


Run = tuple[int, int, int, int, int]  # (observer i, sender j, seq used, first tick, last tick), 0-based robots


def window_threshold(
    exact: np.ndarray,
    kernels: WindowKernels,
    adjacency: np.ndarray,
    k_o: float,
    dt: float,
    window: int,
    violations: Sequence[Run] = (),
    base: np.ndarray | None = None,
) -> np.ndarray:
    """Thresholds (T, O=N, K) that hold for every lag in [D, D + ``window``] on every link, by induction
    over ticks; ``exact`` (T, N observers, K targets) is the exact bound of the constant-lag-D observer.

    With ``violations`` (runs of ticks at which observer i used Y_j^seq beyond D + K) and ``base`` the
    window's own thresholds mu, it is instead the error term E that those violations add
    (docs/math.md, "a guarantee that comes back"): call it with ``exact`` zero; the movement of Y over
    the lags beyond the window, ``b_i^n = dt sum_{q=seq}^{n-D-K-1} (mu_j^q + E_j^q)``, enters B, and
    ``mu + E`` then bounds every fault-free residual of the run with those lags."""
    ticks, count, _ = exact.shape
    lags, head = kernels.lags, kernels.head
    g = k_o * dt
    mu = np.zeros((ticks, count, count))  # (n, target k, observer i)
    cumulative = np.zeros((ticks + 1, count, count))  # sum of mu (E, with violations) over ticks before n
    total = cumulative if base is None else np.zeros((ticks + 1, count, count))  # sum of mu + E
    history = np.zeros((count, ticks, count))  # B^m (k, m, j): a window of m is one view per target
    # the head's |Psi| + Psi, oldest lag first, as one (K, N, head N) matrix per target: the
    # convolution over the head is then one batched matrix-vector product with history[:, n - head : n]
    reversed_head = np.ascontiguousarray(
        np.transpose(kernels.positive[::-1], (1, 2, 0, 3)).reshape(count, count, head * count)
    )
    states = np.zeros((ticks + 1, count, count))  # X^n (n, k, j)
    exact_kn = np.transpose(exact, (0, 2, 1))
    base_kn = None if base is None else np.transpose(base, (0, 2, 1))
    active: dict[int, list[Run]] = {}
    for run in violations:
        for n in range(run[3], min(run[4], ticks - 1) + 1):
            active.setdefault(n, []).append(run)
    a_t = adjacency.T
    for n in range(ticks):
        upper, lower = max(0, n - lags), max(0, n - lags - window)
        b_now = dt * (cumulative[upper] - cumulative[lower]) @ a_t if window else np.zeros((count, count))
        for i, j, seq, _first, _last in active.get(n, ()):
            b_now[:, i] += dt * (total[max(n - lags - window, seq)] - total[seq])[:, j]
        history[:, n] = b_now
        used = min(n, head)
        conv = np.zeros((count, count))
        if used:
            recent = history[:, n - used : n].reshape(count, used * count, 1)
            conv = np.matmul(reversed_head[:, :, (head - used) * count :], recent)[..., 0]
        x_now, x_late = states[n], states[n - lags] if n >= lags else np.zeros((count, count))
        conv = conv - (x_late @ a_t - kernels.self_weight * x_now)  # minus sum_s Psi(s) B^(n-1-s)
        mu[n] = exact_kn[n] + k_o * b_now + k_o**2 * dt * np.maximum(conv, 0.0)
        cumulative[n + 1] = cumulative[n] + mu[n]
        if base_kn is not None:
            total[n + 1] = total[n] + mu[n] + base_kn[n]
        states[n + 1] = kernels.alpha * x_now + g * (x_late @ a_t) + b_now
    return np.transpose(mu, (0, 2, 1))
