"""The closed loop: the parts composed into one compiled step, a Python time loop around it.

:func:`simulate` checks a :class:`~fomas.swarm.Swarm` (each part checks itself against
the swarm), lays out the state (followers, leaders, then every part's own states, with
their orders), packs the parts' parameters, binds their kernels into the compiled step
(:mod:`fomas.sim.step`, :mod:`fomas.compose`) and steps (:mod:`fomas.sim.loop`):
per step, in Python, the measurement (GPS spoofing, sensor noise), the reference handed
to ideal followers, the time signals and the parts' per-step hooks; then the compiled
step for all realizations; then the fractional stepper
(:class:`fomas.fractional.Stepper`) over the whole state, with everything sampled at
``t_n`` held over the step.

Every random draw comes from the realization's own :class:`numpy.random.SeedSequence`
(:mod:`fomas.seeds`: parameters, Brownian increments, sensor noise, packet loss), so a
realization's result does not depend on which batch it ran in.
"""

from __future__ import annotations

import time as _time
from typing import Any, NamedTuple

import numba as nb
import numpy as np

from fomas._checks import positive_float
from fomas._jit import NJIT
from fomas.errors import InputError
from fomas.footprint import check, steps
from fomas.results import SimResult
from fomas.seeds import realization_seeds
from fomas.swarm import Swarm

__all__ = ["RhsIO", "StepIO", "simulate"]


def simulate(
    swarm: Swarm,
    t_end: float,
    h: float,
    *,
    seed: int = 0,
    n_realizations: int = 1,
    seeds: list | None = None,
    method: str = "pece",
    history: str = "auto",
    start: str = "auto",
    history_tol: float = 1e-12,
    save_every: int = 1,
    progress: Any = None,
    check_memory: bool = True,
) -> SimResult:
    """Run the closed loop on ``[0, t_end]`` (s) with step ``h`` (s).

    Parameters
    ----------
    seed, n_realizations
        Realization ``r`` draws from ``SeedSequence(seed, spawn_key=(r,))``; or pass
        ``seeds`` (one :class:`numpy.random.SeedSequence` per realization).
    method, history, start, history_tol
        Of the fractional stepper (:class:`fomas.fractional.Stepper`): the scheme, the
        memory strategy, the start correction and the relative tolerance of the
        compressed memory (its ``tol``). On Example 2 (20 s, h = 1e-3), against the
        direct memory: 1e-12 moves the states by 6e-14, 1e-10 by 2e-11, 1e-9 by 1.2e-9,
        with the same events.
    save_every
        Record every ``save_every``-th step (and the last); events are always exact.
    progress
        Called as ``progress(done_steps, n_steps)`` now and then.
    check_memory
        Refuse (:class:`~fomas.errors.InputError`, before anything is allocated) a run
        whose estimated peak memory (:meth:`Swarm.footprint`) exceeds what is available.

    Returns
    -------
    SimResult
        With ``status = "diverged"`` (and the data up to then) when a state left
        ``divergence_limit`` or the finite numbers.
    """
    t_end = positive_float("t_end", t_end)
    h = positive_float("h", h)
    if isinstance(save_every, bool) or not isinstance(save_every, int) or save_every < 1:
        raise InputError(f"`save_every` must be an integer >= 1, got {save_every!r}")
    n_steps = steps(t_end, h)
    h = t_end / n_steps
    if seeds is None:
        if (
            isinstance(n_realizations, bool)
            or not isinstance(n_realizations, int)
            or n_realizations < 1
        ):
            raise InputError(f"`n_realizations` must be an integer >= 1, got {n_realizations!r}")
        seeds = realization_seeds(seed, n_realizations)
    seeds = list(seeds)
    swarm.validate()
    swarm.check_horizon(t_end)
    if check_memory:
        fp = swarm.footprint(n_steps, R=len(seeds), save_every=save_every, history=history)
        check(fp, shrink="save_every, t_end, fewer realizations or fewer followers")
    from fomas.sim.loop import Run

    t_wall = _time.perf_counter()
    run = Run(swarm, h, n_steps, seeds, (method, history, start, history_tol))
    return run.loop(save_every, progress, t_wall)


class StepIO(NamedTuple):
    """The engine's arrays that the compiled step reads and writes (see :mod:`fomas.sim.step`)."""

    C: np.ndarray  # (m, n) surface
    B: np.ndarray  # (N or 1, n, m)
    s: np.ndarray  # (R, N, m)
    e: np.ndarray  # (n,) scratch
    fire: np.ndarray  # (R, N) bool
    last_event: np.ndarray  # (R, N) s
    v_last: np.ndarray  # (R, N, n)
    broadcast: np.ndarray  # (R, N, n) what each follower last sent
    bcast_estimate: bool  # followers send their estimates (else their states)
    need_z: bool
    links_on: bool
    recv: np.ndarray  # (E, n) what the edges delivered
    indptr: np.ndarray  # CSR of the in-edges: rows followers, entries edges
    eidx: np.ndarray
    data: np.ndarray
    src: np.ndarray  # (E,)
    deg: np.ndarray  # (N,)
    z: np.ndarray  # (R, N, n)
    rate: np.ndarray  # (R, N, n) the estimator's input
    u_held: np.ndarray  # (R, N, m)
    u_del: np.ndarray  # (m,) scratch
    u_sat: np.ndarray  # (R, N, m)
    saturated: np.ndarray  # (m,) scratch
    w: np.ndarray  # (m,) scratch
    Bw: np.ndarray  # (R, N, n)
    adapt: np.ndarray  # (R, N * n_est) the law's state rates
    sdel: np.ndarray  # (R, N, m) the delayed surface
    need_sdel: bool
    M: int
    leaders_off: int
    yh_off: int
    est_off: int
    n_est: int


class RhsIO(NamedTuple):
    """The engine's arrays that the compiled right-hand side reads."""

    A: np.ndarray  # (N or 1, n, n)
    B: np.ndarray
    AL: np.ndarray  # (M or 1, n, n)
    BL: np.ndarray  # (n, k)
    has_lin: bool
    M: int
    Bw: np.ndarray
    rate: np.ndarray
    adapt: np.ndarray
    zeta_state: bool
    zeta_input: bool
    v_off: int
    leaders_off: int
    yh_off: int
    est_off: int
    n_est: int


@nb.njit(**NJIT)
def _any_beyond(y, limit):
    for k in range(y.size):  # noqa: SIM110 - a compiled early exit, no generator
        if not abs(y.flat[k]) <= limit:
            return True
    return False
