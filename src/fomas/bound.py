r"""What any controller can reach: a lower bound on the containment error (SPEC §9).

For a linear follower ``D^q v = A v + B (rho sat(u(t - tau)) + f) + zeta(t)`` the input
reaches the plant only through ``w(t) = rho(t) sat(u(t - tau))``, and the containment
error ``e = v - alpha v_L`` is affine in ``w``:

    e(t) = e_free(t) + (G w)(t),

where ``e_free`` is the error with ``w = 0`` (the initial states' Caputo memory, the
bias, the disturbance, the leaders' motion, any state-dependent term of the scenario:
all known once the scenario's draws are made) and ``G`` the input's response. With
``w`` piecewise linear on a grid of ``grid_h`` seconds, every ``w`` a controller could
deliver (``rho u_min <= w <= rho u_max``, ``w = 0`` before the delayed input arrives)
is a point of a box, and

    min over w of max over grid times t in [t0, t_end] of ||e(t)||_inf

is a linear program. No causal controller with that input range does better, whatever
it knows: this is a lower bound for every law (noise excluded: it is not part of the
deterministic error). Joined by ``mean_i a_i(t) <= z``, ``a_i >= |e_ik|``, the
followers' programs bound the abstract's metric, the swarm-average error.

How it is computed (:func:`reach`):

* ``e_free``: the scenario simulated by fomas's own engine, on the run's draws, with the
  input held at zero (``K = 0``) and the plant noise off;
* ``G``: the responses of ``D^q x = A x + B_c g(t)``, ``x(0) = 0``, to a unit step and a
  unit ramp per input channel (:func:`fomas.fractional.solve`, the run's method and
  step). Every grid hat is a sum of shifted ramps (the first a step minus ramps), and a
  shift of the input shifts the response (the model is time-invariant), so two solves
  per channel give every column of ``G`` exactly as the solver integrates them;
* the programs: scipy's HiGHS (``linprog(method="highs")``), already a dependency and
  the fastest open solver scipy ships; a follower's program has about one variable per
  node and ``2 n`` rows per grid time, dense (the memory couples every node to every
  later time). The swarm's program is solved whole when it is small enough
  (:data:`DIRECT_NNZ`), else split by duality into a certified lower bound and the value
  an input reaches (see :func:`_swarm`; 0.4 % apart on Example 2).

The grid default (0.05 s) is fine enough on the shipped scenarios that halving it changes
no follower's bound by more than 2 % (a test shows it on Example 2).

Where the scenario has plant noise and an input delay, :func:`reach` also computes the
noise floor (:mod:`fomas.floor`): what the noise the delay leaves unanswered costs any
controller, in expectation and in probability; :func:`bound_claims` takes its word too.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from fomas._forked import fork_map
from fomas.errors import ConfigError, FomasWarning, InputError

__all__ = ["DEFAULT_GRID_H", "Reach", "annotate", "bound_claims", "check_window", "reach"]

#: Seconds between the nodes of the piecewise-linear input (and the sampled error).
DEFAULT_GRID_H = 0.05

#: What every bound assumes, printed with it.
ASSUMPTIONS = (
    "the controller knows every deterministic part of the scenario: its draws of the "
    "initial states, rho and the bias, the disturbance, the leaders' motion and the delay",
    "noise is excluded from the linear programs (plant and sensor noise, GPS spoofing, "
    "false data on links); the noise floor, where there is one, is the plant noise that "
    "the input delay leaves unanswered, in expectation and in probability, for any "
    "causal controller (fomas.floor)",
    "the delivered input w = rho sat(u(t - tau)) is piecewise linear on the grid and zero "
    "before the delayed input arrives; the error is sampled on the grid",
)


@dataclass(frozen=True)
class Reach:
    """The bounds of one realization of a scenario (see the module docstring).

    What :func:`reach` returns. Errors are in the units of the states; the maxima are
    over the output grid's times in ``[t0, t_end]``.

    Parameters
    ----------
    t0 : float
        Start of the window, in seconds (on the run's step grid).
    t_end : float
        End of the window, the run's end, in seconds.
    grid_h : float
        Seconds between the nodes of the piecewise-linear input (and between the
        sampled times), a multiple of the run's step.
    ids : numpy.ndarray
        The followers' ids, shape ``(N,)``.
    bounds : numpy.ndarray
        Shape ``(N,)``: ``bounds[i]`` is the smallest ``max_{t in [t0, t_end]}
        ||e_i(t)||_inf`` any controller can reach for follower ``ids[i]``.
    swarm_mean_bound : float or None
        The same for the swarm average ``mean_i ||e_i(t)||_inf`` (a certified lower
        bound); None when not computed.
    swarm_mean_reached : float or None
        What an input reaches for the swarm average (equal to ``swarm_mean_bound``
        when the program is solved whole; above it, the bound's accuracy, when it is
        split by duality); None when not computed.
    hull_bounds : numpy.ndarray or None
        Shape ``(N,)``: each follower's smallest distance (max-norm, on the positions)
        to the leaders' convex hull at ``t_end``; None when not computed.
    wall_time : float
        Seconds :func:`reach` took.
    problem : object, optional
        The programs' data (the input's response and the free error on the output
        grid), which :func:`bound_claims` reuses; not part of the repr or of
        comparisons.
    noise : fomas.floor.NoiseFloor, optional
        What the plant noise and the input delay alone cost any controller (None: the
        scenario has no such floor); not part of the repr or of comparisons.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.bound import Reach
    >>> b = Reach(
    ...     t0=5.0, t_end=20.0, grid_h=0.05, ids=np.arange(2), bounds=np.array([0.05, 0.07]),
    ...     swarm_mean_bound=0.058, swarm_mean_reached=0.058, hull_bounds=None, wall_time=1.2,
    ... )
    >>> float(b.bounds.max()), b.swarm_mean_bound
    (0.07, 0.058)
    """

    t0: float
    t_end: float
    grid_h: float
    ids: np.ndarray
    bounds: np.ndarray
    swarm_mean_bound: float | None
    swarm_mean_reached: float | None
    hull_bounds: np.ndarray | None
    wall_time: float
    problem: Any = field(default=None, repr=False, compare=False)
    noise: Any = field(default=None, repr=False, compare=False)

    def to_dict(self, claims: list | None = None) -> dict[str, Any]:
        """The JSON document of ``fomas bound``.

        Parameters
        ----------
        claims : list of dict, optional
            The claims' verdicts (:func:`bound_claims`), stored under ``"claims"``
            (an empty list when None).

        Returns
        -------
        dict
            ``t0``, ``t_end``, ``grid_h`` (s), ``norm`` (``"inf"``), ``followers`` (a
            list of ``{"id", "bound"}``, with ``"final_hull_distance_bound"`` when the
            hull bounds were computed), ``swarm_mean_bound``, ``swarm_mean_reached``,
            ``assumptions`` (what every bound assumes, in words), ``noise_floor``
            (:meth:`fomas.floor.NoiseFloor.to_dict` on ``[t0, t_end]``, or None) and
            ``claims``; only plain Python numbers, lists and strings.

        Examples
        --------
        >>> import numpy as np
        >>> from fomas.bound import Reach
        >>> b = Reach(
        ...     t0=5.0, t_end=20.0, grid_h=0.05, ids=np.arange(2), bounds=np.array([0.05, 0.07]),
        ...     swarm_mean_bound=0.058, swarm_mean_reached=0.058, hull_bounds=np.zeros(2),
        ...     wall_time=1.2,
        ... )
        >>> doc = b.to_dict()
        >>> doc["norm"], doc["t0"], doc["claims"]
        ('inf', 5.0, [])
        >>> doc["followers"][1]
        {'id': 1, 'bound': 0.07, 'final_hull_distance_bound': 0.0}
        """
        doc = {
            "t0": self.t0,
            "t_end": self.t_end,
            "grid_h": self.grid_h,
            "norm": "inf",
            "followers": [
                {"id": int(i), "bound": float(b)}
                for i, b in zip(self.ids, self.bounds, strict=True)
            ],
            "swarm_mean_bound": self.swarm_mean_bound,
            "swarm_mean_reached": self.swarm_mean_reached,
            "assumptions": list(ASSUMPTIONS),
            "noise_floor": None if self.noise is None else self.noise.to_dict(self.t0),
        }
        if self.hull_bounds is not None:
            for f, d in zip(doc["followers"], self.hull_bounds, strict=True):
                f["final_hull_distance_bound"] = float(d)
        doc["claims"] = list(claims or [])
        return doc


# ---------------------------------------------------------------------- the problem data


@dataclass
class _Problem:
    """The affine map ``w -> e`` of every follower on the output grid."""

    h: float
    Hs: int  # grid spacing in steps
    out_steps: np.ndarray  # (K,) the output grid (steps), t0 .. t_end
    e_free: np.ndarray  # (K, N, n)
    x_free_end: np.ndarray  # (N, n) the free state at t_end
    leaders_end: np.ndarray  # (M, n)
    position_index: tuple
    gains: dict  # key -> G (K, n, J, m)
    key: list  # per follower: its key in gains
    lo: list  # per follower: (J, m) bounds of w at the nodes
    hi: list
    ids: np.ndarray

    def G(self, i: int) -> np.ndarray:
        """Follower ``i``'s response matrix ``(K, n, J m)``."""
        g = self.gains[self.key[i]]
        return g.reshape(g.shape[0], g.shape[1], -1)

    def error(self, i: int, w: np.ndarray) -> np.ndarray:
        """``e_i`` on the output grid ``(K, n)`` for the node values ``w`` (J m,)."""
        return self.e_free[:, i] + self.G(i) @ w


