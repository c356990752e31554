"""The classical containment protocol (SPEC §4), a law like any other.

``u_i = -K (sum_j a_ij (v_i - v_j) + sum_k b_ik (v_i - v_Lk))`` on the states the
followers broadcast at their events and the leaders' states, as the links deliver them
(``z`` of :mod:`fomas.parts`). It needs no surface and has no states of its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from fomas._jit import kernel, row_dot
from fomas.control.laws import Law, no_rates, state_gain
from fomas.parts import Context

__all__ = ["LinearProtocol"]


class ProtocolParams(NamedTuple):
    K: np.ndarray  # (m, n)


@kernel
def protocol_control(p, t, i, x, out):
    """``u = -K z``, ``z`` the weighted disagreement with the received states."""
    for k in range(out.shape[0]):
        out[k] = -row_dot(x[4], p.K, k)


@dataclass(frozen=True)
class LinearProtocol(Law):
    """Classical containment protocol on received neighbour states; ``K`` is ``(m, n)``.

    Examples
    --------
    >>> LinearProtocol(K=[[1.0, 2.0]]).name
    'linear-protocol'
    """

    K: Any = ((1.0, 1.0),)
    name: str = "linear-protocol"
    kernels: ClassVar = {"control": protocol_control, "rates": no_rates}
    needs_z: ClassVar[bool] = True
    #: Scenario keys: ``K`` (default all ones, ``(m, n)``).
    keys: ClassVar = {"K": "matrix"}

    @classmethod
    def from_table(cls, table: dict, env: dict) -> LinearProtocol:
        return cls(K=table.get("K", [[1.0] * env["n"]]))

    def check(self, ctx: Context) -> None:
        state_gain(self.K, ctx.n, ctx.m)

    def pack(self, ctx: Context) -> ProtocolParams:
        return ProtocolParams(np.ascontiguousarray(state_gain(self.K, ctx.n, ctx.m), dtype=float))
