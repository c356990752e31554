"""Event triggers: when a follower samples its control and broadcasts (SPEC §5).

Between events the control is held (eq. 12). Every follower fires at t = 0. Each
trigger is a :class:`fomas.parts.Part` of slot ``"trigger"`` with two kernels:
``fire`` (the condition) and ``gate`` (may it fire now). Every event trigger takes an
optional minimum dwell time (time regularisation against Zeno behaviour), a gate: no
event fires sooner than ``dwell`` after the previous one of the same follower. The
periodic trigger fires on its schedule (a dwell does not apply to it).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from fomas._checks import finite_array
from fomas._jit import kernel, sumsq, sumsq_diff
from fomas.errors import FomasWarning, InputError
from fomas.parts import Context, Part

__all__ = ["Eq4Trigger", "Periodic", "Theorem3Trigger", "Trigger", "check_lemma5", "lemma5_bound"]


def _nonneg(name, v):
    x = float(finite_array(name, v))
    if x < 0:
        raise InputError(f"`{name}` must be >= 0, got {v!r}")
    return x


class GateParams(NamedTuple):
    dwell: float  # s


@kernel
def gate_dwell(p, t, last_t):
    """A dwell time: no event sooner than ``dwell`` after the previous one (``dwell = 0``:
    always open, since ``last_t <= t``)."""
    return (t - last_t) >= p.dwell - 1e-12


class Trigger(Part):
    """Base of the triggers: the parts of slot ``"trigger"``.

    A trigger decides when a follower samples its control and broadcasts. Its kernels
    are ``fire`` (the condition, from the subclass's ``kernels``) and ``gate`` (may it
    fire now: the minimum dwell time, :meth:`gate_params`). The class attributes
    ``dwell`` (s) and ``name`` are the defaults a subclass's fields replace.

    Examples
    --------
    >>> from fomas.control import Eq4Trigger, Trigger
    >>> trig = Eq4Trigger(delta=0.01, dwell=0.05)
    >>> isinstance(trig, Trigger), trig.slot
    (True, 'trigger')
    >>> sorted(trig.kernel_map())
    ['fire', 'gate']
    >>> trig.gate_params()
    GateParams(dwell=0.05)
    """

    slot: ClassVar[str] = "trigger"
    dwell: float = 0.0
    name: str = "trigger"

    def kernel_map(self) -> dict:
        """The trigger's ``fire`` kernel and the dwell gate.

        Returns
        -------
        dict of str to callable
            ``"fire"`` (the subclass's) and ``"gate"`` (the dwell time's).
        """
        return {"fire": self.kernels["fire"], "gate": gate_dwell}

    def gate_params(self) -> GateParams:
        """The dwell gate's parameters (the dwell wraps every event trigger).

        Returns
        -------
        GateParams
            ``dwell``, in seconds: no event sooner than that after the follower's
            previous one (0: always open).
        """
        return GateParams(float(self.dwell))


class PeriodicParams(NamedTuple):
    every: int  # steps between events (1: every step)


@kernel
def periodic_fire(p, t, nstep, s, v, v_last):
    """Every ``every`` steps."""
    return nstep % p.every == 0


@dataclass(frozen=True)
class Periodic(Trigger):
    """Time-triggered sampling: every step (``period = 0``) or every ``period`` seconds.

    Every follower fires at t = 0, then every ``every(h)`` steps; ``period`` is rounded
    to a whole number of steps (at least one).

    Parameters
    ----------
    period : float, default 0.0
        Seconds between events, ``>= 0``; 0: every step.
    dwell : float, default 0.0
        Accepted (``>= 0``) but unused: a trigger on its schedule has no dwell gate.
    name : str, default "periodic"
        The trigger's name in results and tables.

    Raises
    ------
    fomas.errors.InputError
        When ``period`` or ``dwell`` is negative or not a finite number.

    Examples
    --------
    >>> from fomas.control import Periodic
    >>> trig = Periodic(period=0.05)
    >>> trig.every(0.01), trig.every(0.03), Periodic().every(0.01)
    (5, 2, 1)
    >>> Periodic(period=0.05, dwell=1.0).gate_params()
    GateParams(dwell=0.0)
    """

    period: float = 0.0
    dwell: float = 0.0
    name: str = "periodic"
    kernels: ClassVar = {"fire": periodic_fire}

    def __post_init__(self):
        object.__setattr__(self, "period", _nonneg("period", self.period))
        object.__setattr__(self, "dwell", _nonneg("dwell", self.dwell))

    def gate_params(self) -> GateParams:
        """An open gate: on its schedule, a dwell does not apply.

        Returns
        -------
        GateParams
            ``dwell = 0``.
        """
        return GateParams(0.0)  # on schedule: a dwell does not apply

    def every(self, h: float) -> int:
        """Steps between events at the step ``h``.

        Parameters
        ----------
        h : float
            The step, in seconds.

        Returns
        -------
        int
            ``round(period / h)``, at least 1; 1 when ``period = 0``.
        """
        return max(1, round(self.period / h)) if self.period > 0 else 1

    def pack(self, ctx: Context) -> PeriodicParams:
        """The schedule the kernel receives, in steps.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        PeriodicParams
            ``every``, the steps between events at the run's step ``ctx.h``.
        """
        return PeriodicParams(self.every(ctx.h))


class Eq4Params(NamedTuple):
    delta: float


@kernel
def eq4_fire(p, t, nstep, s, v, v_last):
    """``|s|^2 >= delta |v|^2``."""
    return sumsq(s) >= p.delta * sumsq(v)


@dataclass(frozen=True)
class Eq4Trigger(Trigger):
    """The paper's eq. 4 as written: fire when ``|s_i|^2 >= delta |v_i|^2``.

    ``s_i`` is the follower's surface and ``v_i`` its measured state, both at the step.
    On the law's own surface, Lemma 5 asks for ``delta < lambda_min(C^T C) /
    lambda_max(C^T C)`` (:func:`lemma5_bound`); :meth:`check` warns when it does not
    hold.

    Parameters
    ----------
    delta : float, default 0.02
        The threshold, ``>= 0`` (a ratio of squared norms, no unit).
    dwell : float, default 0.0
        Minimum time between two events of a follower, in seconds, ``>= 0``.
    name : str, default "eq4"
        The trigger's name in results and tables.

    Raises
    ------
    fomas.errors.InputError
        When ``delta`` or ``dwell`` is negative or not a finite number.

    Examples
    --------
    >>> from fomas.control import Eq4Trigger
    >>> from fomas.parts import Context
    >>> trig = Eq4Trigger(delta=0.015, dwell=0.01)
    >>> trig.pack(Context.sizes(N=2, M=1, n=2, m=1)), trig.gate_params()
    (Eq4Params(delta=0.015), GateParams(dwell=0.01))
    """

    delta: float = 0.02
    dwell: float = 0.0
    name: str = "eq4"
    kernels: ClassVar = {"fire": eq4_fire}

    def __post_init__(self):
        object.__setattr__(self, "delta", _nonneg("delta", self.delta))
        object.__setattr__(self, "dwell", _nonneg("dwell", self.dwell))

    def check(self, ctx: Context) -> None:
        """Warn when ``delta`` breaks Lemma 5's bound on the law's own surface.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Warns
        -----
        fomas.errors.FomasWarning
            When ``ctx.law_surface`` and ``delta >= lemma5_bound(ctx.C)``.
        """
        if ctx.law_surface:  # Lemma 5 is about the law's own surface
            check_lemma5(self, ctx.C)

    def pack(self, ctx: Context) -> Eq4Params:
        """The threshold the kernel receives.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        Eq4Params
            ``delta``.
        """
        return Eq4Params(float(self.delta))


class Theorem3Params(NamedTuple):
    mu: float
    delta: float


@kernel
def theorem3_fire(p, t, nstep, s, v, v_last):
    """``|v_last - v|^2 >= mu |v|^2 + delta``."""
    return sumsq_diff(v_last, v) >= p.mu * sumsq(v) + p.delta


@dataclass(frozen=True)
class Theorem3Trigger(Trigger):
    """Theorem 3's trigger: fire when ``|v_i(t_k) - v_i(t)|^2 >= mu |v_i(t)|^2 + delta``.

    ``v_i(t_k)`` is the follower's measured state at its last event and ``v_i(t)`` the
    one now: a relative threshold ``mu`` and an absolute one ``delta``.

    Parameters
    ----------
    mu : float, default 0.05
        The relative threshold, ``>= 0`` (no unit).
    delta : float, default 1e-4
        The absolute threshold, ``>= 0``, in squared state units.
    dwell : float, default 0.0
        Minimum time between two events of a follower, in seconds, ``>= 0``.
    name : str, default "theorem3"
        The trigger's name in results and tables.

    Raises
    ------
    fomas.errors.InputError
        When ``mu``, ``delta`` or ``dwell`` is negative or not a finite number.

    Examples
    --------
    >>> from fomas.control import Theorem3Trigger
    >>> from fomas.parts import Context
    >>> Theorem3Trigger(mu=0.1).pack(Context.sizes(N=2, M=1, n=2, m=1))
    Theorem3Params(mu=0.1, delta=0.0001)
    """

    mu: float = 0.05
    delta: float = 1e-4
    dwell: float = 0.0
    name: str = "theorem3"
    kernels: ClassVar = {"fire": theorem3_fire}

    def __post_init__(self):
        object.__setattr__(self, "mu", _nonneg("mu", self.mu))
        object.__setattr__(self, "delta", _nonneg("delta", self.delta))
        object.__setattr__(self, "dwell", _nonneg("dwell", self.dwell))

    def pack(self, ctx: Context) -> Theorem3Params:
        """The thresholds the kernel receives.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        Theorem3Params
            ``mu`` and ``delta``.
        """
        return Theorem3Params(float(self.mu), float(self.delta))


def lemma5_bound(C: np.ndarray) -> float:
    """Lemma 5's bound ``lambda_min(C^T C) / lambda_max(C^T C)`` on the trigger's ``delta``.

    Parameters
    ----------
    C : numpy.ndarray
        The surface, shape ``(m, n)``.

    Returns
    -------
    float
        The ratio of the extreme eigenvalues of ``C^T C`` (0 when ``C = 0``). With
        fewer inputs than states (``m < n``) ``C^T C`` is singular and the bound is 0.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.control import lemma5_bound
    >>> lemma5_bound(np.array([[1.0, 0.0], [0.0, 2.0]]))
    0.25
    >>> lemma5_bound(np.array([[1.0, 0.5]]))
    0.0
    """
    ev = np.linalg.eigvalsh(C.T @ C)
    return float(ev[0] / ev[-1]) if ev[-1] > 0 else 0.0


def check_lemma5(trigger: Trigger, C: np.ndarray) -> None:
    """Warn when an eq. 4 trigger's ``delta`` breaks Lemma 5's bound.

    Parameters
    ----------
    trigger : Trigger
        The trigger; only an :class:`Eq4Trigger` is checked.
    C : numpy.ndarray
        The law's surface, shape ``(m, n)``.

    Warns
    -----
    fomas.errors.FomasWarning
        When ``trigger.delta >= lemma5_bound(C)``: the paper's guarantee does not apply.

    Examples
    --------
    >>> import warnings
    >>> import numpy as np
    >>> from fomas.control import Eq4Trigger
    >>> from fomas.control.triggers import check_lemma5
    >>> C = np.array([[1.0, 0.0], [0.0, 2.0]])  # the bound is 0.25
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     check_lemma5(Eq4Trigger(delta=0.2), C)
    ...     check_lemma5(Eq4Trigger(delta=0.3), C)
    >>> [type(w.message).__name__ for w in caught]
    ['FomasWarning']
    """
    if isinstance(trigger, Eq4Trigger):
        b = lemma5_bound(C)
        if not trigger.delta < b:
            warnings.warn(
                f"trigger delta = {trigger.delta:g} violates Lemma 5's bound delta < "
                f"lambda_min(C^T C) / lambda_max(C^T C) = {b:g} (C = {C.tolist()}); the "
                "paper's guarantee does not apply",
                FomasWarning,
                stacklevel=3,
            )
