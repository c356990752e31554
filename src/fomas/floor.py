r"""What plant noise and an input delay alone cost any controller: the noise floor.

The linear programs of :mod:`fomas.bound` leave the plant noise out. With an input delay
it sets a floor of its own. Follower ``i``'s input reaches the plant ``lag`` steps after
the controller decides it, so the increments ``dW`` of the last ``lag`` steps before a
time ``t_N`` reach ``e_i(t_N)`` through the open-loop dynamics only, whatever the
controller does. In the engine's discrete scheme (linear in the increments):

    e_i(t_N) = X + Z,    Z = sum_{j=1}^{l} G_j xi_{N-j},

with ``X`` a function of everything drawn before ``N - l`` (the controller's inputs
included), ``xi`` the standard normal draws, ``G_j`` the response of ``D^q z = A z``
``j`` steps after a unit draw (``sigma`` scaled; computed by fomas's own stepper, so
exactly the engine's discrete dynamics), and ``l = lag - 1`` draws (one fewer than the
lag, so the bound holds however the step's ends sample the input). ``Z`` is a centered
Gaussian independent of ``X``, with covariance ``Sigma = sum_j G_j G_j^T``. Then, for any
causal controller (any information, any law, any trigger):

* ``E ||e_i(t)||_inf >= E ||Z||_inf`` at every time: for a symmetric ``Z`` independent
  of ``X``, ``E f(X + Z) >= E f(Z)`` for every even convex ``f``;
* at ``K`` times spaced ``l`` steps or more, the errors' largest value dominates the
  largest of ``K`` independent copies of ``||Z||_inf`` (Anderson's inequality: a centered
  Gaussian is likeliest in a symmetric convex set when it is not shifted; applied time
  after time, each ``Z`` being independent of the past): ``E max_t ||e_i(t)||_inf`` is at
  least the mean of that largest copy, and the same holds over followers, whose
  increments are independent;
* any event of the form "the errors stay in a symmetric convex set at those ``K``
  times" has a probability at most the product of the unshifted Gaussian's: for "the
  swarm-average error below ``c``" Chernoff's bound at each time, for "every follower
  within a band" the product of the followers' ``P(||Z_i||_inf <= band)``.

The law of ``||Z||_inf`` is bounded block by block (states with no covariance between
them are independent): exact for blocks of one or two states, and for larger ones the
smallest of ``P(|Z_a| <= c, |Z_b| <= c)`` over their pairs. It is tabulated by
quadrature (to about 1e-14), and every sum over the table is rounded toward the safe
side.

The plant must be linear and time-invariant (no state-dependent fault), and the noise the
plant's Brownian term; a varying delay counts with its smallest value. Sensor noise,
spoofing and false data only take information away from the controller, so the floor
holds with them too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from fomas.errors import InputError

__all__ = [
    "RULED_OUT",
    "START",
    "UNLIKELY",
    "NoiseFloor",
    "noise_floor",
    "noise_kernel",
    "pair_cdf",
]

#: A claim any controller meets with a probability at most this is called unreachable.
RULED_OUT = 1e-6
#: ... and one met with a probability at most this is not called reachable (undecided).
UNLIKELY = 0.05
#: Steps from the start before a draw's response is shift-invariant: a Lubich start
#: correction weighs the first few nodes apart (the floor uses no draw before this).
START = 32


class _Draws:
    """A stand-in for :class:`fomas.fractional.noise.BrownianIncrements` that serves
    given draws (rows of steps)."""

    def __init__(self, draws: np.ndarray) -> None:
        self.draws = draws
        self.pos = 0

    def next(self) -> np.ndarray:
        out = self.draws[self.pos]
        self.pos += 1
        return out

    def take(self, m: int) -> np.ndarray:
        out = self.draws[self.pos : self.pos + m]
        self.pos += m
        return out


def noise_kernel(
    A: Any,
    sigma: Any,
    q: float,
    h: float,
    steps: int,
    solver: tuple = ("pece", "auto", "auto", 1e-12),
    run_steps: int = 0,
) -> np.ndarray:
    """The response ``G_j`` (``j = 1 .. steps``) of ``D^q z = A z`` to one unit draw of the
    Brownian term, as fomas's stepper integrates it.

    A draw ``xi`` at step ``d`` (the increment ``sigma sqrt(h) xi`` between steps ``d`` and
    ``d + 1``) moves the state at step ``d + j`` by ``G_j xi``. The model is linear and its
    weights shift-invariant away from ``t = 0``, so one run, with the draw far enough from
    the start that no start correction reaches it, gives every ``j``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        The follower's state matrix.
    sigma : float or array_like, shape (n,)
        The Brownian intensity of each state (per ``sqrt(s)``), ``>= 0``.
    q : float
        The order, in ``(1/2, 1]``.
    h : float
        The step, in seconds.
    steps : int
        How many steps after the draw, ``>= 1``.
    solver : tuple, optional
        ``(method, history, start, history_tol)``, the run's stepper.
    run_steps : int, optional
        The run's number of steps: the stepper is sized as the run's (its ``"auto"``
        history and its sum-of-exponentials modes are then the run's own).

    Returns
    -------
    numpy.ndarray, shape (steps, n, n)
        ``G[j - 1][:, a]``: the state ``j`` steps after a unit draw on state ``a``.

    Examples
    --------
    At ``q = 1`` with ``A = 0`` the scheme is Euler-Maruyama: a draw moves the state by
    ``sigma sqrt(h)`` for good.

    >>> import numpy as np
    >>> from fomas.floor import noise_kernel
    >>> G = noise_kernel(np.zeros((1, 1)), 0.5, 1.0, 0.01, 3)
    >>> np.round(G[:, 0, 0], 12)
    array([0.05, 0.05, 0.05])
    """
    from fomas.fractional import Stepper

    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (n,))
    if not np.any(sig > 0):
        return np.zeros((int(steps), n, n))
    lead = START  # zero steps first: a Lubich start correction reads the first nodes only
    total = lead + int(steps) + 1
    method, history, start, tol = solver
    st = Stepper(
        method, q=float(q), h=float(h), n_steps=max(total, int(run_steps)), history=history,
        start=start, tol=float(tol), sigma=np.tile(sig, (n, 1)), check=False,
    )  # fmt: skip
    st.init(np.zeros((n, n)), rng=np.random.default_rng(0))  # the draws are replaced
    draws = np.zeros((total + 1, n * n))
    draws[lead] = np.eye(n).reshape(-1)  # copy a: a unit draw on state a, at step `lead`
    st.noise = _Draws(draws)
    AT = np.ascontiguousarray(A.T)
    G = np.empty((int(steps), n, n))
    for k in range(total - 1):
        st.step(lambda t, y: y @ AT)
        j = k + 1 - lead  # steps since the draw
        if j >= 1:
            G[j - 1] = st.y.reshape(n, n).T  # column a: the copy with the draw on state a
    return G


#: Points of the grid on which each follower's law of ``||Z||_inf`` is tabulated.
GRID = 4001
#: Gauss-Legendre nodes of the inner integral of a pair's distribution function.
_GL = np.polynomial.legendre.leggauss(96)


def pair_cdf(cov: Any, c: Any) -> np.ndarray:
    """``P(|Z_a| <= c, |Z_b| <= c)`` for a centered Gaussian pair of covariance ``cov``
    ``(2, 2)``, at each ``c`` (>= 0): the law of the wider of the two times the
    conditional one of the other (Gauss-Legendre over ``|z_a| <= min(c, 8 s_a)``, to
    about 1e-14 against the exact bivariate law, correlation 0.9999 included).

    Parameters
    ----------
    cov : array_like, shape (2, 2)
        The pair's covariance (positive semi-definite).
    c : array_like
        The half-widths, ``>= 0``.

    Returns
    -------
    numpy.ndarray
        The probabilities, shaped like ``c``.

    Examples
    --------
    Independent standard pairs: the square of ``P(|Z| <= 1) = 0.6827``.

    >>> import numpy as np
    >>> from fomas.floor import pair_cdf
    >>> np.round(pair_cdf(np.eye(2), [0.0, 1.0]), 4)
    array([0.    , 0.4661])
    """
    from scipy import special

    C = np.asarray(cov, dtype=float)
    c = np.atleast_1d(np.asarray(c, dtype=float))
    if C[1, 1] > C[0, 0]:  # the wider one outside: the inner law's edge then lies beyond c
        C = C[::-1, ::-1]
    sa, sb = math.sqrt(max(C[0, 0], 0.0)), math.sqrt(max(C[1, 1], 0.0))
    if sa == 0.0 or sb == 0.0:  # one of the two is 0: the other's law alone
        s = max(sa, sb)
        return special.erf(c / (s * math.sqrt(2.0))) if s > 0 else (c >= 0).astype(float)
    r = min(1.0, max(-1.0, C[0, 1] / (sa * sb)))
    sc = sb * math.sqrt(max(0.0, 1.0 - r * r))
    half = np.minimum(c, 8.0 * sa)[:, None]
    x = half * _GL[0][None, :]  # (len(c), nodes)
    w = half * _GL[1][None, :]
    dens = np.exp(-0.5 * (x / sa) ** 2) / (sa * math.sqrt(2.0 * math.pi))
    mu = r * sb / sa * x
    cc = c[:, None]
    if sc <= 1e-12 * sb:  # Z_b a multiple of Z_a
        inner = (np.abs(mu) <= cc).astype(float)
    else:
        k = 1.0 / (sc * math.sqrt(2.0))
        inner = 0.5 * (special.erf((cc - mu) * k) - special.erf((-cc - mu) * k))
    return np.clip(np.sum(w * dens * inner, axis=1), 0.0, 1.0)


class _Law:
    """A distribution function ``F >= P(||Z||_inf <= c)`` of a follower's ``Z``, on a
    grid ``c_0 = 0 < ... < c_G``.

    The states fall into blocks that are independent (no covariance between them); ``F``
    is the product over the blocks of each block's bound: its exact law for one or two
    states, the smallest of its pairs' laws (each at least the block's) for more.
    """

    def __init__(self, cov: np.ndarray, top: float) -> None:
        self.c = np.linspace(0.0, top, GRID)
        self.F = np.ones(GRID)
        for block in _blocks(cov):
            if cov[block[0], block[0]] <= 0.0:  # a silent state: no bound from it
                continue
            pairs = [(a, b) for i, a in enumerate(block) for b in block[i + 1 :]] or [
                (block[0], block[0])
            ]
            F = np.ones(GRID)
            for a, b in pairs:
                F = np.minimum(F, pair_cdf(cov[np.ix_([a, b], [a, b])], self.c))
            self.F = self.F * F

    def at_most(self, c: float) -> float:
        """An upper bound of ``F(c)``: its value at the first grid point ``>= c``."""
        k = int(np.searchsorted(self.c, c))
        return float(self.F[k]) if k < self.F.size else 1.0

    def laplace(self, u: float) -> float:
        """An upper bound of ``E e^{-u Y}``: the mass ``F_0`` at 0, ``sum_k e^{-u c_k}
        (F_{k+1} - F_k)`` and the mass beyond the grid at its end (``e^{-u y}``
        decreases)."""
        dF = np.diff(self.F)
        return float(
            self.F[0]
            + np.sum(np.exp(-u * self.c[:-1]) * dF)
            + math.exp(-u * self.c[-1]) * (1.0 - self.F[-1])
        )


def _blocks(cov: np.ndarray) -> list[list[int]]:
    """The states grouped into blocks with no covariance between them (connected by
    nonzero entries), each in order."""
    n = cov.shape[0]
    seen, out = set(), []
    for a in range(n):
        if a in seen:
            continue
        block, todo = [], [a]
        seen.add(a)
        while todo:
            b = todo.pop()
            block.append(b)
            for j in np.flatnonzero(cov[b] != 0.0):
                if int(j) not in seen:
                    seen.add(int(j))
                    todo.append(int(j))
        out.append(sorted(block))
    return out


def _max_mean(laws: list, K: int) -> float:
    """A lower bound of ``E max`` of independent copies, ``K`` of each law in ``laws``:
    ``int_0^inf 1 - prod_i F_i(c)^K dc`` by its lower Riemann sum (the integrand
    decreases). The laws share their grid."""
    if not laws or K < 1:
        return 0.0
    c = laws[0].c
    with np.errstate(divide="ignore"):
        logF = K * np.sum([np.log(law.F) for law in laws], axis=0)
    return float(np.sum(-np.expm1(logF[1:])) * (c[1] - c[0]))


def _mean_below(laws: list, c: float) -> float:
    """An upper bound of ``P(mean_i Y_i < c)`` for independent ``Y_i`` of the ``laws``:
    Chernoff's, ``min_{u > 0} e^{u M c} prod_i E e^{-u Y_i}`` (1 where it does not bind).
    """
    from scipy import optimize

    M = len(laws)
    if M == 0 or c <= 0.0:
        return 0.0 if M else 1.0
    scale = max(float(law.c[-1]) for law in laws) / 20.0  # u spans the widest law's range

    def log_bound(logu: float) -> float:
        u = math.exp(logu) / scale
        return u * M * c + sum(math.log(max(law.laplace(u), 1e-300)) for law in laws)

    res = optimize.minimize_scalar(log_bound, bounds=(-8.0, 12.0), method="bounded")
    return float(math.exp(min(0.0, res.fun)))


@dataclass(frozen=True)
class NoiseFloor:
    """The noise floor of one scenario (see the module docstring).

    Parameters
    ----------
    lag : numpy.ndarray
        Shape ``(N,)``: each follower's input delay, in steps.
    draws : numpy.ndarray
        Shape ``(N,)``: the draws no controller can answer, one fewer than the
        smallest lag (0: no floor).
    cov : numpy.ndarray
        Shape ``(N, n, n)``: the covariance of each follower's ``Z``.
    h : float
        The run's step, in seconds.
    spacing : int
        Steps between the times the window bounds use (the draws, rounded up to a
        multiple of the saved samples' spacing).
    last : int
        The latest of those times, in steps (the last saved sample on that spacing).

    Examples
    --------
    One follower whose unanswered noise has a standard deviation of 0.01 on each of two
    independent states, every 30 steps over the last 3 s of a run at h = 0.01 s:

    >>> import numpy as np
    >>> from fomas.floor import NoiseFloor
    >>> nf = NoiseFloor(lag=np.array([26]), draws=np.array([25]),
    ...                 cov=np.array([1e-4 * np.eye(2)]), h=0.01, spacing=30, last=300)
    >>> nf.times(0.0), nf.times(2.0)  # from step 57 (25 draws after START), and from 200
    (9, 4)
    >>> np.round(nf.per_time, 4)  # E max(|Z_1|, |Z_2|) = 1.128 s, less the sum's rounding
    array([0.0113])
    """

    lag: np.ndarray
    draws: np.ndarray
    cov: np.ndarray
    h: float
    spacing: int
    last: int

    @property
    def std(self) -> np.ndarray:
        """``(N, n)``: the standard deviation of each state of ``Z``."""
        return np.sqrt(np.maximum(np.einsum("iaa->ia", self.cov), 0.0))

    def _grid_laws(self, top: float | None) -> list:
        """Each follower's bound of the law of ``||Z||_inf`` (a distribution function at
        least its own), on a grid to ``top`` (None: each on its own, to 12 of its
        standard deviations)."""
        cache: dict[bytes, _Law] = {}
        out = []
        for C in self.cov:
            s = float(np.sqrt(np.maximum(np.diag(C), 0.0)).max()) if C.size else 0.0
            t = top if top is not None else 12.0 * s
            key = C.tobytes()
            if key not in cache:
                cache[key] = _Law(C, t if t > 0 else 1.0)
            out.append(cache[key])
        return out

    @cached_property
    def _own(self) -> list:
        """The followers' laws, each on its own grid (a follower's own statements)."""
        return self._grid_laws(None)

    @cached_property
    def _shared(self) -> list:
        """The followers' laws on one grid, to 12 of the largest standard deviations (the
        swarm's largest error, a product over followers)."""
        top = float(self.std.max()) * 12.0 if self.std.size else 1.0
        return self._grid_laws(top if top > 0 else 1.0)

    @property
    def per_time(self) -> np.ndarray:
        """``(N,)``: no controller's ``E ||e_i(t)||_inf`` is below this, at any time
        ``draws + START`` steps or more after the start."""
        return np.array([_max_mean([law], 1) for law in self._own])

    def times(self, t_from: float) -> int:
        """How many of the bound's times lie in a window.

        Parameters
        ----------
        t_from : float
            The window's start, in seconds (it ends at the run's end).

        Returns
        -------
        int
            The times ``spacing`` steps apart, back from ``last``, in ``[t_from,
            t_end]`` and at least ``draws + START`` steps after the start (0 without a
            floor).
        """
        if self.spacing <= 0 or not np.any(self.draws > 0):
            return 0
        first = max(math.ceil(t_from / self.h - 1e-9), int(self.draws.max()) + START)
        if first > self.last:
            return 0
        return (self.last - first) // self.spacing + 1

    def window(self, t_from: float) -> np.ndarray:
        """Each follower's floor of its largest error on a window.

        Parameters
        ----------
        t_from : float
            The window's start, in seconds.

        Returns
        -------
        numpy.ndarray
            Shape ``(N,)``: no controller's ``E max_{t in [t_from, t_end]}
            ||e_i(t)||_inf`` is below it (the largest of :meth:`times` independent
            copies of ``||Z_i||_inf``).
        """
        K = self.times(t_from)
        return np.array([_max_mean([law], K) for law in self._own])

    def window_swarm(self, t_from: float) -> float:
        """The floor of the swarm's largest error on a window.

        Parameters
        ----------
        t_from : float
            The window's start, in seconds.

        Returns
        -------
        float
            No controller's ``E max_i max_{t in [t_from, t_end]} ||e_i(t)||_inf`` is
            below it (the followers' increments are independent).
        """
        return _max_mean(self._shared, self.times(t_from))

    def swarm_below(self, c: float, t_from: float) -> float:
        """How likely any controller keeps the swarm-average error below a threshold.

        Parameters
        ----------
        c : float
            The threshold on ``mean_i ||e_i(t)||`` (any norm at least the max-norm).
        t_from : float
            The window's start, in seconds.

        Returns
        -------
        float
            An upper bound of the probability that the average stays below ``c`` at
            every one of the :meth:`times` (Chernoff's bound at each, multiplied).
        """
        K = self.times(t_from)
        return _mean_below(self._own, c) ** K if K else 1.0

    def all_within(self, band: float, t_from: float) -> float:
        """How likely any controller keeps every follower within a band.

        Parameters
        ----------
        band : float
            The band on ``||e_i(t)||`` (any norm at least the max-norm).
        t_from : float
            The window's start, in seconds.

        Returns
        -------
        float
            An upper bound of the probability that every follower's error stays within
            ``band`` at every one of the :meth:`times`.
        """
        K = self.times(t_from)
        if not K:
            return 1.0
        logp = sum(math.log(max(law.at_most(band), 1e-300)) for law in self._own)
        return math.exp(K * logp)

    def to_dict(self, t0: float) -> dict[str, Any]:
        """The floor as plain numbers, lists and strings (``fomas bound --json``).

        Parameters
        ----------
        t0 : float
            The window's start, in seconds.

        Returns
        -------
        dict
            ``lag_steps``, ``draws``, ``spacing_steps``, ``times_in_window``,
            ``followers`` (each ``{"std", "any_time", "window_max"}``),
            ``swarm_mean_any_time``, ``swarm_window_max`` and ``means`` (what the
            numbers are).
        """
        per, win = self.per_time, self.window(t0)
        return {
            "lag_steps": [int(v) for v in self.lag],
            "draws": [int(v) for v in self.draws],
            "spacing_steps": int(self.spacing),
            "times_in_window": self.times(t0),
            "followers": [
                {"std": [float(v) for v in s], "any_time": float(a), "window_max": float(w)}
                for s, a, w in zip(self.std, per, win, strict=True)
            ],
            "swarm_mean_any_time": float(per.mean()) if per.size else 0.0,
            "swarm_window_max": self.window_swarm(t0),
            "means": "expected values over the noise, for any causal controller",
        }


