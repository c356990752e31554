"""Parameter grids: ``--grid key.path=v1,v2,...`` parsed and checked like ``--set``.

Key paths are dotted as ``--set`` takes them (``simulation.q``,
``disturbance.terms.1.omega``); values are in TOML syntax, split at the commas outside
brackets, braces and quotes.

Grid point ``g`` indexes the cartesian product of the grid's values in the order the
keys were given, the last key varying fastest (as :func:`itertools.product`): with
``--grid a.x=1,2 --grid b.y=10,20,30`` point 0 is (1, 10), point 1 is (1, 20), point 3
is (2, 10). The scenario of point ``g`` is the base scenario with the ``--set``
overrides and then the grid's ``key=value`` overrides, exactly as
``fomas run NAME --set ... --set key=value ... --grid-point g --realization r``.

Examples
--------
>>> from fomas.sweep.grid import Grid
>>> grid = Grid.parse(["simulation.q=0.8,0.9", "trigger.kind=eq4,periodic"])
>>> grid.shape, grid.size
((2, 2), 4)
>>> grid.point_sets(3)
['simulation.q=0.9', 'trigger.kind=periodic']
>>> Grid.parse(["fault.rho={ uniform = [0.5, 1.0] },1.0"]).values
(('{ uniform = [0.5, 1.0] }', '1.0'),)
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass
from typing import Any

import numpy as np

from fomas.errors import ConfigError, FomasError

__all__ = ["Grid", "split_values"]

_OPEN, _CLOSE = "[{(", "]})"


def split_values(text: str) -> list[str]:
    """Split ``v1,v2,...`` at the commas outside brackets, braces and quotes.

    Each piece is stripped of the spaces around it; nothing else is parsed, so the
    pieces stay in TOML syntax as written.

    Parameters
    ----------
    text : str
        The values of one ``--grid`` item, the text after its ``=``.

    Returns
    -------
    list of str
        The values as written, in order (one empty string for an empty ``text``).

    Examples
    --------
    >>> from fomas.sweep.grid import split_values
    >>> split_values("1, [1, 2], { uniform = [0, 1] }, 'a,b'")
    ['1', '[1, 2]', '{ uniform = [0, 1] }', "'a,b'"]
    """
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch in _OPEN:
            depth += 1
        elif ch in _CLOSE:
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _typed(raw: str) -> Any:
    """The value ``--set`` would give (TOML syntax, else the bare string)."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


