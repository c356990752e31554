"""How much memory a run takes, estimated before anything is allocated.

:func:`estimate` adds up what a closed-loop run holds at its peak, from the sizes alone
(followers ``N``, leaders ``M``, states ``n``, inputs ``m``, steps, realizations,
``save_every``): the dense graph matrices, the fractional history, the recorded series
with the dataset and NetCDF copies made of them, and the event lists. The series
factor is measured: ``fomas run example2`` with every step saved took 5.45 kB of peak
memory per saved sample (452 MiB at T = 20 s, 562 MiB at T = 40 s), three times the
1.82 kB the dataset holds per sample. :func:`check` refuses a run whose estimate is
more than the memory this process can have (:func:`available_memory`), naming what
shrinks it.

Examples
--------
>>> fp = estimate(N=18, M=6, n=2, m=1, n_steps=20_000, save_every=10)
>>> 20 < fp.certain / 2**20 < 400   # MiB, the process's base included
True
"""

from __future__ import annotations

import contextlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

from fomas.errors import InputError

__all__ = ["BASE_BYTES", "Footprint", "available_memory", "check", "estimate"]

#: Resident memory of a fomas process before the run (interpreter, numpy, numba,
#: xarray, matplotlib): measured 340-360 MiB for ``fomas run``.
BASE_BYTES = 350 * 2**20
#: Peak bytes per byte of the recorded dataset (engine records, dataset, NetCDF copy).
SERIES_FACTOR = 3
#: Bytes per event at the peak: three int64 lists, doubled while they are joined.
EVENT_BYTES = 48
_DIRECT_MAX = 512  # as fomas.fractional.stepper.AUTO_DIRECT_MAX_STEPS
_SOE_NODES = 2 * 33 + 6 * 100  # window ring (twice) and about 100 modes of 6 sums


@dataclass(frozen=True)
class Footprint:
    """Estimated peak bytes of a run, by part; ``events`` is the worst case (every
    follower firing every step) unless the trigger is periodic.

    Built by :func:`estimate`; all sizes are in bytes.

    Parameters
    ----------
    graph : int
        The dense graph matrices.
    history : int
        The fractional history (memory) of the stepper.
    series : int
        The recorded series at their peak (engine records, dataset, NetCDF copy):
        ``SERIES_FACTOR`` times ``dataset``.
    events : int
        The event lists: exact when ``events_exact``, else an upper bound.
    dataset : int
        The results dataset alone (about the size of ``results.nc``).
    events_exact : bool, default False
        Whether ``events`` comes from a known number of events per step.

    Examples
    --------
    >>> fp = Footprint(graph=0, history=1024, series=3000, events=48, dataset=1000)
    >>> fp.certain - BASE_BYTES, fp.worst - BASE_BYTES
    (4024, 4072)
    >>> fp.describe()
    'saved series 2.9 KiB, history 1.0 KiB, graph 0 B, events up to 48 B'
    """

    graph: int
    history: int
    series: int
    events: int
    dataset: int  # the results dataset alone (about the size of results.nc)
    events_exact: bool = False

    @property
    def certain(self) -> int:
        """What the run needs whatever its trigger does (the process's base included)."""
        return BASE_BYTES + self.graph + self.history + self.series

    @property
    def worst(self) -> int:
        """``certain`` plus ``events``: the peak if the events reach their estimate."""
        return self.certain + self.events

    def describe(self) -> str:
        """The parts' sizes as text, for messages.

        Returns
        -------
        str
            The series, history, graph and events sizes (``"up to"`` before an
            inexact events size).
        """
        parts = [
            f"saved series {_size(self.series)}",
            f"history {_size(self.history)}",
            f"graph {_size(self.graph)}",
            f"events {'' if self.events_exact else 'up to '}{_size(self.events)}",
        ]
        return ", ".join(parts)


def _size(n: float) -> str:
    from fomas.files import size_text

    return size_text(n)