def noise_floor(sc: Any, *, save_every: int | None = None) -> NoiseFloor | None:
    """The noise floor of a scenario, or None where it has none (no plant noise, an input
    delay of under two steps) or where it does not apply (a state-dependent fault). A
    varying delay counts with its smallest value at the run's steps.

    Parameters
    ----------
    sc : fomas.scenario.Scenario
        The scenario.
    save_every : int, optional
        The steps between the run's saved samples (default: the scenario's): the
        window's times are taken among them.

    Returns
    -------
    NoiseFloor or None

    Examples
    --------
    >>> from fomas.floor import noise_floor
    >>> from fomas.scenario import load
    >>> sc = load("example2").with_overrides(['trigger={ kind = "periodic" }'])
    >>> nf = noise_floor(sc)  # sigma = 0.04, tau = 0.25 s = 250 steps of 1 ms
    >>> int(nf.lag[0]), int(nf.draws[0]), nf.times(5.0)
    (250, 249, 61)
    >>> round(float(nf.per_time.mean()), 4)  # above the abstract's 0.02, at any time
    0.0286
    """
    from fomas.fractional import ConstantDelay

    sw = sc.swarm()
    sim = sc.data["simulation"]
    h, T = float(sim["h"]), float(sim["t_end"])
    N, n = sw.N, sw.agents.n
    sigma = np.broadcast_to(np.asarray(sw.sigma, dtype=float), (N, n))
    if not np.any(sigma > 0) or sw.delay is None:
        return None
    if sw.fault.Delta is not None:
        return None
    if isinstance(sw.delay, ConstantDelay):
        tau = np.broadcast_to(np.asarray(sw.delay(0.0), dtype=float).reshape(-1), (N,))
    else:  # a varying delay: its smallest value at the run's steps (the lag never shorter)
        steps = np.arange(round(T / h) + 1) * h
        tau = np.min([np.broadcast_to(np.asarray(sw.delay(t), float).reshape(-1), (N,))
                      for t in steps], axis=0)  # fmt: skip
    lag = np.ceil(tau / h - 1e-9).astype(np.int64)
    # one count for all: a follower's input may use another's state from its own lag
    # back, so the swarm's statements need every unanswered draw older than every lag
    draws = np.full(N, max(int(lag.min()) - 1, 0), dtype=np.int64)
    if not np.any(draws > 0):
        return None
    A = np.asarray(sw.agents.A, dtype=float).reshape(-1, n, n)
    solver = (sim["method"], sim["history"], sim["start"], float(sim["history_tol"]))
    cov = np.zeros((N, n, n))
    cache: dict[tuple, np.ndarray] = {}
    for i in range(N):
        if draws[i] == 0:
            continue
        Ai = A[min(i, A.shape[0] - 1)]
        key = (Ai.tobytes(), sigma[i].tobytes(), int(draws[i]))
        if key not in cache:
            G = noise_kernel(Ai, sigma[i], float(sw.q), h, int(draws[i]), solver, round(T / h))
            cache[key] = np.einsum("jak,jbk->ab", G, G)  # sum_j G_j G_j^T
        cov[i] = cache[key]
    every = int(sim.get("save_every", 1)) if save_every is None else int(save_every)
    if every < 1:
        raise InputError(f"`save_every` must be >= 1, got {save_every!r}")
    d = int(draws.max())
    spacing = -(-d // every) * every
    last = (round(T / h) // every) * every  # a saved sample (steps 0, every, 2 every, ...)
    return NoiseFloor(lag=lag, draws=draws, cov=cov, h=h, spacing=spacing, last=last)