@dataclass(frozen=True)
class Grid:
    """The keys of a sweep and their values (as written), in the order given.

    Grid point ``g`` indexes the cartesian product of :attr:`values`, the last key
    varying fastest (as :func:`itertools.product`). Build one with :meth:`parse`; a grid
    without keys has a single point, the scenario itself.

    Parameters
    ----------
    keys : tuple of str, optional
        Dotted key paths as ``--set`` takes them (``simulation.q``).
    values : tuple of tuple of str, optional
        The values of each key, as written (TOML syntax), one tuple per key.

    See Also
    --------
    fomas.sweep.runner.sweep : Run a sweep over a grid.

    Examples
    --------
    >>> from fomas.sweep.grid import Grid
    >>> grid = Grid.parse(["simulation.q=0.8,0.9", "trigger.kind=eq4,periodic,theorem3"])
    >>> grid.keys, grid.shape, grid.size
    (('simulation.q', 'trigger.kind'), (2, 3), 6)
    >>> grid.point_sets(4)
    ['simulation.q=0.9', 'trigger.kind=periodic']
    >>> Grid().size, Grid().point_sets(0)
    (1, [])
    """

    keys: tuple[str, ...] = ()
    values: tuple[tuple[str, ...], ...] = ()

    @classmethod
    def parse(cls, specs: list[str] | tuple[str, ...]) -> Grid:
        """Parse ``key.path=v1,v2,...`` items (syntax only; see :meth:`check`).

        Values are split with :func:`split_values`. Whether the keys exist in the
        scenario and the values fit them is checked by :meth:`check`.

        Parameters
        ----------
        specs : list of str or tuple of str
            ``--grid`` items, ``table.key=v1,v2,...``, one per key; None or empty for
            a grid without keys.

        Returns
        -------
        Grid
            The keys and values in the order given.

        Raises
        ------
        fomas.errors.ConfigError
            When an item has no ``=``, its key is not ``table.key``, a key is given
            twice, a value is empty, or a value is given twice (``1`` and ``1.0``
            count as the same).

        Examples
        --------
        >>> from fomas.sweep.grid import Grid
        >>> Grid.parse(["fault.rho={ uniform = [0.5, 1.0] },1.0"]).values
        (('{ uniform = [0.5, 1.0] }', '1.0'),)
        >>> Grid.parse(["simulation.q=0.9,0.90"])
        Traceback (most recent call last):
        ...
        fomas.errors.ConfigError: --grid simulation.q: value '0.90' is given twice
        """
        keys: list[str] = []
        values: list[tuple[str, ...]] = []
        for item in specs or ():
            if not isinstance(item, str) or "=" not in item:
                raise ConfigError(f"--grid {item!r}: expected table.key=v1,v2,...")
            key, text = item.split("=", 1)
            key = key.strip()
            if len(key.split(".")) < 2 or not all(key.split(".")):
                raise ConfigError(f"--grid {item!r}: keys are table.key, e.g. simulation.q")
            if key in keys:
                raise ConfigError(f"--grid {key}: given twice (one --grid per key)")
            vals = split_values(text)
            if any(v == "" for v in vals):
                raise ConfigError(
                    f"--grid {item!r}: empty value; give one or more comma-separated values"
                )
            seen: set[Any] = set()
            for raw in vals:
                v = _typed(raw)
                norm = (
                    float(v) if isinstance(v, int | float) and not isinstance(v, bool) else repr(v)
                )
                if norm in seen:
                    raise ConfigError(f"--grid {key}: value {raw!r} is given twice")
                seen.add(norm)
            keys.append(key)
            values.append(tuple(vals))
        return cls(tuple(keys), tuple(values))

    @property
    def shape(self) -> tuple[int, ...]:
        """Number of values of each key, in key order (``()`` without keys)."""
        return tuple(len(v) for v in self.values)

    @property
    def size(self) -> int:
        """Number of grid points (1 without keys)."""
        return math.prod(self.shape)

    def point_sets(self, g: int) -> list[str]:
        """The ``key=value`` overrides of grid point ``g``.

        Parameters
        ----------
        g : int
            The grid point, in ``[0, size - 1]``.

        Returns
        -------
        list of str
            One ``key=value`` item per key (values as written), ready for ``--set``
            or :meth:`fomas.scenario.Scenario.with_overrides`; empty without keys.

        Raises
        ------
        fomas.errors.ConfigError
            When ``g`` is out of range.

        Examples
        --------
        >>> from fomas.sweep.grid import Grid
        >>> grid = Grid.parse(["a.x=1,2", "b.y=10,20,30"])
        >>> grid.point_sets(1), grid.point_sets(3)
        (['a.x=1', 'b.y=20'], ['a.x=2', 'b.y=10'])
        """
        if not 0 <= g < self.size:
            raise ConfigError(f"grid point must be in [0, {self.size - 1}], got {g}")
        idx = np.unravel_index(g, self.shape) if self.keys else ()
        return [f"{k}={v[int(i)]}" for k, v, i in zip(self.keys, self.values, idx, strict=True)]

    def points(self) -> list[tuple[str, ...]]:
        """Every grid point's values, in grid-point order.

        Returns
        -------
        list of tuple of str
            ``points()[g]`` holds grid point ``g``'s value of each key, as written;
            ``[()]`` without keys.

        Examples
        --------
        >>> from fomas.sweep.grid import Grid
        >>> Grid.parse(["a.x=1,2", "b.y=10,20"]).points()
        [('1', '10'), ('1', '20'), ('2', '10'), ('2', '20')]
        """
        return list(itertools.product(*self.values))

    def coords(self) -> dict[str, np.ndarray]:
        """One coordinate per key: numbers where every value is a number, else the text.

        These label the grid dims of the sweep's metrics.

        Returns
        -------
        dict of str to numpy.ndarray
            ``{key: values}`` in key order, each of shape ``(len(values),)``: float when
            every value is a number and one is a float, int64 when all are integers,
            else the values as written (str).

        Examples
        --------
        >>> from fomas.sweep.grid import Grid
        >>> grid = Grid.parse(["simulation.q=0.8,1", "network.followers=4,8", "trigger.kind=eq4"])
        >>> c = grid.coords()
        >>> {k: v.tolist() for k, v in c.items()}
        {'simulation.q': [0.8, 1.0], 'network.followers': [4, 8], 'trigger.kind': ['eq4']}
        """
        out = {}
        for key, vals in zip(self.keys, self.values, strict=True):
            typed = [_typed(v) for v in vals]
            if all(isinstance(v, int | float) and not isinstance(v, bool) for v in typed):
                kind = float if any(isinstance(v, float) for v in typed) else np.int64
                out[key] = np.asarray(typed, dtype=kind)
            else:
                out[key] = np.asarray(vals, dtype=str)
        return out

    def check(self, base: Any, sets: list[str]) -> list[Any]:
        """The scenario of every grid point, each validated; bad keys or values refused.

        Every value is first tried alone on ``base`` with ``sets``, then every point's
        scenario is built and its swarm validated (nothing is simulated).

        Parameters
        ----------
        base : fomas.scenario.Scenario
            The loaded scenario, without ``sets``.
        sets : list of str
            The sweep's ``key=value`` overrides, applied to every point before the
            grid's own.

        Returns
        -------
        list of fomas.scenario.Scenario
            ``base.with_overrides([*sets, *point_sets(g)])`` for every grid point ``g``,
            in grid-point order.

        Raises
        ------
        fomas.errors.ConfigError
            When a grid key is also in ``sets``, a value is refused by the scenario, or a
            grid point's swarm does not validate (the message names the point).

        Examples
        --------
        >>> from fomas.scenario import load
        >>> from fomas.sweep.grid import Grid
        >>> grid = Grid.parse(["simulation.q=0.8,0.9"])
        >>> points = grid.check(load("platoon"), ["simulation.t_end=0.1"])
        >>> [sc.data["simulation"]["q"] for sc in points]
        [0.8, 0.9]
        >>> points[1].overrides
        ['simulation.t_end=0.1', 'simulation.q=0.9']
        >>> grid.check(load("platoon"), ["simulation.q=0.7"])  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        fomas.errors.ConfigError: --grid simulation.q: the key is also given with --set; ...
        """
        set_keys = {s.split("=", 1)[0].strip() for s in sets if "=" in s}
        for key in self.keys:
            if key in set_keys:
                raise ConfigError(f"--grid {key}: the key is also given with --set; give it once")
        for key, vals in zip(self.keys, self.values, strict=True):
            for v in vals:
                try:
                    base.with_overrides([*sets, f"{key}={v}"])
                except ConfigError as exc:
                    raise ConfigError(f"--grid {key}={v}: {exc}") from None
        out = []
        for g in range(self.size):
            point = self.point_sets(g)
            sc = base.with_overrides([*sets, *point])
            try:
                sc.swarm().validate()
            except FomasError as exc:
                where = ", ".join(point) or "the scenario"
                raise ConfigError(f"--grid point {g} ({where}): {exc}") from None
            out.append(sc)
        return out
