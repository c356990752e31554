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

import numpy as np

from fomas._checks import positive_float
from fomas.errors import InputError
from fomas.footprint import check, steps
from fomas.results import SimResult
from fomas.seeds import realization_seeds
from fomas.swarm import Swarm

__all__ = ["BlockIO", "BlockTables", "RecordIO", "RhsIO", "StepIO", "simulate"]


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

    The swarm is validated first (:meth:`Swarm.validate <fomas.swarm.Swarm.validate>`),
    then every realization runs together, step by step (see the module docstring).
    The run takes ``n_steps = ceil(t_end / h)`` steps (up to a rounding tolerance of
    1e-9 of a step) of ``t_end / n_steps`` each: ``h`` itself when ``t_end`` is a whole
    number of steps.

    Parameters
    ----------
    swarm : fomas.swarm.Swarm
        The closed loop to run.
    t_end : float
        The end of the run (s), > 0.
    h : float
        The largest step (s), > 0.
    seed : int, optional
        Realization ``r`` draws from ``SeedSequence(seed, spawn_key=(r,))``
        (:func:`fomas.seeds.realization_seeds`); ignored when ``seeds`` is given.
    n_realizations : int, optional
        How many realizations (>= 1), run together; ignored when ``seeds`` is given.
    seeds : list of numpy.random.SeedSequence, optional
        One per realization, in place of ``seed`` and ``n_realizations`` (a batch of a
        sweep: a realization's result does not depend on the batch it runs in).
    method : {"pece", "rect", "gl", "trap"}, optional
        The fractional stepper's scheme (:class:`fomas.fractional.Stepper`).
    history : {"auto", "direct", "soe"}, optional
        The stepper's memory strategy.
    start : {"auto", "lubich", "none"}, optional
        The stepper's start correction.
    history_tol : float, optional
        The relative tolerance of the compressed memory (the stepper's ``tol``). On
        Example 2 (20 s, h = 1e-3), against the direct memory: 1e-12 moves the states
        by 6e-14, 1e-10 by 2e-11, 1e-9 by 1.2e-9, with the same events.
    save_every : int, optional
        Record every ``save_every``-th step (and the last); events are always exact.
    progress : callable, optional
        Called as ``progress(done_steps, n_steps)`` about every 0.5 s of wall time,
        and once at the end (e.g. a :class:`fomas.progress.Bar`).
    check_memory : bool, optional
        Refuse (before anything is allocated) a run whose estimated peak memory
        (:meth:`Swarm.footprint <fomas.swarm.Swarm.footprint>`) exceeds what is
        available.

    Returns
    -------
    SimResult
        The recorded series and events (:class:`fomas.results.SimResult`); with
        ``status = "diverged"`` (and the data up to then) when a state left
        ``divergence_limit`` or the finite numbers.

    Raises
    ------
    InputError
        For ``t_end`` or ``h`` not a positive number, ``save_every`` or
        ``n_realizations`` not an integer >= 1, a swarm whose parts do not fit, an
        initial state already beyond ``divergence_limit``, or (with
        ``check_memory``) a run too large for the memory available.

    Warns
    -----
    FomasWarning
        When an assumption of the paper's theory does not hold for the swarm, or part
        of it never acts within ``t_end`` (see :meth:`Swarm.check_horizon
        <fomas.swarm.Swarm.check_horizon>`).

    Examples
    --------
    Two realizations of the shipped platoon for 0.04 s (20 steps of 2 ms):

    >>> from fomas.scenario import load
    >>> from fomas.sim import simulate
    >>> sw = load("platoon").swarm()
    >>> calls = []
    >>> res = simulate(sw, 0.04, 0.002, seed=7, n_realizations=2, save_every=10,
    ...                progress=lambda done, total: calls.append((done, total)))
    >>> res.status, res.n_steps, res.t.size, res.x.shape
    ('ok', 20, 3, (3, 2, 6, 3))
    >>> res.info["method"], res.info["history"], calls[-1]
    ('pece', 'direct', (20, 20))

    Realization 1 alone, from its own seed sequence, gives the same numbers:

    >>> from fomas.seeds import realization_seeds
    >>> alone = simulate(sw, 0.04, 0.002, seeds=realization_seeds(7, 1, start=1),
    ...                  save_every=10)
    >>> bool((alone.x[:, 0] == res.x[:, 1]).all())
    True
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
    """The engine's arrays that the compiled step reads and writes (see :mod:`fomas.sim.step`).

    Built by :class:`fomas.sim.loop.Run` (its ``io``) and passed to the compiled step at
    every step. ``R`` is the number of realizations, ``N`` of followers, ``M`` of
    leaders, ``n`` of states and ``m`` of inputs per agent, ``E`` of graph edges
    (follower and leader sources alike). Arrays marked scratch are reused by every
    follower; the others keep their values from step to step.

    Parameters
    ----------
    C : numpy.ndarray, shape (m, n)
        The surface matrix: ``s = C (v_meas - y_hat)``.
    B : numpy.ndarray, shape (N or 1, n, m)
        The followers' input matrices (one shared by all when the first axis is 1).
    s : numpy.ndarray, shape (R, N, m)
        The surfaces of the current step.
    e : numpy.ndarray, shape (n,)
        Scratch: one follower's ``v_meas - y_hat``.
    fire : numpy.ndarray of bool, shape (R, N)
        Who fired at the current step.
    last_event : numpy.ndarray, shape (R, N)
        The time (s) of each follower's last event (``-inf`` before the first).
    v_last : numpy.ndarray, shape (R, N, n)
        The measured state at each follower's last event.
    broadcast : numpy.ndarray, shape (R, N, n)
        What each follower last sent (its estimate, or its measured state).
    bcast_estimate : bool
        Followers send their reference estimates (a distributed reference), else their
        measured states.
    need_z : bool
        Whether the communication stage runs (a distributed reference, or a law that
        uses the disagreement ``z``).
    links_on : bool
        Whether a link model delivers the messages (packet loss, delay, false data);
        else followers read the broadcasts and the leaders' states directly.
    recv : numpy.ndarray, shape (E, n)
        What each edge delivered (with a link model).
    indptr : numpy.ndarray of int64, shape (N + 1,)
        CSR row pointers of the in-edges: row ``i`` (follower ``i``) holds entries
        ``indptr[i]:indptr[i + 1]``.
    eidx : numpy.ndarray of int64, shape (E,)
        The edge index of each CSR entry.
    data : numpy.ndarray, shape (E,)
        The weight of each CSR entry.
    src : numpy.ndarray of int64, shape (E,)
        The source node of each edge: a follower ``j < N``, or leader ``j - N``.
    deg : numpy.ndarray, shape (N,)
        Each follower's weighted in-degree (leader edges included).
    z : numpy.ndarray, shape (R, N, n)
        The disagreements ``z_i = deg_i own_i - sum_e w_e recv_e``.
    rate : numpy.ndarray, shape (R, N, n)
        The estimator's input, from ``z`` (shared with :class:`RhsIO`).
    u_held : numpy.ndarray, shape (R, N, m)
        The control sample in force (computed at each follower's last event).
    u_del : numpy.ndarray, shape (m,)
        Scratch: the delayed input.
    u_sat : numpy.ndarray, shape (R, N, m)
        The delayed, saturated input.
    saturated : numpy.ndarray, shape (m,)
        Scratch: 1.0 where the input was beyond a saturation bound, else 0.0.
    w : numpy.ndarray, shape (m,)
        Scratch: the input after the actuator fault (what reaches the plant).
    Bw : numpy.ndarray, shape (R, N, n)
        ``B w`` of each follower, held over the step (shared with :class:`RhsIO`).
    adapt : numpy.ndarray, shape (R, N * n_est)
        The rates of the law's own states, held over the step (shared with
        :class:`RhsIO`).
    sdel : numpy.ndarray, shape (R, N, m)
        The delayed surface ``s(t - tau)`` (laws that need it).
    need_sdel : bool
        Whether the law needs the delayed surface.
    M : int
        The number of leaders.
    leaders_off : int
        The offset of the leaders' states in a realization's state vector.
    yh_off : int
        The offset of the reference's states (the estimates ``y_hat``), or -1 when the
        reference has none.
    est_off : int
        The offset of the law's own states (0 when it has none).
    n_est : int
        The number of the law's own states per follower.

    See Also
    --------
    RhsIO : The arrays of the compiled right-hand side.

    Examples
    --------
    The work arrays of two realizations of the shipped platoon (6 followers, 2
    leaders, 3 states, 1 input, 12 edges, a distributed estimator and an adaptive law):

    >>> from fomas.scenario import load
    >>> from fomas.seeds import realization_seeds
    >>> from fomas.sim.loop import Run
    >>> run = Run(load("platoon").swarm(), 0.002, 20, realization_seeds(7, 2),
    ...           ("pece", "auto", "auto", 1e-12))
    >>> io = run.io
    >>> io.s.shape, io.broadcast.shape, io.recv.shape, io.indptr.shape, io.adapt.shape
    ((2, 6, 1), (2, 6, 3), (12, 3), (7,), (2, 18))
    >>> io.bcast_estimate, io.links_on, io.leaders_off, io.yh_off, io.est_off, io.n_est
    (True, True, 18, 24, 42, 3)
    """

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
    """The engine's arrays that the compiled right-hand side reads.

    Built by :class:`fomas.sim.loop.Run` (its ``ro``); ``Bw``, ``rate`` and ``adapt`` are
    the same arrays as :class:`StepIO`'s, so the right-hand side reads what the last
    step wrote (held over the step). Sizes as in :class:`StepIO`; ``k`` is the number
    of the leaders' known inputs.

    Parameters
    ----------
    A : numpy.ndarray, shape (N or 1, n, n)
        The followers' state matrices (one shared by all when the first axis is 1).
    B : numpy.ndarray, shape (N or 1, n, m)
        The followers' input matrices.
    AL : numpy.ndarray, shape (M or 1, n, n)
        The leaders' state matrices.
    BL : numpy.ndarray, shape (n, k)
        The leaders' input matrix (``(n, 0)`` when the leaders have no known input).
    has_lin : bool
        Whether the leaders have a known input ``r_L(t)``.
    M : int
        The number of leaders.
    Bw : numpy.ndarray, shape (R, N, n)
        ``B w`` of each follower.
    rate : numpy.ndarray, shape (R, N, n)
        The estimator's input.
    adapt : numpy.ndarray, shape (R, N * n_est)
        The rates of the law's own states.
    zeta_state : bool
        The disturbance enters the followers' states.
    zeta_input : bool
        The disturbance enters through the input channel (``B zeta``).
    v_off : int
        The offset of the followers' states in a realization's state vector (0).
    leaders_off : int
        The offset of the leaders' states.
    yh_off : int
        The offset of the reference's states, or -1 when it has none.
    est_off : int
        The offset of the law's own states (0 when it has none).
    n_est : int
        The number of the law's own states per follower.

    See Also
    --------
    StepIO : The arrays of the compiled step.

    Examples
    --------
    >>> from fomas.scenario import load
    >>> from fomas.seeds import realization_seeds
    >>> from fomas.sim.loop import Run
    >>> run = Run(load("platoon").swarm(), 0.002, 20, realization_seeds(7, 2),
    ...           ("pece", "auto", "auto", 1e-12))
    >>> ro = run.ro
    >>> ro.A.shape, ro.AL.shape, ro.BL.shape, ro.has_lin, ro.zeta_state, ro.zeta_input
    ((1, 3, 3), (1, 3, 3), (3, 0), False, False, False)
    >>> ro.Bw is run.io.Bw
    True
    """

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


class BlockIO(NamedTuple):
    """The arrays of the compiled block (:func:`fomas.sim.step.block`), made once per run.

    Built by :class:`fomas.sim.loop.Run` when its loop runs in blocks. Sizes as in
    :class:`StepIO`; ``D`` is the size of a realization's state, ``K`` the most steps
    a block takes.

    Parameters
    ----------
    vm : numpy.ndarray, shape (R, N, n)
        The measured follower states of the current step.
    yh : numpy.ndarray, shape (R, N, n)
        The references in use at the current step.
    F, FP : numpy.ndarray, shape (R * D,)
        ``D^q y`` at ``(t_n, y_n)`` and at the predictor ``(t_{n+1}, y^P)``.
    F2, FP2 : numpy.ndarray, shape (R, D)
        The same memory as ``F`` and ``FP``.
    yp : numpy.ndarray, shape (R * D,)
        The predictor.
    yp2 : numpy.ndarray, shape (R, D)
        The same memory as ``yp``.
    Rs, Ts : numpy.ndarray, shape (R * D,)
        PECE's rectangle and trapezoid sums of the step.
    y0 : numpy.ndarray, shape (R * D,)
        The initial state.
    fire : numpy.ndarray of bool, shape (K, R, N)
        Who fired at each step of the block (rows with ``nfire > 0``).
    nfire : numpy.ndarray of int64, shape (K,)
        How many followers fired at each step of the block.
    sp_idx : numpy.ndarray of int64, shape (E, 2)
        The ``(follower, state)`` of each spoofed measurement entry.
    has_sn : bool
        Whether sensor noise is added to the measurements.
    has_noise : bool
        Whether the plant has Brownian noise (its sums in the block's tables).
    distributed : bool
        Whether the references are the followers' estimates, else ``alpha v_L``.
    alpha : numpy.ndarray, shape (N, M)
        The containment weights.
    yh_off, leaders_off : int
        Where the estimates and the leaders' states start in a realization's state.
    limit : float
        The divergence limit.
    t0, h : float
        The stepper's start time and step (s).
    check : bool
        Whether PECE's kernels check ``f`` for finiteness (False: the divergence check
        at the next step catches a non-finite state, as in the Python loop).
    hk : tuple of numpy.ndarray
        The parts' hook targets, flattened (one placeholder of size 0 without hooks).
    hk_off : numpy.ndarray of int64
        Where each target's values start in a row of the hooks' table.

    Examples
    --------
    >>> BlockIO._fields[:4]
    ('vm', 'yh', 'F', 'F2')
    """

    vm: np.ndarray
    yh: np.ndarray
    F: np.ndarray
    F2: np.ndarray
    FP: np.ndarray
    FP2: np.ndarray
    yp: np.ndarray
    yp2: np.ndarray
    Rs: np.ndarray
    Ts: np.ndarray
    y0: np.ndarray
    fire: np.ndarray
    nfire: np.ndarray
    sp_idx: np.ndarray
    has_sn: bool
    has_noise: bool
    distributed: bool
    alpha: np.ndarray
    yh_off: int
    leaders_off: int
    limit: float
    t0: float
    h: float
    check: bool
    hk: tuple
    hk_off: np.ndarray


class BlockTables(NamedTuple):
    """What one call of the compiled block reads, time by time.

    The time tables cover a chunk of steps ``c0 .. c1 - 1`` (row ``k`` is step
    ``c0 + k``, and the disturbance and the leaders' input have one more row, time
    ``t_{c1}``); a call reads them from row ``k0``.

    Parameters
    ----------
    Z : numpy.ndarray, shape (K + 1, rows, columns)
        The disturbance at ``t_{c0 + k}`` (:meth:`fomas.swarm.Disturbance.table`).
    L : numpy.ndarray, shape (K + 1, k)
        The leaders' known input at ``t_{c0 + k}``.
    SP : numpy.ndarray, shape (K, E)
        The spoofing offsets (:meth:`fomas.agents.sensors.Measurement.table`).
    SN : numpy.ndarray, shape (K, R * N * n)
        The sensor noise.
    HK : numpy.ndarray, shape (K, S)
        What the parts' hooks write before each step (their targets one after the
        other).
    k0 : int
        The row of the call's first step.
    NZ : numpy.ndarray, shape (rows, R * D)
        The plant noise's sums (the stepper's pending block).
    nz0 : int
        The row of ``NZ`` of the block's first PECE step.
    H : fomas.fractional._kernels.PeceState
        The stepper's history.
    order : numpy.ndarray of int64
        The history's column order (read when ``use_order``).
    use_order : bool
        Whether the history stores the states in ``order``.
    newest : numpy.ndarray, shape (R * D,)
        The corrector's weight of the newest node.

    Examples
    --------
    >>> BlockTables._fields[:5]
    ('Z', 'L', 'SP', 'SN', 'HK')
    """

    Z: np.ndarray
    L: np.ndarray
    SP: np.ndarray
    SN: np.ndarray
    HK: np.ndarray
    k0: int
    NZ: np.ndarray
    nz0: int
    H: Any
    order: np.ndarray
    use_order: bool
    newest: np.ndarray


class RecordIO(NamedTuple):
    """The recorder's arrays, written by the compiled block at each recorded step.

    The arrays of :class:`fomas.results.Recorder` (``T`` recorded steps); sizes as in
    :class:`StepIO`.

    Parameters
    ----------
    x, yhat : numpy.ndarray, shape (T, R, N, n)
        The followers' states and the references in use.
    xL : numpy.ndarray, shape (T, R, M, n)
        The leaders' states.
    s, u_raw, u_sat : numpy.ndarray, shape (T, R, N, m)
        The surfaces, the control samples and the delayed, saturated inputs.
    est : numpy.ndarray, shape (T, R, N, n_est)
        The law's states (a placeholder when ``has_est`` is false).
    has_est : bool
        Whether the law has states.
    est_off : int
        Where the law's states start in a realization's state.
    idx : numpy.ndarray of int64, shape (T,)
        The recorded steps.
    k : numpy.ndarray of int64, shape (1,)
        The next row to write (shared with the recorder).

    Examples
    --------
    >>> RecordIO._fields[-2:]
    ('idx', 'k')
    """

    x: np.ndarray
    yhat: np.ndarray
    xL: np.ndarray  # noqa: N815 - the leaders, as in A_L
    s: np.ndarray
    u_raw: np.ndarray
    u_sat: np.ndarray
    est: np.ndarray
    has_est: bool
    est_off: int
    idx: np.ndarray
    k: np.ndarray