def _arrivals(sw, h: float, N: int) -> np.ndarray:
    """The first step at which each follower's delayed input can be nonzero."""
    from fomas.fractional import ConstantDelay

    d = sw.delay
    if d is None:
        return np.zeros(N, dtype=np.int64)
    if isinstance(d, ConstantDelay):  # the engine's lag: ceil(tau / h)
        tau = np.broadcast_to(np.asarray(d(0.0), float).reshape(-1), (N,))
        return np.ceil(tau / h - 1e-9).astype(np.int64)
    out = np.full(N, -1, dtype=np.int64)
    for k in range(math.ceil(d.tau_max / h) + 3):
        tau = np.broadcast_to(np.asarray(d(k * h), float).reshape(-1), (N,))
        out[(out < 0) & (k * h - tau + 1e-9 >= 0)] = k
        if (out >= 0).all():
            break
    return np.where(out < 0, math.ceil(d.tau_max / h), out)


def _free_swarms(sw) -> tuple:
    """The swarm with its input held at zero and the plant noise off, twice over.

    The law becomes the plain law with zero gain and surface. In the first swarm every
    other part stays the scenario's: with no input, the trigger, the reference, the
    links and the sensors change only what the law is told, never the states, so the
    free response is the same as with an ideal reference; and the free run shares the
    compiled loop of the scenario's own run when its law is the plain law. The second
    also drops those parts (an ideal reference, a periodic trigger, no links, sensor
    noise or spoofing): the run to fall back on where the first fails."""
    from fomas.control.estimator import IdealReference
    from fomas.control.laws import PlainLaw
    from fomas.control.triggers import Periodic

    n, m = sw.agents.n, sw.agents.m
    free = replace(sw, controller=PlainLaw(K=0.0, C=np.zeros((m, n))), sigma=0.0)
    bare = replace(
        free, reference=IdealReference(), trigger=Periodic(), sensor_noise=None,
        gps_spoofing=(), links=None,
    )  # fmt: skip
    return free, bare


