"""Small input-check helpers: terse messages that name the argument and the value."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from fomas.errors import InputError


def _show(value: Any) -> str:
    arr = np.asarray(value)
    if arr.ndim == 0:
        return repr(value.item() if isinstance(value, np.generic) else value)
    if arr.size <= 6:
        return np.array2string(arr, separator=", ")
    return f"array of shape {arr.shape} (min {np.nanmin(arr):.6g}, max {np.nanmax(arr):.6g})"


def positive_float(name: str, value: Any) -> float:
    """Return ``value`` as a finite float > 0, or raise naming ``name``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` must be a positive number, got {value!r}") from None
    if not np.isfinite(x) or x <= 0.0:
        raise InputError(f"`{name}` must be a finite number > 0, got {value!r}")
    return x


def finite_array(name: str, value: Any, *, dtype: Any = float) -> np.ndarray:
    """Return ``value`` as an array of finite numbers, or raise naming ``name``."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` must be an array of numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        where = tuple(int(i) for i in bad[0]) if arr.ndim else ()
        raise InputError(
            f"`{name}` must be finite, got a non-finite value at index {where}: {_show(arr)}"
        )
    return arr


def fractional_order(name: str, value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Return the order(s) ``q`` as a float array (broadcast to ``shape``); q in (0, 1]."""
    q = finite_array(name, value)
    if np.any(q <= 0.0) or np.any(q > 1.0):
        raise InputError(f"`{name}` must be in (0, 1], got {_show(q)}")
    if shape is not None:
        try:
            q = np.broadcast_to(q, shape)
        except ValueError:
            raise InputError(
                f"`{name}` of shape {q.shape} cannot be broadcast to the state shape {shape}"
            ) from None
    return q


def one_of(name: str, value: Any, allowed: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise listing them."""
    allowed = tuple(allowed)
    if not isinstance(value, str) or value not in allowed:
        choices = ", ".join(repr(a) for a in allowed)
        raise InputError(f"`{name}` must be one of {choices}, got {value!r}")
    return value


def broadcast(
    name: str, value: Any, shape: tuple[int, ...], target: str = "the state"
) -> np.ndarray:
    """Broadcast a finite array to ``shape`` or raise naming ``name``."""
    arr = finite_array(name, value)
    try:
        return np.broadcast_to(arr, shape)
    except ValueError:
        raise InputError(
            f"`{name}` of shape {arr.shape} cannot be broadcast to {target} shape {shape}"
        ) from None


def fits(name: str, value: Any, shape: tuple[int, ...], allowed: str) -> None:
    """Refuse ``value`` unless it broadcasts to ``shape``; ``allowed`` says what does."""
    arr = np.asarray(value)
    try:
        np.broadcast_to(arr, shape)
    except ValueError:
        raise InputError(f"`{name}` of shape {arr.shape} does not fit: {allowed}") from None
