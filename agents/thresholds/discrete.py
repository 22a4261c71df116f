"""Thresholds for the observer as it runs: Euler steps at the agent rate, neighbours' Y of bounded age
(docs/math.md, "The observer as it runs" and its sections).

Per target robot k everything is N x N: ``M = L + e_k e_k^T``, the one-tick error map
``P = I - k_o dt M`` and the residual kernel ``Psi^s = M P^s``. Arrays are indexed (target k,
observer i, ...) unless said otherwise; times are ticks n (run time n dt).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from zenfdi.agents.thresholds.continuous import ExactTerms, grounded_laplacians
from zenfdi.graph import laplacian


def one_tick_maps(laplacian: np.ndarray, k_o: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(M_k, P_k)`` for every target k: (N, N, N) each."""
    grounded = grounded_laplacians(laplacian)
    return grounded, np.eye(laplacian.shape[0])[None] - (k_o * dt) * grounded


@dataclass(frozen=True)
class Weights:
    """What a threshold multiplies each term by (:func:`thresholds.exact_threshold`): the precompute may
    then stop once a closed-form tail is within ``TAIL_TOLERANCE`` of the thresholds it stands for."""

    initial_error_bound: float  # m, y_bar_0
    model_uncertainty: float  # m/s, eta_bar
    measurement_noise: float  # m, nu_bar (with the pose's own age)


TERMS_VERSION = 2  # of lagged_terms' numbers: part of their cache key
TAIL_TOLERANCE = 1e-3  # relative: the tail is at most this much above every threshold it stands for
ROUNDING = 1e-8  # relative allowance for the rounding of the sums the tails are computed from
BLOCK = 64  # ticks stepped at once by matrix powers (no lag, small teams)
CHECK_EVERY = 16  # ticks between tail checks when stepping tick by tick
GATHER_LIMIT = 8  # largest out-degree for which r A is summed neighbour by neighbour (else a matrix product)


class RightProduct:
    """``R -> R A`` for row vectors R (..., N) and the adjacency A: ``(R A)_l = sum_j R_j a_jl``, a sum
    over the robots j that receive from l, added one after the other, or a matrix product for dense
    graphs."""

    def __init__(self, adjacency: np.ndarray) -> None:
        count = adjacency.shape[0]
        receivers = [np.flatnonzero(adjacency[:, sender]) for sender in range(count)]
        width = max((len(r) for r in receivers), default=0)
        self.dense = adjacency.astype(float) if width > GATHER_LIMIT else None
        self.slots = np.full((max(width, 1), count), count, dtype=np.intp)  # count: a zero column
        for sender, robots in enumerate(receivers):
            self.slots[: len(robots), sender] = robots

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        if self.dense is not None:
            return rows @ self.dense
        padded = np.concatenate([rows, np.zeros((*rows.shape[:-1], 1))], axis=-1)
        total = padded[..., self.slots[0]]
        for slot in self.slots[1:]:
            total += padded[..., slot]
        return total


