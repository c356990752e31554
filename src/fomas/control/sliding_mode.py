r"""The fault-tolerant sliding-mode law of eq. 9, with its adaptive estimates (SPEC §4).

.. math:: u = \hat\rho^{-1} (CB)^{-1} \bigl(-K s - \eta\,\mathrm{sgn}(s)
          - C(A v - A_L \hat y) + C B_L r_L - CB \hat f - \hat d - H s(t - \tau)\bigr)

so that with exact estimates ``D^q s = -K s - eta sgn(s)`` (eq. 11's reaching law).
The adaptive laws follow from ``V = s^T s / 2 + sum of (estimation error)^2 / (2 gamma)``:
``rho_hat' = gamma_rho diag(u_a) (CB)^T s`` projected onto ``[rho_min, 1]``,
``f_hat' = gamma_f (CB)^T s`` and ``d_hat' = gamma_d s`` (``d`` is the matched
disturbance ``C zeta`` in surface coordinates, ``u_a`` the saturated delayed input).
The projection zeroes the rate of ``rho_hat`` at a bound it pushes against, and the
estimate in force is the state projected onto ``[rho_min, 1]``, so it never leaves the
interval even where a step carried the state past a bound. Saturation handling
(``anti_windup``): conditional integration, a channel's estimates stop adapting while
that channel is saturated (the paper's "inverse saturation" is only conceptual; bounded
control with anti-windup is its intent). The states per follower are ``rho_hat``,
``f_hat``, ``d_hat`` (``m`` each, order 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from fomas._checks import finite_array
from fomas._jit import kernel, mn, mx, row_dot, sgn
from fomas.control.laws import Law, gain_matrix, no_rates, surface_matrix
from fomas.errors import InputError
from fomas.parts import Context, StateSpec

__all__ = ["SlidingModeLaw"]


def _nonneg(name: str, v: Any) -> float:
    x = float(finite_array(name, v))
    if x < 0:
        raise InputError(f"`{name}` must be >= 0, got {v!r}")
    return x


class SMCParams(NamedTuple):
    K: np.ndarray  # (m, m)
    eta: float
    width: float  # boundary layer of sgn
    CA: np.ndarray  # C A (m, n)
    CAL: np.ndarray  # C A_L (m, n); zeros without one shared A_L
    has_cal: bool
    CBL: np.ndarray  # C B_L (m, k)
    has_lin: bool
    CB: np.ndarray  # (m, m)
    CBinv: np.ndarray  # (m, m)
    adaptive: bool
    rho_min: float
    H: float
    g_rho: float
    g_f: float
    g_d: float
    anti_windup: bool
    nu: np.ndarray  # (m,) scratch


@kernel
def smc_control(p, t, i, x, out):
    """The equivalent control of the module docstring, for one follower."""
    s, _, vm, yh, _, est, lin, sdel = x
    m = out.shape[0]
    nu = p.nu
    for k in range(m):
        v = -row_dot(s, p.K, k) - p.eta * sgn(s[k], p.width) - row_dot(vm, p.CA, k)
        v = v + (row_dot(yh, p.CAL, k) if p.has_cal else 0.0)
        if p.has_lin:  # the leaders' known input moves the target too
            v = v + row_dot(lin, p.CBL, k)
        if p.H > 0:  # Theorem 1's -H s(t - tau) (s(t) without a delay)
            v = v - p.H * sdel[k]
        nu[k] = v
    if p.adaptive:  # - C B f_hat - d_hat
        f_hat = est[m : 2 * m]
        for k in range(m):
            nu[k] = nu[k] - row_dot(f_hat, p.CB, k) - est[2 * m + k]
    for k in range(m):
        u = row_dot(nu, p.CBinv, k)
        if p.adaptive:  # the estimate in force: projected onto [rho_min, 1]
            u = u / mn(mx(est[k], p.rho_min), 1.0)
        out[k] = u


@kernel
def smc_rates(p, x, est, out):
    """``rho_hat', f_hat', d_hat'`` (projection, conditional integration)."""
    s, us, saturated = x
    m = s.shape[0]
    for k in range(m):
        acc = s[0] * p.CB[0, k]
        for j in range(1, m):
            acc = acc + s[j] * p.CB[j, k]
        rr = p.g_rho * us[k] * acc
        rh = est[k]
        if ((rh <= p.rho_min) and (rr < 0)) or ((rh >= 1.0) and (rr > 0)):
            rr = 0.0
        r1 = p.g_f * acc
        r2 = p.g_d * s[k]
        if p.anti_windup and saturated[k] != 0.0:
            rr, r1, r2 = 0.0, 0.0, 0.0
        out[k] = rr
        out[m + k] = r1
        out[2 * m + k] = r2