def _responses(A: np.ndarray, B: np.ndarray, q: float, h: float, n_steps: int, method: str):
    """Step and ramp responses ``(n_steps + 1, n, m)`` of ``D^q x = A x + B_c g(t)``."""
    from fomas.fractional import solve

    n, m = B.shape
    BT = np.ascontiguousarray(B.T)
    g = np.zeros((2, 1, 1))

    def f(t, y):  # y (2, m, n): [step, ramp] per channel
        g[0, 0, 0], g[1, 0, 0] = 1.0, t
        return y @ A.T + g * BT

    sol = solve(f, np.zeros((2, m, n)), n_steps * h, h, q, method=method)
    y = np.swapaxes(sol.y, 2, 3)  # (T, 2, n, m)
    return y[:, 0], y[:, 1]


def _gain(S: np.ndarray, R: np.ndarray, out_steps: np.ndarray, a: int, Hs: int, h: float):
    """``G (K, n, J, m)``: the response at the output steps to each node's unit hat
    (nodes ``a, a + Hs, ...`` up to the first at or after the last output step; the
    first a half hat), and
    the nodes."""
    last = int(out_steps[-1])
    nodes = np.arange(a, last + Hs, Hs)  # the last one at or after the last output
    if nodes.size == 0:
        return np.zeros((out_steps.size, S.shape[1], 0, S.shape[2])), nodes
    H, Hsec = Hs, Hs * h

    def at(resp, d):
        out = np.zeros(d.shape + resp.shape[1:])
        ok = d > 0
        out[ok] = resp[np.minimum(d[ok], resp.shape[0] - 1)]
        return out

    d = out_steps[:, None] - nodes[None, :]  # (K, J)
    full = at(R, d + H) - 2.0 * at(R, d) + at(R, d - H)
    full[:, :1] = at(S, d[:, :1]) * Hsec - at(R, d[:, :1]) + at(R, d[:, :1] - H)
    return np.moveaxis(full, 1, 2) / Hsec, nodes


def _problem(sc, t0: float, grid_h: float, realization: int, grid_point: int | None) -> _Problem:
    from fomas.seeds import realization_seeds
    from fomas.sim import simulate

    sim = sc.data["simulation"]
    h, T = float(sim["h"]), float(sim["t_end"])
    n_steps = round(T / h)
    Hs = max(1, round(grid_h / h))
    t0s = math.ceil(t0 / h - 1e-9)
    sw = sc.swarm()
    if sw.fault.Delta is not None:
        raise InputError(
            "`fault.Delta` (the state-dependent fault) makes the input's response "
            "time-varying; fomas bound handles time-invariant agents only"
        )
    N, n, m = sw.N, sw.agents.n, sw.agents.m
    out_steps = np.arange(t0s, n_steps + 1, Hs)
    if out_steps[-1] != n_steps:
        out_steps = np.append(out_steps, n_steps)
    save = math.gcd(Hs, t0s) if t0s else Hs
    key = () if grid_point is None else (int(grid_point),)
    seeds = realization_seeds(int(sim["seed"]), 1, start=realization, key=key)
    first, bare = _free_swarms(sw)
    for free in (first, bare):
        with warnings.catch_warnings():  # what the zero-gain law is told is nobody's concern
            warnings.simplefilter("ignore", FomasWarning)
            try:
                res = simulate(
                    free, T, h, seeds=seeds, method=sim["method"], history=sim["history"],
                    start=sim["start"], history_tol=float(sim["history_tol"]), save_every=save,
                )  # fmt: skip
            except (ConfigError, InputError):
                if free is bare:
                    raise
                continue  # a part that does not take the zero-gain law: the bare swarm
        if res.status == "ok":
            break
    if res.status != "ok":
        raise InputError(f"the scenario's free response (input held at 0) diverges: {res.message}")
    steps = np.round(res.t / h).astype(np.int64)
    pick = np.searchsorted(steps, out_steps)
    e_free = (res.x - res.ref)[pick, 0]
    rho, lim_lo, lim_hi = res.rho[0], sw.saturation.u_min, sw.saturation.u_max
    lo_all = np.broadcast_to(np.asarray(lim_lo, float), (N, m))
    hi_all = np.broadcast_to(np.asarray(lim_hi, float), (N, m))
    arrive = _arrivals(sw, h, N)
    A = np.asarray(sw.agents.A, float).reshape(-1, n, n)
    B = np.asarray(sw.agents.B, float).reshape(-1, n, m)
    resp: dict[int, tuple] = {}
    gains: dict[tuple, np.ndarray] = {}  # (model, arrival step) -> G
    node_of: dict[tuple, np.ndarray] = {}  # (model, arrival step) -> its input nodes
    keys, los, his = [], [], []
    onset = float(sw.fault.rho_onset)
    for i in range(N):
        mi = i if A.shape[0] > 1 or B.shape[0] > 1 else 0
        if mi not in resp:
            resp[mi] = _responses(
                A[min(mi, A.shape[0] - 1)], B[min(mi, B.shape[0] - 1)], float(sw.q), h,
                n_steps + Hs, sim["method"],
            )  # fmt: skip
        key = (mi, int(arrive[i]))
        if key not in gains:
            gains[key], node_of[key] = _gain(*resp[mi], out_steps, int(arrive[i]), Hs, h)
        nodes = node_of[key]
        r = np.where(nodes[:, None] * h >= onset - 1e-12, rho[i][None, :], 1.0)
        with np.errstate(invalid="ignore"):  # 0 * inf: a dead channel delivers nothing
            lo = np.where(r == 0, 0.0, r * lo_all[i])
            hi = np.where(r == 0, 0.0, r * hi_all[i])
        keys.append(key)
        los.append(lo)
        his.append(hi)
    return _Problem(
        h=h, Hs=Hs, out_steps=out_steps, e_free=e_free, x_free_end=res.x[-1, 0],
        leaders_end=res.x_leaders[-1, 0], position_index=tuple(sw.agents.position_index),
        gains=gains,
        key=keys, lo=los, hi=his, ids=np.arange(N),
    )  # fmt: skip