class TickSteps:
    """The rows ``r(n+1) = r(n) o alpha + k_o dt r(n - lags) A``, one tick at a time."""

    def __init__(self, rows: np.ndarray, adjacency: np.ndarray, alpha_rows: np.ndarray, gain: float, lags: int) -> None:
        self.rows, self.alpha_rows, self.gain, self.lags = rows, alpha_rows, gain, lags
        self.right = RightProduct(adjacency)
        self.degree = adjacency.sum(axis=1).astype(float)
        self.targets = np.arange(adjacency.shape[0])
        self.window = deque([np.zeros_like(rows)] * lags, maxlen=max(lags, 1))  # r(q) A, q = n - lags .. n - 1
        self.every = CHECK_EVERY

    def take(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``r M_k`` (1, O, K, N) and Gamma (1, O, K) of the current tick; then one tick on (``steps`` is 1)."""
        rows, targets = self.rows, self.targets
        product = self.right(rows)
        with_m = rows * self.degree - product  # r L, then + r_k e_k^T for M_k = L + e_k e_k^T
        gamma = rows[:, targets, targets]
        with_m[:, targets, targets] += gamma
        late = self.window[0] if self.lags else product
        self.rows = self.alpha_rows * rows + self.gain * late
        if self.lags:
            self.window.append(product)
        return with_m[None], gamma[None]

    def mass(self) -> np.ndarray:
        """(O, K): ``V(n) = ||r(n)||_1 + k_o dt sum_{q=n-lags}^{n-1} r(q) A 1``, never increasing."""
        delayed = sum((h.sum(axis=2) for h in self.window), np.zeros(self.rows.shape[:2]))
        return self.rows.sum(axis=2) + self.gain * delayed


class PowerSteps:
    """No lag: ``r(n + b) = r(n) P_k^b``, so ``r M_k`` and Gamma of ``BLOCK`` ticks at once are one matrix
    product with ``[P_k^b M_k, P_k^b e_k]`` for b < ``BLOCK``."""

    def __init__(self, rows: np.ndarray, grounded: np.ndarray, steps: np.ndarray) -> None:
        """``grounded`` M_k and ``steps`` P_k, (K, N, N) each."""
        self.rows = rows
        targets, count = steps.shape[0], steps.shape[1]
        powers = [np.broadcast_to(np.eye(count), steps.shape)]
        for _ in range(BLOCK):
            powers.append(powers[-1] @ steps)
        self.powers = np.stack(powers)  # (B + 1, K, N, N): P_k^b
        head = self.powers[:-1]
        columns = np.concatenate(
            [head @ grounded, head[:, np.arange(targets), :, np.arange(targets)].transpose(1, 0, 2)[..., None]], axis=-1
        )
        self.side = np.transpose(columns, (1, 2, 0, 3)).reshape(targets, count, BLOCK * (count + 1))
        self.every = BLOCK

    def take(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``r M_k`` (steps, O, K, N) and Gamma (steps, O, K) of the next ``steps`` <= ``BLOCK`` ticks."""
        batch, targets, count = self.rows.shape
        by_target = np.transpose(self.rows, (1, 0, 2))  # (K, O, N)
        both = (by_target @ self.side).reshape(targets, batch, BLOCK, count + 1)[:, :, :steps]
        both = np.transpose(both, (2, 1, 0, 3))  # (steps, O, K, N + 1)
        self.rows = np.transpose(by_target @ self.powers[steps], (1, 0, 2))
        return both[..., :count], both[..., count]

    def mass(self) -> np.ndarray:
        return self.rows.sum(axis=2)


def powers_pay(batch: int, count: int, ticks: int) -> bool:
    """Whether :class:`PowerSteps` is cheaper than :class:`TickSteps` for ``batch`` observers of ``count``
    robots over ``ticks`` ticks (measured costs: a flop of a matrix product about 0.5 ns, an element of
    an array operation about 1 ns and the operation itself about 3 us, 15 of them a tick)."""
    powers = (2 * BLOCK * count**4 + ticks * batch * count**3) * 0.5e-9
    by_tick = ticks * 15 * (batch * count**2 * 1e-9 + 3e-6)
    return powers < by_tick


def lagged_terms(
    adjacency: np.ndarray,
    k_o: float,
    dt: float,
    lags: int,
    ticks: int,
    observers: Sequence[int],
    weights: Weights | None = None,
) -> ExactTerms:
    """The three functions of n in the exact bound of the observer whose every neighbour value is
    exactly ``lags`` ticks older than the synchronous one (0: the lockstep runner's synchronous update;
    docs/math.md, "fixed-lag reception"), each (T, O, K) for the 0-based ``observers``, T <= ``ticks``.

    With a constant lag the residuals on block k follow a positive delayed recursion,
    ``rho^{n+1} = alpha o rho^n + k_o dt A rho^{n-lags} + e_k (dt w^n + nu^{n+1} - nu^n)``, whose
    fundamental matrix Phi >= 0 gives every term exactly. Each observer o steps its own rows
    ``r_{o,k}(n) = e_o^T Phi_k(n)`` (K, N): ``||r M_k||`` is the initial term, and their entry k is the
    response to e_k, ``Gamma_{o,k}(n)``, of the noise terms: eta ``dt sum_{s<n} Gamma(s)``, nu
    ``sum_{1<=s<=n} |Gamma(s) - Gamma(s-1)| / k_o`` (the s = 0 term is its delta_ik nu_bar). With no
    lag and a small team the rows come ``BLOCK`` ticks at a time from the powers of ``P_k``.

    With ``weights``, the table ends at the first checked tick n at which, for every observer, a
    closed-form tail that bounds every later value is within ``TAIL_TOLERANCE`` of the thresholds from
    n on: its last row is that tail, which holds for every later tick (docs/math.md, "computing it").
    """
    observers = list(observers)
    count = adjacency.shape[0]
    degree = adjacency.sum(axis=1).astype(float)
    alpha = 1.0 - k_o * dt * (degree[:, None] + np.eye(count))  # (N, K): alpha_j for target k
    if (alpha < 0).any():
        raise ValueError(f"k_o dt = {k_o * dt:g} is too large for this graph: an Euler step overshoots")
    targets = np.arange(count)
    batch = len(observers)
    rows = np.zeros((batch, count, count))  # r_{o,k}(0) = e_o (O, K, N)
    rows[np.arange(batch), :, observers] = 1.0
    stepper: TickSteps | PowerSteps
    if lags == 0 and powers_pay(batch, count, ticks):
        grounded, steps = one_tick_maps(laplacian(adjacency), k_o, dt)
        stepper = PowerSteps(rows, grounded, steps)
    else:
        stepper = TickSteps(rows, adjacency, alpha.T, k_o * dt, lags)
    tail = Tail(weights, adjacency, k_o, dt, lags, observers) if weights is not None else None
    eta_sum, nu_sum = np.zeros((batch, count)), np.zeros((batch, count))
    previous: np.ndarray | None = None  # Gamma(n - 1)
    out_initial: list[np.ndarray] = []
    out_eta: list[np.ndarray] = []
    out_nu: list[np.ndarray] = []
    n = 0
    while n < ticks:
        with_m, gamma = stepper.take(min(stepper.every if isinstance(stepper, PowerSteps) else 1, ticks - n))
        before = np.concatenate([gamma[:1] if previous is None else previous[None], gamma[:-1]])
        nu = np.cumsum(np.concatenate([nu_sum[None], np.abs(gamma - before)]), axis=0)[1:]  # one after the other
        out_initial.append(np.sqrt(np.einsum("...n,...n->...", with_m, with_m)))
        out_nu.append(nu / k_o)
        eta = np.cumsum(np.concatenate([eta_sum[None], dt * gamma]), axis=0)
        out_eta.append(eta[:-1])
        eta_sum, nu_sum, previous = eta[-1], nu[-1], gamma[-1]
        n += len(gamma)
        if tail is not None and n < ticks and n % stepper.every == 0:
            gamma_now = stepper.rows[:, targets, targets]
            tail.check(n, stepper.rows, stepper.mass(), eta_sum, (nu_sum + np.abs(gamma_now - previous)) / k_o)
            if tail.complete():
                break
    terms = ExactTerms(
        initial=np.concatenate(out_initial), eta_integral=np.concatenate(out_eta), nu_integral=np.concatenate(out_nu)
    )
    return tail.apply(terms) if tail is not None else terms


class Tail:
    """Closed-form bounds of every term from a tick n on, per observer (docs/math.md, "computing it"):

    - eta ``<= 1/k_o``: the DC gain, ``dt sum_s Gamma(s) = 1/k_o`` at every observer for every lag;
    - nu ``<= nu(n) + sum_{s>n} |Gamma(s) - Gamma(s-1)| / k_o``, that sum at most
      ``r(n) M^-1 |M e_k| = 2 (d_k + 1) ||r(n)||_1 - r_k(n)`` with no lag (``r(n + m) = r(n) P^m >= 0``),
      and at most ``2 sum_{s>=n} Gamma(s) = 2 (1/k_o - eta(n)) / dt`` for any lag;
    - initial ``||r(m) M_k|| <= c_k V(n)`` for m >= n, with ``c_k`` the largest row norm of M_k and
      ``V`` the non-increasing mass of :meth:`TickSteps.mass`.
    """

    def __init__(
        self, weights: Weights, adjacency: np.ndarray, k_o: float, dt: float, lags: int, observers: Sequence[int]
    ) -> None:
        self.weights, self.k_o, self.dt, self.lags = weights, k_o, dt, lags
        count = adjacency.shape[0]
        self.degree = adjacency.sum(axis=1).astype(float)
        plain = np.sqrt(self.degree**2 + self.degree)  # row j of L
        grounded = np.sqrt((self.degree + 1.0) ** 2 + self.degree)  # row k of M_k
        self.spread = np.array([max(grounded[k], np.delete(plain, k).max(initial=0.0)) for k in range(count)])
        self.delta = np.eye(count)[list(observers)]  # (O, K)
        self.found: dict[int, tuple[int, np.ndarray, np.ndarray, np.ndarray]] = {}  # observer row -> (n, tails)
        self.batch = len(observers)

    def check(self, n: int, rows: np.ndarray, mass: np.ndarray, eta: np.ndarray, nu: np.ndarray) -> None:
        """At tick n: ``rows`` r(n) (O, K, N), ``mass`` V(n), ``eta`` and ``nu`` the terms at n (O, K)."""
        k_o, dt = self.k_o, self.dt
        rest = np.maximum(1.0 / k_o - eta, 0.0) + ROUNDING / k_o  # dt sum_{s>=n} Gamma(s), rounded up
        if self.lags == 0:
            ahead = 2.0 * (self.degree + 1.0) * rows.sum(axis=2) - np.diagonal(rows, axis1=1, axis2=2)
            ahead = np.minimum(ahead, 2.0 * rest / dt)
        else:
            ahead = 2.0 * rest / dt
        up = 1.0 + ROUNDING
        eta_tail = np.full_like(eta, up / k_o)
        nu_tail = (nu + ahead / k_o) * up
        initial_tail = self.spread * mass * up
        y0, eta_bar, nu_bar = (
            self.weights.initial_error_bound,
            self.weights.model_uncertainty,
            self.weights.measurement_noise,
        )
        floor = nu_bar * self.delta + eta_bar * eta + k_o * nu_bar * nu  # below every threshold from n on
        bound = nu_bar * self.delta + y0 * initial_tail + eta_bar * eta_tail + k_o * nu_bar * nu_tail
        close = ((bound <= (1.0 + TAIL_TOLERANCE) * floor) & (floor > 0.0)).all(axis=1)
        for o in np.flatnonzero(close):
            self.found.setdefault(int(o), (n, initial_tail[o], eta_tail[o], nu_tail[o]))

    def complete(self) -> bool:
        return len(self.found) == self.batch

    def apply(self, terms: ExactTerms) -> ExactTerms:
        """The terms with each observer's tail from its tick on, cut after the last tail if all have one."""
        last = max(n for n, *_ in self.found.values()) if self.complete() else None
        fields = []
        for index, computed in enumerate((terms.initial, terms.eta_integral, terms.nu_integral)):
            values = computed if last is None else np.concatenate([computed[:last], np.zeros((1, *computed.shape[1:]))])
            for o, (n, *tails) in self.found.items():
                values[n:, o] = tails[index]
            fields.append(values)
        return ExactTerms(initial=fields[0], eta_integral=fields[1], nu_integral=fields[2])


@dataclass(frozen=True)
class Kernels:
    """The absolute residual kernels ``|Psi^s| = |M_k P_k^s|`` of every target k, exactly.

    P_k is nonnegative, so once ``Psi^s`` is entrywise nonnegative (at s = ``head`` at the latest, by
    Perron-Frobenius: the dominant mode of an irreducible nonnegative P is positive) every later
    ``Psi^s = Psi^head P^(s-head)`` is too: past the head the absolute values change nothing and any
    convolution with the kernel is the linear recursion ``Z <- P Z + b`` read through ``Psi^head``.
    """

    absolute: np.ndarray  # (head, K, N, N): |Psi^s| for s < head
    head_map: np.ndarray  # (K, N, N): Psi^head, nonnegative
    steps: np.ndarray  # (K, N, N): P_k
    gain: np.ndarray  # (K, N, N): G_k = dt sum_{s >= 0} |Psi^s|

    @property
    def head(self) -> int:
        return len(self.absolute)


def residual_kernels(laplacian: np.ndarray, k_o: float, dt: float, max_head: int = 1_000_000) -> Kernels:
    """The kernels of every target, up to the first s at which all of them are nonnegative."""
    grounded, steps = one_tick_maps(laplacian, k_o, dt)
    psi = grounded.copy()
    kept = []
    while (psi < 0.0).any():
        kept.append(np.abs(psi))
        psi = np.matmul(psi, steps)
        if len(kept) > max_head:
            raise ValueError(f"the residual kernels are not nonnegative after {max_head} ticks")
    absolute = np.stack(kept) if kept else np.zeros((0, *grounded.shape))
    # sum_{s >= head} Psi^s = Psi^head (I - P)^{-1} = Psi^head M^{-1} / (k_o dt)
    rest = np.matmul(psi, np.linalg.inv(grounded)) / (k_o * dt)
    gain = dt * (absolute.sum(axis=0) + rest)
    return Kernels(absolute=absolute, head_map=psi, steps=steps, gain=gain)


def lag_gain(kernels: Kernels, adjacency: np.ndarray, k_o: float, dt: float) -> np.ndarray:
    """(K,): spectral radius, per target, of ``dt (k_o^2 G_k + k_o I) A``, the loop gain of one lag."""
    count = adjacency.shape[0]
    loops = dt * (k_o**2 * kernels.gain + k_o * np.eye(count)[None]) @ adjacency[None]
    return np.array([max(abs(np.linalg.eigvals(loop))) for loop in loops])


def largest_admissible_lags(gains: np.ndarray) -> int:
    """The largest D with ``D * gain < 1`` for every target (the small-gain condition)."""
    worst = float(np.max(gains))
    return math.ceil(1.0 / worst) - 1 if worst > 0 else 10**9


def bootstrapped_threshold(
    exact: np.ndarray, kernels: Kernels, adjacency: np.ndarray, k_o: float, dt: float, lags: int
) -> np.ndarray:
    """Thresholds (T, O=N, K) that hold for any lags in 0..``lags`` ticks on every link, by induction
    over ticks (docs/math.md, "bootstrapping"); ``exact`` is the lag-0 bound (T, N observers, K targets).

        mu_i^n = exact_i^n + k_o^2 dt sum_{m<n} sum_j |Psi^{n-1-m}_ij| B_j^m + k_o B_i^n,
        B_j^m  = dt sum_l a_jl sum_{q=m-lags}^{m-1} mu_l^q.

    The convolution is exact: a direct sum over the kernel's head, the recursion of :class:`Kernels`
    after it.
    """
    ticks, count, _ = exact.shape
    if lags == 0:
        return exact.copy()
    head = kernels.head
    mu = np.zeros((ticks, count, count))  # (n, target k, observer i)
    cumulative = np.zeros((ticks + 1, count, count))  # sums of mu over ticks before n
    history = np.zeros((ticks, count, count))  # B^m (m, k, j)
    tail_state = np.zeros((count, count))  # Z^(n-head) = sum_{m <= n-1-head} P^(n-1-head-m) B^m, per target
    exact_kn = np.transpose(exact, (0, 2, 1))  # (n, k, i)
    for n in range(ticks):
        b_now = dt * np.einsum("jl,kl->kj", adjacency, cumulative[n] - cumulative[max(0, n - lags)])
        history[n] = b_now
        used = min(n, head)
        conv = np.einsum("skij,skj->ki", kernels.absolute[:used], history[n - used : n][::-1]) if used else 0.0
        if n - 1 - head >= 0:
            tail_state = np.einsum("kij,kj->ki", kernels.steps, tail_state) + history[n - 1 - head]
            conv = conv + np.einsum("kij,kj->ki", kernels.head_map, tail_state)
        mu[n] = exact_kn[n] + k_o**2 * dt * conv + k_o * b_now
        cumulative[n + 1] = cumulative[n] + mu[n]
    return np.transpose(mu, (0, 2, 1))