@dataclass(frozen=True)
class SlidingModeLaw(Law):
    """Fault-tolerant sliding-mode law with adaptive estimates (module docstring).

    ``K`` (a number, ``m`` numbers or ``(m, m)``), ``eta`` (switching gain), ``C``
    (``(m, n)``, ``C B`` must be invertible). ``adaptive``: estimate rho, the bias and the
    matched disturbance (off: rho_hat = 1, f_hat = d_hat = 0, "no fault tolerance").
    ``rho_hat0``: the initial effectiveness estimate (1: no fault assumed). ``H``:
    Theorem 1's delay term ``-H s(t - tau)``. ``boundary_layer``: width replacing
    ``sgn`` against chattering.

    At a constant equilibrium only the combination ``rho_hat u + f_hat (+ d_hat)`` is
    determined by ``s = 0``: rho, the bias and the disturbance are learned separately
    only under persistent excitation (or when rho is known: ``gamma_rho = 0`` with
    ``rho_hat0 = rho``, then a constant bias is learned exactly).
    """

    K: Any = 2.0
    eta: float = 0.1
    C: Any = (1.0, 1.0)
    adaptive: bool = True
    gamma_rho: float = 1.0
    gamma_f: float = 2.0
    gamma_d: float = 2.0
    rho_min: float = 0.1
    rho_hat0: float = 1.0
    anti_windup: bool = True
    H: float = 0.0
    boundary_layer: float = 0.05
    name: str = "smc"
    kernels: ClassVar = {"control": smc_control, "rates": smc_rates}

    def __post_init__(self):
        for nm in ("eta", "gamma_rho", "gamma_f", "gamma_d", "H", "boundary_layer"):
            object.__setattr__(self, nm, _nonneg(nm, getattr(self, nm)))
        r = float(finite_array("rho_min", self.rho_min))
        if not 0 < r <= 1:
            raise InputError(f"`rho_min` must be in (0, 1], got {self.rho_min!r}")
        object.__setattr__(self, "rho_min", r)
        r0 = float(finite_array("rho_hat0", self.rho_hat0))
        if not r <= r0 <= 1:
            raise InputError(
                f"`rho_hat0` must be in [rho_min, 1] = [{r:g}, 1], got {self.rho_hat0!r}"
            )
        object.__setattr__(self, "rho_hat0", r0)

    def kernel_map(self) -> dict:
        return dict(self.kernels) if self.adaptive else {"control": smc_control, "rates": no_rates}

    @property
    def needs_delayed_s(self) -> bool:
        return self.H > 0

    def surface(self, n: int, m: int) -> np.ndarray:
        return surface_matrix(self.C, n, m)

    def check(self, ctx: Context) -> None:
        C = surface_matrix(self.C, ctx.n, ctx.m)
        gain_matrix("K", self.K, ctx.m)
        if ctx.B.shape[0] != 1:
            raise InputError("the sliding-mode law needs one shared `B`")
        CB = C @ ctx.B[0]
        if abs(np.linalg.det(CB)) < 1e-12:
            raise InputError(
                f"the sliding-mode law needs C B invertible, got C B = {CB.tolist()} "
                f"(C = {C.tolist()}); use the plain law u = -K s for such a surface "
                "or a surface like C = [lambda, 1]"
            )

    def states(self, ctx: Context) -> tuple[StateSpec, ...]:
        """``rho_hat, f_hat, d_hat`` per follower (``3 m``, order 1), when adaptive."""
        return (StateSpec("est", 3 * ctx.m, 1.0),) if self.adaptive else ()

    def initial(self, ctx: Context) -> np.ndarray:
        """The states at t = 0 per follower: ``rho_hat0``, then zeros."""
        x = np.zeros(3 * ctx.m)
        x[: ctx.m] = self.rho_hat0
        return x

    def estimates(self, states: np.ndarray) -> np.ndarray:
        """``rho_hat, f_hat, d_hat`` (T, R, N, 3, m); ``rho_hat`` as the estimate in force,
        projected onto ``[rho_min, 1]``."""
        est = states.reshape(*states.shape[:-1], 3, -1).copy()
        est[..., 0, :] = np.minimum(np.maximum(est[..., 0, :], self.rho_min), 1.0)
        return est

    def pack(self, ctx: Context) -> SMCParams:
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        C = surface_matrix(self.C, ctx.n, ctx.m)
        B = ctx.B[0]
        CB = C @ B
        shared_al = ctx.AL.shape[0] == 1
        return SMCParams(
            K=f64(gain_matrix("K", self.K, ctx.m)),
            eta=float(self.eta),
            width=float(self.boundary_layer),
            CA=f64(C @ ctx.A[0]),
            CAL=f64(C @ ctx.AL[0]) if shared_al else np.zeros((ctx.m, ctx.n)),
            has_cal=shared_al,
            CBL=f64(C @ ctx.BL) if ctx.BL is not None else np.zeros((ctx.m, 0)),
            has_lin=ctx.BL is not None,
            CB=f64(CB),
            CBinv=f64(np.linalg.inv(CB)),
            adaptive=bool(self.adaptive),
            rho_min=float(self.rho_min),
            H=float(self.H),
            g_rho=float(self.gamma_rho),
            g_f=float(self.gamma_f),
            g_d=float(self.gamma_d),
            anti_windup=bool(self.anti_windup),
            nu=np.zeros(ctx.m),
        )
