"""What a run gives back: :class:`SimResult` (the engine's arrays) and its dataset.

:func:`to_dataset` is the one writer of the results dataset that ``fomas.analysis``,
``fomas plot`` and the sweeps read, so its contract lives here: the variables
(:data:`VARIABLES`, with their dims) and the attributes (:data:`ATTRIBUTES`), the
scenario's metadata (text, name, kind, seed, save_every, overrides, realization) among
them, so that a dataset fully describes the run that made it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numba as nb
import numpy as np

from fomas._jit import NJIT_ALLOC
from fomas.network import hull_distance

if TYPE_CHECKING:  # imported where a dataset is built: not before the run (fomas run)
    import xarray as xr

    from fomas.analysis._frame import Frame

__all__ = [
    "ATTRIBUTES", "VARIABLES", "Recorder", "SimResult", "graph_dataset", "to_dataset",
    "unpack_events",
]  # fmt: skip

#: The dataset's variables and their dims (a single realization drops ``realization``).
VARIABLES = {
    "x": ("realization", "time", "follower", "state"),
    "xL": ("realization", "time", "leader", "state"),
    "ref": ("realization", "time", "follower", "state"),
    "e": ("realization", "time", "follower", "state"),
    "yhat": ("realization", "time", "follower", "state"),
    "s": ("realization", "time", "follower", "input"),
    "u_raw": ("realization", "time", "follower", "input"),
    "u_sat": ("realization", "time", "follower", "input"),
    "hull_distance": ("realization", "time", "follower"),
    "rho": ("realization", "follower", "input"),
    "bias": ("realization", "follower", "input"),
    "rho_hat": ("realization", "time", "follower", "input"),  # adaptive laws only
    "f_hat": ("realization", "time", "follower", "input"),
    "d_hat": ("realization", "time", "follower", "input"),
    "event_time": ("event",),
    "event_follower": ("event",),
    "event_realization": ("event",),  # several realizations only
    "alpha": ("follower", "leader"),
    "adjacency": ("follower", "follower_src"),
    "pinning": ("follower", "leader"),
}
#: The dataset's attributes: the run's settings and outcome, and (from the scenario)
#: what made it.
ATTRIBUTES = (
    "q", "h", "t_end", "position_index", "u_min", "u_max", "status", "message",
    "n_steps_periodic", "controller", "wall_time", "method", "history", "start", "history_tol",
    "scenario", "scenario_name", "kind", "seed", "save_every", "overrides", "realization",
)  # fmt: skip


@dataclass
class SimResult:
    """What a run records (every ``save_every`` steps, and the last one).

    :func:`fomas.sim.simulate` returns it; :func:`to_dataset` turns it into the results
    dataset. The series are sampled at the ``T`` recorded steps (every ``save_every``-th
    step and the last one), time first, then realization. ``R`` is the number of
    realizations, ``N`` of followers, ``M`` of leaders, ``n`` of states and ``m`` of
    inputs per agent. The events are exact: every step at which a follower fired is
    listed, whatever ``save_every``.

    Parameters
    ----------
    t : numpy.ndarray, shape (T,)
        The recorded times (s).
    x : numpy.ndarray, shape (T, R, N, n)
        The followers' true states.
    x_leaders : numpy.ndarray, shape (T, R, M, n)
        The leaders' states.
    ref : numpy.ndarray, shape (T, R, N, n)
        The true target of each follower, ``alpha v_L`` (the containment weights
        applied to the leaders' states).
    yhat : numpy.ndarray, shape (T, R, N, n)
        The reference each follower used (the true target for an ideal reference, the
        estimate for a distributed estimator).
    s : numpy.ndarray, shape (T, R, N, m)
        The sliding surfaces ``C (v_meas - y_hat)``.
    u_raw : numpy.ndarray, shape (T, R, N, m)
        The control sample in force (held between events).
    u_sat : numpy.ndarray, shape (T, R, N, m)
        The delayed, saturated input.
    est : numpy.ndarray, shape (T, R, N, 3, m), or None
        ``rho_hat``, ``f_hat``, ``d_hat`` along axis 3 (adaptive laws only; None
        otherwise).
    event_step : numpy.ndarray of int32 (int64 beyond 2**31 - 1 steps), shape (n_events,)
        The step of each event, in order of step, then realization, then follower.
    event_realization : numpy.ndarray of int16 (int32 beyond 32767 realizations)
        The realization of each event, shape (n_events,); with one realization a
        read-only view of zeros that takes no memory.
    event_follower : numpy.ndarray of int16 (int32 beyond 32767 followers)
        The follower of each event, shape (n_events,). The event lists are the bulk of a
        long run's memory (a follower fires at most steps): compact types keep 1000
        followers over 1e5 steps (83 million events) at 0.5 GB instead of 2 GB. Cast
        them (``.astype(np.int64)``) before arithmetic that can leave their range, such
        as ``event_realization * N + event_follower``: NumPy keeps the narrow type.
    alpha : numpy.ndarray, shape (N, M)
        The containment weights used (explicit, or the graph's).
    rho : numpy.ndarray, shape (R, N, m)
        The drawn actuator effectiveness of each realization.
    bias : numpy.ndarray, shape (R, N, m)
        The drawn actuator bias of each realization.
    h : float
        The step (s) the run took (``t_end / n_steps``).
    n_steps : int
        The number of steps of the run (the planned ones, also when it diverged).
    status : str, optional
        ``"ok"``, or ``"diverged"`` when a state left ``divergence_limit`` or the finite
        numbers (the arrays then end at the last step recorded before).
    message : str, optional
        Where and when the run diverged; empty when it did not.
    wall_time : float, optional
        The run's wall-clock time (s).
    info : dict, optional
        The run's settings: ``state_size``, ``n_realizations``, and the stepper as it
        ran (``method``, ``history``, ``start``, ``history_tol``, "auto" resolved).

    See Also
    --------
    to_dataset : The same as an :class:`xarray.Dataset`.

    Examples
    --------
    A tenth of a second of the shipped platoon (6 followers, 2 leaders, 3 states,
    1 input; an adaptive law), recorded every 10 steps:

    >>> from fomas.scenario import load
    >>> from fomas.sim import simulate
    >>> res = simulate(load("platoon").swarm(), 0.04, 0.002, save_every=10)
    >>> res.status, res.n_steps, res.t
    ('ok', 20, array([0.  , 0.02, 0.04]))
    >>> res.x.shape, res.x_leaders.shape, res.u_sat.shape, res.est.shape
    ((3, 1, 6, 3), (3, 1, 2, 3), (3, 1, 6, 1), (3, 1, 6, 3, 1))
    >>> res.events_per_follower()
    array([[5, 4, 5, 5, 5, 4]])
    """

    t: np.ndarray
    x: np.ndarray
    x_leaders: np.ndarray
    ref: np.ndarray
    yhat: np.ndarray
    s: np.ndarray
    u_raw: np.ndarray
    u_sat: np.ndarray
    est: np.ndarray | None
    event_step: np.ndarray
    event_realization: np.ndarray
    event_follower: np.ndarray
    alpha: np.ndarray
    rho: np.ndarray
    bias: np.ndarray
    h: float
    n_steps: int
    status: str = "ok"
    message: str = ""
    wall_time: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def e(self) -> np.ndarray:
        """Containment error ``v - alpha v_L`` (true states)."""
        return self.x - self.ref

    @property
    def event_time(self) -> np.ndarray:
        """The time (s) of each event, ``event_step * h``, shape ``(n_events,)``."""
        return self.event_step * self.h

    def events_per_follower(self) -> np.ndarray:
        """The number of events of each follower in each realization.

        Returns
        -------
        numpy.ndarray of int64, shape (R, N)
            The event counts (the event at ``t = 0``, where every follower fires,
            included).
        """
        R, N = self.x.shape[1], self.x.shape[2]
        out = np.zeros((R, N), dtype=np.int64)
        np.add.at(out, (self.event_realization, self.event_follower), 1)
        return out


class Recorder:
    """What a run records as it steps, for its :class:`SimResult`.

    It keeps every ``save_every``-th step (and the last) of the series, and who fired
    at every step (packed flags, listed at the end).

    The engine calls :meth:`due` at every step (and :meth:`save` when it is due),
    :meth:`fired` at the steps where some follower fired, and :meth:`result` at the end.
    The series are allocated at once for every recorded step; the event flags take one
    bit per follower and realization of each step with an event.

    Parameters
    ----------
    n_steps : int
        The number of steps of the run (steps ``0 .. n_steps`` are visited).
    save_every : int
        Record every ``save_every``-th step, and the last one.
    sizes : tuple of int
        ``(R, N, M, n, m, n_est)``: realizations, followers, leaders, states, inputs
        and the law's own states per follower (0 for a law without states).

    Examples
    --------
    Two followers, one leader, one realization; 4 steps of 0.5 s, every second one
    recorded:

    >>> import numpy as np
    >>> from fomas.results import Recorder
    >>> rec = Recorder(4, 2, (1, 2, 1, 2, 1, 0))
    >>> x, xL, u = np.ones((1, 2, 2)), np.zeros((1, 1, 2)), np.zeros((1, 2, 1))
    >>> for nstep in range(5):
    ...     if nstep in (0, 3):
    ...         rec.fired(nstep, np.array([[nstep == 0, True]]))
    ...     if rec.due(nstep):
    ...         rec.save(nstep * x, xL, x, u, u, u, None)
    >>> res = rec.result(h=0.5, alpha=np.ones((2, 1)), rho=np.ones((1, 2, 1)),
    ...                  bias=np.zeros((1, 2, 1)), estimates=None)
    >>> res.t, res.x[:, 0, 0, 0]
    (array([0., 1., 2.]), array([0., 2., 4.]))
    >>> res.event_step.tolist(), res.event_follower.tolist()
    ([0, 0, 3], [0, 1, 1])
    """

    def __init__(self, n_steps: int, save_every: int, sizes: tuple[int, ...]) -> None:
        R, N, M, n, m, n_est = sizes
        idx = np.arange(0, n_steps + 1, save_every)
        self.idx = idx if idx[-1] == n_steps else np.append(idx, n_steps)
        T = self.idx.size
        self.n_steps, self.R, self.N, self.k = n_steps, R, N, 0
        self.rec = {key: np.empty((T, R, N, n)) for key in ("x", "yhat")}
        self.rec.update({key: np.empty((T, R, N, m)) for key in ("s", "u_raw", "u_sat")})
        self.rec["x_leaders"] = np.empty((T, R, M, n))
        self.est = np.empty((T, R, N, n_est)) if n_est else None
        self.steps: list[int] = []
        self.bits: list[np.ndarray] = []

    def due(self, nstep: int) -> bool:
        """Whether step ``nstep`` is recorded.

        Parameters
        ----------
        nstep : int
            The step about to be saved; steps are saved in order.

        Returns
        -------
        bool
            True when ``nstep`` is the next recorded step.
        """
        return self.k < self.idx.size and self.idx[self.k] == nstep

    def save(self, x, x_leaders, yhat, s, u_raw, u_sat, est) -> None:
        """Record the current step's series (call it when :meth:`due`).

        Parameters
        ----------
        x : numpy.ndarray, shape (R, N, n)
            The followers' true states.
        x_leaders : numpy.ndarray, shape (R, M, n)
            The leaders' states.
        yhat : numpy.ndarray, shape (R, N, n)
            The references in use.
        s : numpy.ndarray, shape (R, N, m)
            The surfaces.
        u_raw : numpy.ndarray, shape (R, N, m)
            The control samples in force.
        u_sat : numpy.ndarray, shape (R, N, m)
            The delayed, saturated inputs.
        est : numpy.ndarray, shape (R, N, n_est), or None
            The law's states; None for a law without states (``n_est = 0``).
        """
        k, r = self.k, self.rec
        r["x"][k], r["x_leaders"][k], r["yhat"][k] = x, x_leaders, yhat
        r["s"][k], r["u_raw"][k], r["u_sat"][k] = s, u_raw, u_sat
        if self.est is not None:
            self.est[k] = est
        self.k += 1

    def fired(self, nstep: int, fire: np.ndarray) -> None:
        """Record who fired at step ``nstep``.

        Parameters
        ----------
        nstep : int
            The step.
        fire : numpy.ndarray of bool, shape (R, N)
            Which followers fired, per realization (kept packed, one bit each).
        """
        self.steps.append(nstep)
        self.bits.append(np.packbits(fire))

    def fired_block(self, steps: np.ndarray, fire: np.ndarray) -> None:
        """Record who fired at several steps at once (as :meth:`fired` step by step).

        Parameters
        ----------
        steps : numpy.ndarray of int, shape (K,)
            The steps, in order.
        fire : numpy.ndarray of bool, shape (K, R, N)
            Which followers fired at each of them.
        """
        if len(steps):
            self.steps.extend(steps.tolist())
            self.bits.extend(np.packbits(fire.reshape(len(steps), -1), axis=1))

    def result(self, *, h: float, alpha, rho, bias, estimates, **outcome) -> SimResult:
        """The :class:`SimResult` of what was recorded.

        Only the steps saved so far are kept (fewer than planned after a divergence).

        Parameters
        ----------
        h : float
            The step (s).
        alpha : numpy.ndarray, shape (N, M)
            The containment weights; the target ``ref`` is ``alpha`` applied to the
            recorded leader states.
        rho : numpy.ndarray, shape (R, N, m)
            The drawn actuator effectiveness.
        bias : numpy.ndarray, shape (R, N, m)
            The drawn actuator bias.
        estimates : callable or None
            The law's map of its recorded states ``(T, R, N, n_est)`` to ``rho_hat``,
            ``f_hat``, ``d_hat`` ``(T, R, N, 3, m)`` (or to None); not called when the
            law has no states.
        **outcome
            The remaining fields of :class:`SimResult`: ``status``, ``message``,
            ``wall_time``, ``info``.

        Returns
        -------
        SimResult
            The recorded series, ``t = step * h`` for the saved steps, and the events
            in order of step, realization, follower.
        """
        T, r = self.k, self.rec
        ev = unpack_events(self.steps, self.bits, self.R, self.N)
        xL = r["x_leaders"][:T]
        return SimResult(
            t=self.idx[:T] * h,
            x=r["x"][:T],
            x_leaders=xL,
            ref=np.einsum("ij,trjk->trik", alpha, xL),
            yhat=r["yhat"][:T],
            s=r["s"][:T],
            u_raw=r["u_raw"][:T],
            u_sat=r["u_sat"][:T],
            est=None if self.est is None else estimates(self.est[:T]),
            event_step=ev[0],
            event_realization=ev[1],
            event_follower=ev[2],
            alpha=alpha,
            rho=rho,
            bias=bias,
            h=h,
            n_steps=self.n_steps,
            **outcome,
        )


def _graph_variables(swarm) -> dict[str, tuple]:
    """The communication graph's variables of :func:`to_dataset`."""
    return {
        "adjacency": (("follower", "follower_src"), np.asarray(swarm.topology.adjacency)),
        "pinning": (("follower", "leader"), np.asarray(swarm.topology.pinning)),
    }


def graph_dataset(swarm) -> xr.Dataset:
    """The communication graph of ``swarm`` as :func:`to_dataset` writes it (``adjacency``,
    ``pinning``, the ``follower`` and ``leader`` ids), with a one-point ``time``: what the
    ``graph`` figure draws, known before the run.

    Parameters
    ----------
    swarm : fomas.swarm.Swarm
        The swarm.

    Returns
    -------
    xarray.Dataset
        The graph's variables, the same arrays as in the run's dataset.

    Examples
    --------
    >>> from fomas.results import graph_dataset
    >>> from fomas.scenario import load
    >>> ds = graph_dataset(load("platoon").swarm())
    >>> sorted(ds.data_vars), ds.sizes["follower"]
    (['adjacency', 'pinning'], 6)
    """
    import xarray as xr

    return xr.Dataset(_graph_variables(swarm), coords=_graph_coords(swarm))


def _graph_coords(swarm) -> dict[str, np.ndarray]:
    return {
        "time": np.array([0.0]),
        "follower": np.arange(swarm.N),
        "leader": np.arange(swarm.M),
    }


def _graph_frame(swarm) -> Frame:
    """:func:`graph_dataset`'s variables and coordinates as a ``Frame`` of numpy arrays
    (:mod:`fomas.analysis._frame`), built without xarray: ``fomas run`` hands it to its
    figure process before the run (the command imports no xarray for its figures).

    Parameters
    ----------
    swarm : fomas.swarm.Swarm
        The swarm.

    Returns
    -------
    Frame
        The same arrays as :func:`graph_dataset`'s.
    """
    from fomas.analysis._frame import Frame

    coords = _graph_coords(swarm)
    dims = {name: (name,) for name in coords}
    return Frame(
        {**_graph_variables(swarm), **{k: (dims[k], v) for k, v in coords.items()}}, coords, {}
    )


def to_dataset(
    result: SimResult,
    swarm: Any,
    attrs: dict[str, Any] | None = None,
    *,
    scenario: Any = None,
    realization: int | None = None,
    hull_series: bool = True,
) -> xr.Dataset:
    """``result`` as an :class:`xarray.Dataset` (:data:`VARIABLES`, :data:`ATTRIBUTES`).

    The series get the dims ``(realization, time, follower, state)`` (``input`` for
    ``s``, ``u_raw``, ``u_sat`` and the estimates), with integer coordinates and
    ``time`` in s; ``e`` is the containment error ``x - ref`` and ``hull_distance``
    the distance of each follower's position states (``agents.position_index``) to
    the leaders' convex hull. One realization drops the ``realization`` dim and the
    ``event_realization`` variable.

    Parameters
    ----------
    result : SimResult
        What the run recorded.
    swarm : fomas.swarm.Swarm
        The :class:`~fomas.swarm.Swarm` that ran (its sizes, graph, order ``q``,
        saturation limits and controller name are written).
    attrs : dict, optional
        More attributes (a sweep's grid point, a comparison's row); they are written
        last, so they win over the others.
    scenario : fomas.scenario.Scenario, optional
        The scenario the run came from: its text, name, kind, seed, save_every and
        overrides (as a JSON list) are written.
    realization : int, optional
        Which realization this is (the ``realization`` attribute).
    hull_series : bool, optional
        False leaves ``hull_distance`` out (:func:`fomas.analysis.summary` and the
        per-realization metrics then compute it at the final time from ``x`` and
        ``xL``, with the same bits).

    Returns
    -------
    xarray.Dataset
        The variables of :data:`VARIABLES` (``rho_hat``, ``f_hat``, ``d_hat`` for
        adaptive laws only) and the attributes of :data:`ATTRIBUTES` (the scenario's
        and ``realization`` only when given).

    Examples
    --------
    >>> from fomas.scenario import load
    >>> from fomas.sim import simulate
    >>> from fomas.results import to_dataset
    >>> sc = load("platoon")
    >>> sw = sc.swarm()
    >>> ds = to_dataset(simulate(sw, 0.04, 0.002, save_every=10), sw, scenario=sc)
    >>> ds["x"].dims, ds["hull_distance"].dims
    (('time', 'follower', 'state'), ('time', 'follower'))
    >>> ds.attrs["scenario_name"], ds.attrs["t_end"], ds.attrs["status"]
    ('platoon', 0.04, 'ok')
    >>> two = to_dataset(simulate(sw, 0.04, 0.002, n_realizations=2, save_every=10), sw)
    >>> two["x"].dims
    ('realization', 'time', 'follower', 'state')
    """
    return _dataset_of(_dataset_parts(result, swarm, attrs, scenario, realization, hull_series))


def _dataset_of(parts) -> xr.Dataset:
    """The dataset of :func:`_dataset_parts`' ``parts``."""
    import xarray as xr

    data, coords, attrs_all = parts
    R = coords["realization"].size
    ds = xr.Dataset({k: v for k, v in data.items() if k not in _LATE}, coords=coords)
    ds = ds.transpose("realization", "time", ...)
    for name in _LATE:
        if name in data:
            ds[name] = data[name]
    ds.attrs.update(attrs_all)
    if R == 1:
        ds = ds.isel(realization=0, drop=True)
        ds = ds.drop_vars("event_realization")
    ds["time"].attrs["units"] = "s"
    return ds


#: The variables added after the series are transposed (realization first), in order.
_LATE = ("event_time", "event_follower", "event_realization", "alpha", "adjacency", "pinning")


def _dataset_parts(result, swarm, attrs, scenario, realization, hull_series):
    """:func:`to_dataset`'s variables ``name -> (dims, array)`` (the series with the
    engine's dims, ``(time, realization, ...)``), coordinates and attributes."""
    R = result.x.shape[1]
    pos = list(swarm.agents.position_index)
    dims_f = ("time", "realization", "follower")
    data = {
        "x": ((*dims_f, "state"), result.x),
        "xL": (("time", "realization", "leader", "state"), result.x_leaders),
        "ref": ((*dims_f, "state"), result.ref),
        "e": ((*dims_f, "state"), result.e),
        "yhat": ((*dims_f, "state"), result.yhat),
        "s": ((*dims_f, "input"), result.s),
        "u_raw": ((*dims_f, "input"), result.u_raw),
        "u_sat": ((*dims_f, "input"), result.u_sat),
        "rho": (("realization", "follower", "input"), result.rho),
        "bias": (("realization", "follower", "input"), result.bias),
    }
    if hull_series:
        hd = hull_distance(result.x[..., pos], result.x_leaders[..., pos])
        data["hull_distance"] = (dims_f, hd)
    if result.est is not None:
        for k, name in enumerate(("rho_hat", "f_hat", "d_hat")):
            data[name] = ((*dims_f, "input"), result.est[:, :, :, k])
    coords = {
        "time": result.t,
        "realization": np.arange(R),
        "follower": np.arange(swarm.N),
        "leader": np.arange(swarm.M),
        "state": np.arange(swarm.agents.n),
        "input": np.arange(swarm.agents.m),
    }
    data["event_time"] = ("event", result.event_time)
    # int32 in the file as before (NetCDF-3 has no int64); compact types in memory
    data["event_follower"] = ("event", result.event_follower.astype(np.int32, copy=False))
    data["event_realization"] = ("event", result.event_realization.astype(np.int32, copy=False))
    data["alpha"] = (("follower", "leader"), result.alpha)
    data.update(_graph_variables(swarm))
    sat = swarm.saturation
    m = swarm.agents.m
    out = {
        "q": float(swarm.q),
        "h": float(result.h),
        "t_end": float(result.n_steps * result.h),
        "position_index": pos,
        "u_min": np.broadcast_to(sat.u_min, (m,)).astype(float).tolist(),
        "u_max": np.broadcast_to(sat.u_max, (m,)).astype(float).tolist(),
        "status": result.status,
        "message": result.message,
        "n_steps_periodic": int(result.n_steps + 1),
        "controller": getattr(swarm.controller, "name", type(swarm.controller).__name__),
        "wall_time": float(result.wall_time),
        # the stepper as it ran ("auto" resolved)
        **{
            k: result.info[k]
            for k in ("method", "history", "start", "history_tol")
            if k in result.info
        },
    }
    if scenario is not None:
        sim = scenario.data["simulation"]
        out.update(
            {
                "scenario": scenario.text,
                "scenario_name": scenario.name,
                "kind": scenario.kind,
                "seed": int(sim["seed"]),
                "save_every": int(sim["save_every"]),
                "overrides": json.dumps(list(scenario.overrides)),
            }
        )
    if realization is not None:
        out["realization"] = int(realization)
    out.update(attrs or {})
    return data, coords, out


def _frame_of(parts) -> Frame:
    """:func:`to_dataset`'s dataset of a one-realization run, from :func:`_dataset_parts`'
    ``parts``, as a ``Frame`` (:mod:`fomas.analysis._frame`) built without xarray: the
    same variables, dims, arrays, coordinates and attributes. ``fomas run`` hands it to
    its figure process, measures its summary and writes ``results.nc`` from it
    (:func:`_nc3_of`), without xarray (a ValueError for a batch's parts)."""
    from fomas.analysis._frame import Frame

    data, coords, out = parts
    if coords["realization"].size != 1:
        raise ValueError("a frame holds one realization's run")
    variables = {}
    for name, (dims, arr) in data.items():
        if name == "event_realization":
            continue
        arr = np.asarray(arr)
        dims = (dims,) if isinstance(dims, str) else tuple(dims)
        if "realization" in dims:  # the dataset's isel(realization=0), realization first
            order = [dims.index("realization")] + [
                k for k, d in enumerate(dims) if d != "realization"
            ]
            arr = arr.transpose(order)[0]
            dims = tuple(d for d in dims if d != "realization")
        variables[name] = (dims, arr)
    for name, values in coords.items():
        if name != "realization":
            variables[name] = ((name,), np.asarray(values))
    return Frame(variables, [c for c in coords if c != "realization"], out)


def _nc3_of(frame) -> tuple | None:
    """:func:`fomas.files.nc3_plan` of the dataset :func:`_dataset_of` builds for a
    one-realization run, from its :func:`_frame_of` frame (its variables in the
    dataset's order: the series, the coordinates, then the late variables; the time in
    seconds): ``fomas run`` writes ``results.nc`` from it without importing xarray,
    the same bytes (None: the dataset is written by xarray)."""
    from fomas.files import nc3_plan

    names = [n for n in frame.variables if n not in frame.coords and n not in _LATE]
    names += [n for n in frame.variables if n in frame.coords]
    names += [n for n in _LATE if n in frame.variables]
    units = {"time": {"units": "s"}}
    variables = [(n, *frame.variables[n], units.get(n, {})) for n in names]
    return nc3_plan(variables, frame.attrs)


def unpack_events(steps: list, bits: list, R: int, N: int, chunk: int = 1024):
    """Event lists (step, realization, follower) from packed per-step flags.

    Parameters
    ----------
    steps : list of int
        The steps at which some follower fired.
    bits : list of numpy.ndarray of uint8
        For each entry of ``steps``, ``numpy.packbits`` of that step's ``(R, N)``
        flags of who fired.
    R : int
        The number of realizations.
    N : int
        The number of followers.
    chunk : int, optional
        How many steps are decoded at once (bounds the memory of their packed flags
        stacked in one array).

    Returns
    -------
    event_step, event_realization, event_follower : numpy.ndarray
        One entry per event, shape ``(n_events,)``, in the order by step, then
        realization, then follower: steps as int32 (int64 beyond ``2**31 - 1``), the
        realization and the follower as int16 (int32 beyond 32767); with ``R = 1`` the
        realizations are a read-only view of zeros. They are counted first and filled
        in place, so no piece is copied twice.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.results import unpack_events
    >>> fire = [np.array([[True, False, True]]), np.array([[False, True, False]])]
    >>> s, r, f = unpack_events([0, 4], [np.packbits(f) for f in fire], 1, 3)
    >>> s.tolist(), r.tolist(), f.tolist(), s.dtype.name, f.dtype.name
    ([0, 0, 4], [0, 0, 0], [0, 2, 1], 'int32', 'int16')
    """
    count = R * N
    n_steps = max(steps) if steps else 0
    st_t = np.int32 if n_steps < 2**31 - 1 else np.int64
    out_s = np.empty(_popcount(bits, chunk), dtype=st_t)
    # one realization: all zeros, as a read-only view that takes no memory
    one = R == 1
    out_r = np.empty(0 if one else out_s.size, dtype=_index_type(R))
    out_f = np.empty(out_s.size, dtype=_index_type(N))
    at = 0
    for k in range(0, len(steps), chunk):  # filled in place: no list of pieces to join
        packed = np.stack(bits[k : k + chunk])
        at = _unpack_into(
            np.asarray(steps[k : k + chunk], dtype=st_t), packed, count, N, out_s, out_r, out_f,
            at, not one,
        )  # fmt: skip
    if one:
        out_r = np.broadcast_to(np.zeros(1, dtype=out_r.dtype), out_s.shape)
    return out_s, out_r, out_f


@nb.njit(**NJIT_ALLOC)
def _unpack_into(steps, packed, count, N, out_s, out_r, out_f, at, with_r):
    """The events of the rows of ``packed`` (``numpy.packbits`` of each step's ``R N``
    flags, big bit order) into the event arrays from position ``at``, in the order by
    step, then flag (``r N + f``); returns the next position. One pass over the packed
    bytes (no unpacked flags), the values of ``np.nonzero`` on the unpacked flags."""
    for k in range(packed.shape[0]):
        step = steps[k]
        for byte in range(packed.shape[1]):
            v = packed[k, byte]
            if v == 0:
                continue
            for bit in range(8):
                if v & (128 >> bit):
                    flag = byte * 8 + bit
                    if flag >= count:  # padding (zero by packbits)
                        break
                    out_s[at] = step
                    if with_r:
                        out_r[at] = flag // N
                    out_f[at] = flag % N
                    at += 1
    return at


#: Set bits of each byte value.
_POP = np.array([bin(b).count("1") for b in range(256)], dtype=np.int64)


def _popcount(bits: list, chunk: int = 1024) -> int:
    """The number of set flags in ``bits`` (the padding bits of packbits are zero)."""
    return sum(int(_POP[np.stack(bits[k : k + chunk])].sum()) for k in range(0, len(bits), chunk))


def _index_type(n: int) -> type:
    """The smallest signed integer type from int16 up that holds ``0 .. n - 1``."""
    for t in (np.int16, np.int32):
        if n - 1 <= np.iinfo(t).max:
            return t
    return np.int64
