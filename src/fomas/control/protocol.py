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
    """The classical containment protocol on the received neighbour states.

    ``u_i = -K z_i``, ``z_i = sum_j a_ij (v_i - v_j) + sum_k b_ik (v_i - v_Lk)`` on the
    states the followers broadcast at their events and the leaders' states, as the
    links deliver them (see the module docstring). It needs no surface and has no
    states of its own.

    Parameters
    ----------
    K : array_like, default ((1.0, 1.0),)
        The gain on the disagreement, shape ``(m, n)``. In a scenario file its default
        is ones of shape ``(1, n)``.
    name : str, default "linear-protocol"
        The law's name in results and tables.

    Examples
    --------
    >>> from fomas.control import LinearProtocol
    >>> from fomas.parts import Context
    >>> law = LinearProtocol(K=[[1.0, 2.0]])
    >>> law.name, law.needs_z, law.surface(n=2, m=1)
    ('linear-protocol', True, None)
    >>> law.pack(Context.sizes(N=2, M=1, n=2, m=1)).K
    array([[1., 2.]])
    """

    K: Any = ((1.0, 1.0),)
    name: str = "linear-protocol"
    kernels: ClassVar = {"control": protocol_control, "rates": no_rates}
    needs_z: ClassVar[bool] = True
    #: Scenario keys: ``K`` (default all ones, ``(m, n)``).
    keys: ClassVar = {"K": "matrix"}

    @classmethod
    def from_table(cls, table: dict, env: dict) -> LinearProtocol:
        """The protocol of a scenario's ``[controller]`` table.

        Parameters
        ----------
        table : dict
            The controller table (``law`` dropped): ``K``, default ones of shape
            ``(1, n)``.
        env : dict
            ``"n"``, the number of states.

        Returns
        -------
        LinearProtocol
            The law.

        Examples
        --------
        >>> from fomas.control import LinearProtocol
        >>> LinearProtocol.from_table({}, {"n": 3}).K
        [[1.0, 1.0, 1.0]]
        """
        return cls(K=table.get("K", [[1.0] * env["n"]]))

    def check(self, ctx: Context) -> None:
        """Refuse a gain that is not ``(m, n)``.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Raises
        ------
        fomas.errors.InputError
            When ``K`` is not an ``(m, n)`` array of finite numbers.
        """
        state_gain(self.K, ctx.n, ctx.m)

    def pack(self, ctx: Context) -> ProtocolParams:
        """The gain the kernel receives.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        ProtocolParams
            ``K``, the ``(m, n)`` gain as a contiguous float array.
        """
        return ProtocolParams(np.ascontiguousarray(state_gain(self.K, ctx.n, ctx.m), dtype=float))