# ---------------------------------------------------------------------- the programs


def _bounds(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    b = np.stack([lo.ravel(), hi.ravel()], axis=1).astype(object)
    b[~np.isfinite(b.astype(float))] = None
    return b


#: HiGHS's options for a follower's minimax program (:func:`_follower`): its presolve
#: finds nothing to remove in that dense program and costs a fifth of its time (the same
#: simplex iterations, the same solution and duals to the bit, measured on Example 2's
#: 18 followers). The swarm's weighted programs keep it: there another optimal vertex
#: moved the certified swarm bound in its ninth digit.
_DENSE = {"presolve": False}


def _linprog(c, A_ub, b_ub, bounds, A_eq=None, b_eq=None):
    from scipy.optimize import linprog

    sol = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if sol.status != 0:
        raise RuntimeError(f"the bound's linear program failed: {sol.message}")
    return sol.x


def _follower(P: _Problem, i: int) -> tuple[float, np.ndarray, np.ndarray]:
    """``min_w max_k ||e_i(t_k)||_inf`` over the output grid: the value, the node values
    ``w`` and the program's dual weights of the times (summing to 1)."""
    from scipy.optimize import linprog

    ef, G = P.e_free[:, i], P.G(i)
    K, n, J = G.shape
    if J == 0:
        prof = np.abs(ef).max(axis=1)
        lam = (prof == prof.max()).astype(float)
        return float(prof.max()), np.zeros(0), lam / lam.sum()
    Gs, es = G.reshape(-1, J), ef.ravel()
    ones = -np.ones((Gs.shape[0], 1))
    c = np.zeros(J + 1)
    c[-1] = 1.0
    sol = linprog(
        c, A_ub=np.vstack([np.hstack([Gs, ones]), np.hstack([-Gs, ones])]),
        b_ub=np.concatenate([-es, es]),
        bounds=[*map(tuple, _bounds(P.lo[i], P.hi[i])), (0.0, None)], method="highs",
        options=_DENSE,
    )  # fmt: skip
    if sol.status != 0:
        raise RuntimeError(f"the bound's linear program failed for follower {i}: {sol.message}")
    lam = np.maximum(-sol.ineqlin.marginals, 0.0).reshape(2, K, n).sum(axis=(0, 2))
    lam = lam / lam.sum() if lam.sum() > 0 else np.full(K, 1.0 / K)
    return float(sol.x[-1]), sol.x[:-1], lam


def _weighted(P: _Problem, i: int, lam: np.ndarray) -> tuple[float, np.ndarray]:
    """``min_w sum_k lam_k ||e_i(t_k)||_inf`` (only the times with ``lam_k > 0`` enter):
    the value and the error profile ``||e_i(t_k)||_inf`` (all ``k``) of its input."""
    ef, G = P.e_free[:, i], P.G(i)
    n, J = G.shape[1], G.shape[2]
    if J == 0:
        prof = np.abs(ef).max(axis=1)
        return float(lam @ prof), prof
    sup = np.flatnonzero(lam > 0)
    Ks = sup.size
    Gs, es = G[sup].reshape(-1, J), ef[sup].ravel()
    sel = np.kron(np.eye(Ks), np.ones((n, 1)))
    x = _linprog(
        np.concatenate([np.zeros(J), lam[sup]]),
        np.vstack([np.hstack([Gs, -sel]), np.hstack([-Gs, -sel])]),
        np.concatenate([-es, es]),
        [*map(tuple, _bounds(P.lo[i], P.hi[i])), *([(0.0, None)] * Ks)],
    )  # fmt: skip
    prof = np.abs(P.error(i, x[:J])).max(axis=1)
    return float(x[J:] @ lam[sup]), prof


def _master(cols: list[list[np.ndarray]]) -> tuple[float, np.ndarray]:
    """The best mix of each follower's profiles: ``min z`` s.t. ``mean_i sum_c mu_ic
    a_ic(k) <= z`` for all ``k``, ``sum_c mu_ic = 1``; its value and the times' duals."""
    from scipy.optimize import linprog

    N = len(cols)
    C = [len(c) for c in cols]
    nv = sum(C)
    prof = np.concatenate([np.stack(c, axis=1) for c in cols], axis=1) / N  # (K, nv)
    K = prof.shape[0]
    A_eq = np.zeros((N, nv + 1))
    o = np.concatenate([[0], np.cumsum(C)])
    for i in range(N):
        A_eq[i, o[i] : o[i + 1]] = 1.0
    c = np.zeros(nv + 1)
    c[-1] = 1.0
    sol = linprog(
        c, A_ub=np.hstack([prof, -np.ones((K, 1))]), b_ub=np.zeros(K), A_eq=A_eq,
        b_eq=np.ones(N), bounds=[(0.0, None)] * (nv + 1), method="highs",
    )  # fmt: skip
    if sol.status != 0:
        raise RuntimeError(f"the swarm bound's master program failed: {sol.message}")
    lam = np.maximum(-sol.ineqlin.marginals, 0.0)
    return float(sol.fun), lam / lam.sum() if lam.sum() > 0 else np.full(K, 1.0 / K)


def _swarm(
    P: _Problem, sols: list, rtol: float = 0.005, max_iter: int = 8, max_solves: int = 2400
) -> tuple[float, float]:
    """``min_w max_k mean_i ||e_i(t_k)||_inf``: a certified lower bound and the value an
    input reaches, within ``rtol`` of each other unless ``max_iter`` rounds ran out, or
    the rounds after the first would solve more than ``max_solves`` followers' programs
    (both figures are valid whenever the loop stops). The budget is a count, not a
    clock: the same scenario gives the same figures on any machine, however loaded.

    The followers' programs are coupled only through the time-wise mean, so Lagrangian
    duality splits them: for any time weights ``lam`` (``lam >= 0``, summing to 1),
    ``max_k`` is at least the ``lam``-weighted mean over ``k``, and the weighted program
    is one small program per follower (only the weighted times enter); its value is a
    lower bound. The first weights are the mean of the followers' own minimax duals
    (where each follower's error is pinned at its bound), often tight at once; then
    Dantzig-Wolfe rounds: a master program mixes each follower's error profiles found so
    far (a mix of inputs does at least as well as the mix of their profiles, each being
    convex in the input), which is what an input reaches, and its duals, smoothed
    towards the best weights so far (Wentges), weight the next round's programs.
    """
    N = len(sols)
    cols = [[np.abs(P.error(i, w)).max(axis=1)] for i, (_, w, _) in enumerate(sols)]
    lam = np.mean([lam for _, _, lam in sols], axis=0)
    lower, best = 0.0, lam
    upper = float(np.mean([c[0] for c in cols], axis=0).max())
    rounds = min(max_iter, max_solves // max(N, 1))
    for k in range(rounds + 1):
        if k:
            upper, dual = _master(cols)
            lam = 0.5 * dual + 0.5 * best
        lam = np.where(lam < 1e-12, 0.0, lam)
        lam /= lam.sum()
        val = 0.0
        for i, (v, prof) in enumerate(fork_map(partial(_weighted, P, lam=lam), range(N))):
            val += v / N
            cols[i].append(prof)
        if val > lower:
            lower, best = val, lam
        if upper - lower <= rtol * max(upper, 1e-12):
            break
    return max(0.0, lower), upper


#: The swarm's program is solved whole up to this many nonzeros (a few seconds with
#: HiGHS), split by duality above it (the simplex's time grows much faster than the size).
DIRECT_NNZ = 1_500_000


def _swarm_direct(P: _Problem) -> float:
    """``min_w max_k mean_i ||e_i(t_k)||_inf`` as one program over every follower."""
    import scipy.sparse as sp

    N, (K, n) = P.e_free.shape[1], (P.e_free.shape[0], P.e_free.shape[2])
    Gs = [P.G(i).reshape(K * n, -1) for i in range(N)]
    J = [g.shape[1] for g in Gs]
    nw = sum(J)
    sel = sp.kron(sp.eye(K), np.ones((n, 1)))
    Wd = sp.block_diag([sp.csr_matrix(g) for g in Gs], format="csr") if nw else None
    Ad = sp.block_diag([sel] * N, format="csr")
    z = sp.csr_matrix((N * K * n, 1))
    ef = P.e_free.transpose(1, 0, 2).ravel()  # (N K n), follower-major
    rows = []
    for sign in (1.0, -1.0):
        rows.append(sp.hstack([*([sign * Wd] if nw else []), -Ad, z]))
    mean = sp.hstack([sp.csr_matrix((K, nw)), sp.hstack([sp.eye(K) / N] * N), -np.ones((K, 1))])
    A_ub = sp.vstack([*rows, mean]).tocsr()
    b_ub = np.concatenate([-ef, ef, np.zeros(K)])
    c = np.zeros(nw + N * K + 1)
    c[-1] = 1.0
    bnds = [tuple(b) for i in range(N) for b in _bounds(P.lo[i], P.hi[i])]
    x = _linprog(c, A_ub, b_ub, [*bnds, *([(0.0, None)] * (N * K + 1))])
    return max(0.0, float(x[-1]))


def _swarm_bounds(P: _Problem, sols: list | None = None) -> tuple[float, float]:
    """The swarm bound: exact when the program is small enough, else split by duality."""
    if _swarm_nnz(P) <= DIRECT_NNZ:
        z = _swarm_direct(P)
        return z, z
    if sols is None:
        sols = fork_map(lambda i: _follower(P, i), range(P.e_free.shape[1]))
    return _swarm(P, sols)


def _swarm_nnz(P: _Problem) -> int:
    K, N, n = P.e_free.shape
    return 2 * n * K * sum(P.G(i).shape[2] for i in range(N)) + 2 * N * K * n + K * (N + 1)


def _hull(P: _Problem, i: int) -> float:
    """The smallest max-norm distance of follower ``i``'s position to the leaders' hull at
    ``t_end`` any input reaches."""
    pos = list(P.position_index)
    G = P.G(i)[-1][pos]  # (p, J)
    J = G.shape[1]
    x0 = P.x_free_end[i, pos]
    XL = P.leaders_end[:, pos].T  # (p, M)
    M = XL.shape[1]
    p = len(pos)
    # variables: w (J), lambda (M), d; |x0 + G w - XL lambda| <= d
    ones = -np.ones((p, 1))
    A_ub = np.vstack([np.hstack([G, -XL, ones]), np.hstack([-G, XL, ones])])
    b_ub = np.concatenate([-x0, x0])
    A_eq = np.concatenate([np.zeros(J), np.ones(M), [0.0]])[None, :]
    c = np.zeros(J + M + 1)
    c[-1] = 1.0
    bnds = [*map(tuple, _bounds(P.lo[i], P.hi[i])), *([(0.0, None)] * (M + 1))]
    x = _linprog(c, A_ub, b_ub, bnds, A_eq=A_eq, b_eq=np.ones(1))
    return max(0.0, float(x[-1]))


def check_window(sc, t0: float, grid_h: float | None = None) -> float:
    """Refuse a window start or an input grid :func:`reach` cannot take, before any work;
    return the grid (seconds).

    Parameters
    ----------
    sc : fomas.scenario.Scenario
        The scenario.
    t0 : float
        The window's start, in ``[0, t_end)``.
    grid_h : float, optional
        The input grid, at least the run's step ``h`` (default ``DEFAULT_GRID_H``).

    Returns
    -------
    float
        The grid.

    Raises
    ------
    fomas.errors.InputError
        When ``t0`` is not in ``[0, t_end)`` or ``grid_h`` is below ``h`` or not finite.

    Examples
    --------
    >>> from fomas.bound import check_window
    >>> from fomas.scenario import load
    >>> check_window(load("example2"), 5.0)
    0.05
    >>> check_window(load("example2"), 30.0)
    Traceback (most recent call last):
        ...
    fomas.errors.InputError: `--from` must be in [0, t_end) = [0, 20), got 30
    """
    sim = sc.data["simulation"]
    h, T = float(sim["h"]), float(sim["t_end"])
    t0 = float(t0)
    if not 0 <= t0 < T:
        raise InputError(f"`--from` must be in [0, t_end) = [0, {T:g}), got {t0:g}")
    gh = DEFAULT_GRID_H if grid_h is None else float(grid_h)
    if not (math.isfinite(gh) and gh >= h):
        raise InputError(f"`--grid-h` must be >= the run's step h = {h:g} s, got {grid_h!r}")
    return gh


def reach(
    sc,
    *,
    t0: float = 5.0,
    grid_h: float | None = None,
    realization: int = 0,
    grid_point: int | None = None,
    swarm: bool = True,
    hull: bool = True,
    noise: bool = True,
) -> Reach:
    """What any controller can reach on one realization of a scenario, on ``[t0, t_end]``.

    The bounds of realization ``realization`` (of sweep grid point ``grid_point``) of
    the scenario ``sc``, on the draws ``fomas run`` makes for it: the free error is
    simulated by the engine with the input held at zero, then one linear program per
    follower (and one for the swarm average, and one per follower for the hull) is
    solved with scipy's HiGHS (see the module docstring). The scenario's followers must
    be time-invariant (no state-dependent fault).

    Parameters
    ----------
    sc : fomas.scenario.Scenario
        The scenario (its ``[simulation]`` table gives the step, ``t_end``, the seed and
        the solver).
    t0 : float, default 5.0
        Start of the window, in seconds, in ``[0, t_end)``; rounded up to the run's
        step.
    grid_h : float, optional
        Seconds between the input's nodes (and the sampled times), at least the run's
        step ``h``; rounded to a multiple of it. Default :data:`DEFAULT_GRID_H`.
    realization : int, default 0
        The realization whose draws are bounded.
    grid_point : int, optional
        The sweep grid point whose seeds the realization uses (None: a single run's).
    swarm : bool, default True
        Also bound the swarm average ``mean_i ||e_i(t)||_inf``: one program over every
        follower when small enough (:data:`DIRECT_NNZ`), else split by duality.
    hull : bool, default True
        Also bound each follower's distance to the leaders' hull at ``t_end``.
    noise : bool, default True
        Also compute the noise floor (:func:`fomas.floor.noise_floor`): what the plant
        noise the input delay leaves unanswered costs any controller.

    Returns
    -------
    Reach
        The bounds, ``(N,)`` per follower, and the window actually used.

    Raises
    ------
    fomas.errors.InputError
        When ``grid_h < h`` (or is not finite), ``t0`` is not in ``[0, t_end)``, the
        scenario has a state-dependent fault (``fault.Delta``), or its free response
        diverges.
    RuntimeError
        When a linear program fails.

    See Also
    --------
    bound_claims : Whether any controller could meet the paper's claims.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.bound import reach
    >>> from fomas.scenario import load
    >>> sc = load("example2").with_overrides([
    ...     "simulation.t_end=2", "simulation.h=0.01", "noise.sigma=0",
    ...     "network.followers=2", "network.leaders=2", 'trigger={ kind = "periodic" }',
    ... ])  # a tiny Example 2: 2 followers, 2 leaders, 2 s at h = 0.01 s
    >>> b = reach(sc, t0=1.5, grid_h=0.1)
    >>> b.t0, b.t_end, b.grid_h
    (1.5, 2.0, 0.1)
    >>> np.round(b.bounds, 3)  # no controller keeps follower i's error below bounds[i]
    array([1.075, 0.769])
    >>> round(b.swarm_mean_bound, 3), np.round(b.hull_bounds, 3)
    (0.922, array([0.   , 0.014]))
    """
    wall = time.perf_counter()
    gh = check_window(sc, t0, grid_h)
    h = float(sc.data["simulation"]["h"])
    P = _problem(sc, float(t0), gh, realization, grid_point)
    N = P.e_free.shape[1]
    sols = fork_map(lambda i: _follower(P, i), range(N))
    bounds = np.array([max(0.0, s) for s, _, _ in sols])
    zs, reached = _swarm_bounds(P, sols) if swarm else (None, None)
    hb = np.array(fork_map(lambda i: _hull(P, i), range(N))) if hull else None
    nf = None
    if noise:
        from fomas.floor import noise_floor

        nf = noise_floor(sc)
    return Reach(
        t0=float(P.out_steps[0] * h), t_end=float(P.out_steps[-1] * h), grid_h=P.Hs * h,
        ids=P.ids, bounds=bounds, swarm_mean_bound=zs, swarm_mean_reached=reached,
        hull_bounds=hb,
        wall_time=time.perf_counter() - wall, problem=P, noise=nf,
    )  # fmt: skip


def _verdict(unreachable: bool, reached: bool | None) -> str:
    if unreachable:
        return "no controller's"
    return "the controller's" if reached else "undecided"


def bound_claims(
    b: Reach, *, threshold: float = 0.02, within: float = 5.0, band: float = 0.02,
    settle_by: float = 5.2, hull_tol: float = 1e-6,
) -> list[dict[str, Any]]:  # fmt: skip
    """Whether any controller could meet each of the paper's claims (:func:`fomas.analysis.claims`).

    The claims use the Euclidean norm of the error and the bounds its max-norm, which is
    never larger: a bound above a threshold rules the claim out; a witness input (whose
    max-norm error, times ``sqrt(n)``, is within the threshold) decides the other way.
    Where ``b`` has a noise floor (:mod:`fomas.floor`), the abstract's and Table 2's
    claims also get its word: one that any controller meets with probability at most
    :data:`fomas.floor.RULED_OUT` is unreachable, one met with probability at most
    :data:`fomas.floor.UNLIKELY` is not called reachable.
    The windows are the claims' own: a claim whose window does not start in ``[t0,
    t_end]`` of ``b`` is left out (so is the hull claim when ``b`` has no hull bounds,
    and the abstract's without a swarm bound). The communication claim (``"table 1"``)
    is always the controller's.

    Parameters
    ----------
    b : Reach
        The bounds, as :func:`reach` returns them (with their ``problem``).
    threshold : float, default 0.02
        The abstract's threshold on the swarm-average error (state units): the claim
        is that the error stays below it for every ``t >= within``.
    within : float, default 5.0
        When the abstract's claim starts, in seconds.
    band : float, default 0.02
        Table 2's band (state units): the claim is that every follower's error stays
        within it from ``settle_by`` on.
    settle_by : float, default 5.2
        When Table 2's claim starts, in seconds.
    hull_tol : float, default 1e-6
        The hull claim: a follower whose hull distance bound exceeds ``hull_tol`` cannot
        end inside the leaders' hull.

    Returns
    -------
    list of dict
        One dict per claim, with ``claim`` (in words), ``source`` (``"abstract"``,
        ``"table 2"``, ``"section 5"``, ``"table 1"``), ``reachable`` (False: no
        controller can meet it; True: an input path meets it, knowing the draws, noise
        aside; None: the bound does not decide), ``verdict`` of a failure (``"no
        controller's"``, ``"the controller's"`` or ``"undecided"``) and ``measured``
        (the bound in words).

    Raises
    ------
    RuntimeError
        When a linear program of a later window fails.

    Examples
    --------
    >>> from fomas.bound import bound_claims, reach
    >>> from fomas.scenario import load
    >>> sc = load("example2").with_overrides([
    ...     "simulation.t_end=2", "simulation.h=0.01", "noise.sigma=0",
    ...     "network.followers=2", "network.leaders=2", 'trigger={ kind = "periodic" }',
    ... ])  # a tiny Example 2: 2 followers, 2 leaders, 2 s at h = 0.01 s
    >>> b = reach(sc, t0=1.5, grid_h=0.1)
    >>> claims = bound_claims(b, threshold=1.5, within=1.5, band=0.5, settle_by=1.8)
    >>> [(c["source"], c["reachable"]) for c in claims]
    [('abstract', True), ('table 2', False), ('section 5', False), ('table 1', True)]
    >>> claims[1]["verdict"]
    "no controller's"
    """
    out = []
    P = b.problem
    t = P.out_steps * P.h

    def window(t_from: float) -> np.ndarray:
        return t >= t_from - 1e-9

    # the abstract: the swarm-average error below threshold for t >= within
    if b.swarm_mean_bound is not None and b.t0 - 1e-9 <= within <= b.t_end:
        if abs(within - b.t0) < 1e-9:
            lo, up = b.swarm_mean_bound, b.swarm_mean_reached
        else:
            lo, up = _swarm_bounds(_sub(P, window(within)))
        no = lo > threshold
        yes = up * math.sqrt(P.e_free.shape[2]) <= threshold
        noisy, unlikely, said = _noise_word(
            b, within, lambda nf: nf.swarm_below(threshold, within),
            lambda nf: f"no controller's mean error is below {nf.per_time.mean():.3g} in "
            "expectation at any time, ",
        )  # fmt: skip
        yes = yes and not unlikely
        out.append({
            "claim": f"average follower tracking error below {threshold:g} within {within:g} s",
            "source": "abstract",
            "reachable": False if no or noisy else (True if yes else None),
            "verdict": _verdict(no or noisy, yes),
            "measured": f"the smallest max of the mean max-norm error any controller reaches on "
            f"[{within:g}, {b.t_end:g}] s is {lo:.3g}"
            + ("" if up <= lo * (1 + 1e-6) else f" to {up:.3g}") + said,
        })  # fmt: skip
    # table 2: every follower settles into the band by settle_by
    if b.t0 - 1e-9 <= settle_by <= b.t_end:
        keep = window(settle_by)
        late = np.array(fork_map(lambda i: _window_bound(P, i, keep), range(P.e_free.shape[1])))
        k = int((late > band).sum())
        N = late.size
        yes = bool((late * math.sqrt(P.e_free.shape[2]) <= band).all())
        noisy, unlikely, said = _noise_word(b, settle_by, lambda nf: nf.all_within(band, settle_by))
        yes = yes and not unlikely
        out.append({
            "claim": f"every follower settles into the {band:g} band by {settle_by:g} s",
            "source": "table 2",
            "reachable": False if k or noisy else (True if yes else None),
            "verdict": _verdict(k > 0 or noisy, yes),
            "measured": f"infeasible for {k} of {N} followers (their bound on [{settle_by:g}, "
            f"{b.t_end:g}] s is above {band:g}; from {late.min():.3g} to {late.max():.3g})"
            + said,
        })  # fmt: skip
    if b.hull_bounds is not None:
        k = int((b.hull_bounds > hull_tol).sum())
        out.append({
            "claim": "every follower ends inside the leaders' convex hull",
            "source": "section 5", "reachable": k == 0,
            "verdict": _verdict(k > 0, k == 0),
            "measured": (
                f"infeasible for {k} of {b.hull_bounds.size} followers" if k else
                "an input path brings every follower into the hull at t_end"
            ),
        })  # fmt: skip
    out.append({
        "claim": "event triggering saves communication against periodic",
        "source": "table 1", "reachable": True, "verdict": "the controller's",
        "measured": "not a question of reach: how often a law communicates is its own choice",
    })  # fmt: skip
    return out


def _noise_word(b: Reach, t_from: float, prob, expect=None) -> tuple[bool, bool, str]:
    """What the noise floor of ``b`` says of a claim on ``[t_from, t_end]``: whether it
    rules the claim out (any controller meets it with probability at most
    :data:`fomas.floor.RULED_OUT`), whether it makes it unlikely (at most
    :data:`fomas.floor.UNLIKELY`: not reachable, undecided), and the words that say so
    (nothing without a floor)."""
    from fomas.floor import RULED_OUT, UNLIKELY

    nf = b.noise
    if nf is None or nf.times(t_from) == 0:
        return False, False, ""
    p = float(prob(nf))
    lead = expect(nf) if expect is not None else ""
    at_most = f"at most {p:.2g}" if p >= 1e-300 else "below 1e-300"
    return (
        p <= RULED_OUT,
        p <= UNLIKELY,
        (
            f"; the plant noise the input delay leaves unanswered alone: {lead}any controller "
            f"meets the claim with probability {at_most}"
        ),
    )


def _sub(P: _Problem, keep: np.ndarray) -> _Problem:
    """The problem on the output times ``keep`` (a later window)."""
    sub = replace(P, out_steps=P.out_steps[keep], e_free=P.e_free[keep])
    sub.gains = {k: g[keep] for k, g in P.gains.items()}
    return sub


def _window_bound(P: _Problem, i: int, keep: np.ndarray) -> float:
    """Follower ``i``'s bound on the grid times ``keep`` of the output grid."""
    return max(0.0, _follower(_sub(P, keep), i)[0])


def annotate(claims: list[dict], bounds: list[dict]) -> list[dict]:
    """The run's claims, each with the bound's word on it, matched by source.

    Parameters
    ----------
    claims : list of dict
        The run's claims (:func:`fomas.analysis.claims`), each with a ``"source"``.
    bounds : list of dict
        The bound's verdicts (:func:`bound_claims`).

    Returns
    -------
    list of dict
        The claims in their order: a claim with a verdict of the same source is a new
        dict with ``"bound"`` added (its ``reachable``, ``verdict`` and ``measured``),
        any other is returned as it is.

    Examples
    --------
    >>> from fomas.bound import annotate
    >>> claims = [
    ...     {"claim": "error below 0.02 within 5 s", "source": "abstract", "holds": False},
    ...     {"claim": "fewer events", "source": "table 1", "holds": True},
    ... ]
    >>> verdicts = [{"source": "abstract", "reachable": True,
    ...              "verdict": "the controller's", "measured": "at least 0.011"}]
    >>> out = annotate(claims, verdicts)
    >>> out[0]["bound"]
    {'reachable': True, 'verdict': "the controller's", 'measured': 'at least 0.011'}
    >>> "bound" in out[1]
    False
    """
    by = {b["source"]: b for b in bounds}
    out = []
    for c in claims:
        b = by.get(c["source"])
        out.append(
            {**c, "bound": {k: b[k] for k in ("reachable", "verdict", "measured")}} if b else c
        )
    return out


def window_errors(ds, t0: float) -> np.ndarray:
    """Each follower's ``max_{t >= t0} ||e_i(t)||_inf`` in a run's dataset (its saved
    samples; NaN for a follower whose error is not finite there)."""
    e = np.asarray(ds["e"].transpose("time", "follower", "state").values, dtype=float)
    keep = np.asarray(ds["time"].values, dtype=float) >= t0 - 1e-9
    with np.errstate(invalid="ignore"):
        err = np.abs(e[keep]).max(axis=(0, 2)) if keep.any() else np.full(e.shape[1], np.nan)
    return np.where(np.isfinite(err), err, np.nan)


def gap_columns(table: list[dict], results: dict, b: Reach, baseline: str | None) -> dict[str, Any]:
    """Add the bound's columns (:data:`fomas.analysis.tables.BOUND_COLUMNS`) to the rows
    of a comparison ``table`` in place; ``results``: each row's dataset. The gap of a
    follower is its max error on ``[t0, t_end]`` over its bound (1.0: optimal; none where
    the bound is 0); the row's is the mean over followers. The improvement is ``100 (1 -
    E / E_base)`` with ``E`` the mean over followers of the max error on the window.
    Returns what the JSON keeps: the per-follower errors and gaps of every row."""
    per: dict[str, Any] = {}
    means = {}
    for row in table:
        name = row["controller"]
        err = window_errors(results[name], b.t0)
        with np.errstate(divide="ignore", invalid="ignore"):
            gap = np.where(b.bounds > 0, err / b.bounds, np.nan)
        ok = row.get("status", "ok") == "ok" and np.isfinite(err).all()
        means[name] = float(err.mean()) if ok else None
        row["window_max_error"] = float(err.max()) if ok else None
        row["gap_to_bound"] = float(np.nanmean(gap)) if ok and np.isfinite(gap).any() else None
        per[name] = {
            "max_error": [None if not np.isfinite(v) else float(v) for v in err],
            "gap": [None if not np.isfinite(v) else float(v) for v in gap],
        }
    base = means.get(baseline) if baseline is not None else None
    for row in table:
        e = means[row["controller"]]
        row["improvement_pct"] = None if e is None or not base else float(100.0 * (1.0 - e / base))
    return per