def estimate(
    *,
    N: int,
    M: int,
    n: int,
    m: int,
    n_steps: int,
    R: int = 1,
    save_every: int = 1,
    ref_states: int = 0,
    law_states: int = 0,
    history: str = "auto",
    noisy: bool = True,
    events_per_step: float | None = None,
    graph: bool = True,
) -> Footprint:
    """The :class:`Footprint` of a run of these sizes.

    Parameters
    ----------
    N : int
        Number of followers.
    M : int
        Number of leaders.
    n : int
        Number of states per agent.
    m : int
        Number of inputs per follower.
    n_steps : int
        Number of steps of the run.
    R : int, default 1
        Number of realizations.
    save_every : int, default 1
        Record every ``save_every``-th step (values below 1 count as 1).
    ref_states : int, default 0
        The reference's own states per follower (the estimates).
    law_states : int, default 0
        The law's own states per follower (the adaptive gains); these are recorded.
    history : {"auto", "direct", "soe"}, default "auto"
        The stepper's memory strategy: ``"direct"`` keeps every step,
        ``"auto"`` does so up to 512 steps; otherwise a compressed memory of a fixed
        number of nodes is assumed.
    noisy : bool, default True
        Whether the states carry Brownian noise (it doubles the history).
    events_per_step : float or None, optional
        Followers firing per step and realization when known (a periodic trigger);
        None assumes every follower every step (the worst case).
    graph : bool, default True
        Count the dense graph matrices (False when they are already built).

    Returns
    -------
    Footprint
        The estimate, by part.

    Examples
    --------
    >>> fp = estimate(N=2, M=1, n=2, m=1, n_steps=100, noisy=False)
    >>> fp.history  # 8 bytes x (2 + 1) agents x 2 states x 101 steps
    4848
    >>> fp.events_exact, estimate(N=2, M=1, n=2, m=1, n_steps=100, events_per_step=2).events_exact
    (False, True)
    """
    N, M, n, m, R = int(N), int(M), int(n), int(m), int(R)
    n_steps, save_every = int(n_steps), max(1, int(save_every))
    g_bytes = 6 * 8 * (N + M) ** 2 if graph else 0
    D = N * n + M * n + N * (int(ref_states) + int(law_states))
    direct = history == "direct" or (history == "auto" and n_steps <= _DIRECT_MAX)
    nodes = (n_steps + 1) if direct else _SOE_NODES
    hist = 8 * R * D * nodes * (2 if noisy else 1)
    T = n_steps // save_every + 2
    per_sample = 4 * N * n + 3 * N * m + M * n + N + N * int(law_states)
    dataset = 8 * R * T * per_sample
    exact = events_per_step is not None
    fired = (events_per_step if exact else N) * R * (n_steps + 1)
    events = int(EVENT_BYTES * fired + R * N * (n_steps + 1) / 8)
    return Footprint(
        graph=g_bytes,
        history=hist,
        series=SERIES_FACTOR * dataset,
        events=events,
        dataset=dataset,
        events_exact=exact,
    )


def available_memory() -> int:
    """Bytes this process can still get: the least of the system's available memory,
    the cgroup's limit less its usage, and the address-space limit (``ulimit -v``).

    ``FOMAS_MEMORY_LIMIT`` (bytes) overrides it, e.g. to test the refusal.

    Returns
    -------
    int
        Bytes, ``>= 0`` (``2**62`` where no limit can be read).

    Examples
    --------
    >>> import os
    >>> from unittest import mock
    >>> with mock.patch.dict(os.environ, {"FOMAS_MEMORY_LIMIT": "1e9"}):
    ...     available_memory()
    1000000000
    >>> available_memory() >= 0
    True
    """
    env = os.environ.get("FOMAS_MEMORY_LIMIT")
    if env:
        with contextlib.suppress(ValueError):
            return int(float(env))
    limits = []
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                limits.append(int(line.split()[1]) * 1024)
    with contextlib.suppress(OSError, ValueError):
        cg = Path("/sys/fs/cgroup")
        lim = (cg / "memory.max").read_text().strip()
        if lim != "max":
            used = int((cg / "memory.current").read_text().strip())
            limits.append(int(lim) - used)
    with contextlib.suppress(ImportError, OSError, ValueError):
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            limits.append(soft - BASE_BYTES)
    if not limits:  # pragma: no cover - not Linux
        return 2**62
    return max(0, min(limits))


def check(fp: Footprint, *, what: str = "this run", shrink: str | None = None) -> None:
    """Refuse (:class:`~fomas.errors.InputError`) when ``fp.certain`` exceeds the memory
    available; ``shrink`` names what makes it smaller (default: the scenario keys).

    Parameters
    ----------
    fp : Footprint
        The run's estimate; its ``certain`` bytes are compared with
        :func:`available_memory`.
    what : str, default "this run"
        How the run is named in the message.
    shrink : str or None, optional
        What makes the run smaller, in the message (default: the scenario keys
        ``simulation.save_every``, ``simulation.t_end`` and ``network.followers``).

    Raises
    ------
    InputError
        If ``fp.certain`` is more than the memory available.

    Examples
    --------
    >>> import os
    >>> from unittest import mock
    >>> fp = estimate(N=2, M=1, n=2, m=1, n_steps=100)
    >>> with mock.patch.dict(os.environ, {"FOMAS_MEMORY_LIMIT": str(2**40)}):
    ...     check(fp)  # fits: nothing happens
    >>> with mock.patch.dict(os.environ, {"FOMAS_MEMORY_LIMIT": str(2**20)}):
    ...     check(fp, what="demo")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: demo needs about 350.1 MiB of memory (...), more than the 1.0 MiB ...
    """
    avail = available_memory()
    if fp.certain <= avail:
        return
    shrink = shrink or (
        "simulation.save_every (record fewer samples), simulation.t_end, or network.followers"
    )
    raise InputError(
        f"{what} needs about {_size(fp.certain)} of memory ({fp.describe()}, "
        f"{_size(BASE_BYTES)} for the process), more than the {_size(avail)} available; "
        f"shrink it with {shrink}"
    )


def steps(t_end: float, h: float) -> int:
    """The number of steps a run of ``t_end`` at ``h`` takes (as :func:`fomas.sim.simulate`)."""
    return max(1, math.ceil(float(t_end) / float(h) - 1e-9))
