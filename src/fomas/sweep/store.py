"""The sweep store: a directory of committed batches, consolidated on read.

Layout of ``DIR`` (``fomas sweep ... --out DIR``)::

    sweep.json          the manifest: format, scenario (name, text hash), --set, grid, runs
    batches/            one NetCDF file per committed batch: g{g}-r{r0}-{r1}.nc (r1 exclusive),
                        the per-realization metrics of realizations r0..r1-1 of grid point g
    series/             with --save-series: the full time series of each batch
    metrics.nc          all batches consolidated: dims (grid keys..., realization[, follower])
    stats.nc, summary.csv, summary.md, figures/    written at the end (fomas.sweep.stats)

Every file is NetCDF-3 or, made with ``--format netcdf4``, NetCDF-4/HDF5 (the
manifest's ``results_format``; read back in whichever each file is). A batch is
committed by writing it to a temporary file in ``batches/``, flushing it to
disk and renaming it into place (atomic on POSIX), so a batch file is either complete
or absent; its series (``--save-series``) are written before it. Temporary files left
by an interrupted process, and series of a batch whose metrics file never landed, are
removed on the next open. What is done is read from the batch files alone, so
re-running the same sweep computes exactly the realizations no batch file holds:
nothing is computed twice and nothing is dropped. A store whose manifest differs from
the sweep asked for (another scenario text, ``--set``, grid, number of runs or
``--save-series``) is refused. One process at a time holds the store (an advisory lock
on ``DIR/.lock``).

Examples
--------
>>> import tempfile
>>> from fomas.sweep.store import Store
>>> with tempfile.TemporaryDirectory() as d:
...     st = Store.create(d, {"format": "fomas-sweep/1", "runs": 3, "grid_size": 2})
...     st.missing()
[(0, 0, 3), (1, 0, 3)]
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from fomas.errors import ConfigError, InputError
from fomas.files import MARKER, atomic_write, check_out, foreign, netcdf_engine, write_netcdf

__all__ = [
    "FORMAT",
    "IDENTITY",
    "Store",
    "consolidate",
    "store_foreign",
    "store_marker_filter",
]

FORMAT = "fomas-sweep/1"
#: Manifest fields that must match for a store to be resumed.
IDENTITY = (
    "format",
    "scenario_name",
    "scenario_sha256",
    "sets",
    "grid_keys",
    "grid_values",
    "runs",
    "save_series",
    "band",
    "hull_tol",
    "results_format",
)
#: What an identity field means when a store's manifest predates it.
IDENTITY_DEFAULTS = {"results_format": "netcdf3"}
_BATCH = re.compile(r"^g(\d+)-r(\d+)-(\d+)\.nc$")


def write_text(path: Path, text: str) -> None:
    """``text`` written atomically."""
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


_TMP = re.compile(r"^\..+\.tmp$")
_SERIES = re.compile(r"^g(\d+)-r(\d+)-(\d+)-p\d+\.nc$")
#: What the store's top level holds (figures/ is listed in the marker written at the end).
_TOP = {
    "sweep.json",
    ".lock",
    "batches",
    "series",
    "metrics.nc",
    "stats.nc",
    "summary.csv",
    "summary.md",
    MARKER,
}


def _store_file(rel: str) -> bool:
    parts = rel.split("/")
    if len(parts) == 1:
        return parts[0] in _TOP or bool(_TMP.match(parts[0]))
    if len(parts) == 2 and parts[0] == "batches":
        return bool(_BATCH.match(parts[1]) or _TMP.match(parts[1]))
    if len(parts) == 2 and parts[0] == "series":
        return bool(_SERIES.match(parts[1]) or _TMP.match(parts[1]))
    return False


def store_marker_filter(root: Path, made: list[Path]) -> Callable[[str], bool]:
    """What a store's marker lists: its own files, what this call made, what it listed.

    A store is written in place, so a file a user put there must not become fomas's
    by being present when the marker is written (``--force`` would remove it, and
    ``fomas report`` would overwrite a ``report.html``).

    Parameters
    ----------
    root : pathlib.Path
        The store.
    made : list of pathlib.Path
        Files this call wrote under ``root`` (the figures, the results).

    Returns
    -------
    callable
        ``keep(relative_path)`` for :func:`fomas.files.write_marker`.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     root = pathlib.Path(d)
    ...     keep = store_marker_filter(root, [root / "figures" / "a.png"])
    ...     [p for p in ("metrics.nc", "figures", "figures/a.png", "notes.txt") if keep(p)]
    ['metrics.nc', 'figures', 'figures/a.png']
    """
    from fomas.files import entries, owned

    known = set(owned(root) or ()) | entries(root, made)
    return lambda rel: _store_file(rel) or rel in known


def store_foreign(root: Path) -> list[str]:
    """Entries of the store ``root`` that fomas did not write there.

    Parameters
    ----------
    root : pathlib.Path
        A sweep's store (``--out DIR``).

    Returns
    -------
    list of str
        Relative paths that are not a batch, series, manifest, result or report file and
        not listed in the store's marker (the figures are).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     root = pathlib.Path(d)
    ...     _ = (root / "sweep.json").write_text("{}")
    ...     _ = (root / "notes.txt").write_text("mine")
    ...     store_foreign(root)
    ['notes.txt']
    """
    return foreign(root, _store_file)


class Store:
    """A sweep's store at ``root`` (see the module docstring); holds the lock while open.

    Made by :meth:`create`, :meth:`open` or :meth:`open_or_create`, not directly.

    Parameters
    ----------
    root : pathlib.Path
        The store's directory.
    manifest : dict
        The contents of ``sweep.json``: ``format``, ``runs``, ``grid_size``, the scenario's
        identity (:data:`IDENTITY`), ``results_format`` (``"netcdf3"`` or ``"netcdf4"``).
    lock : file object or None
        The open ``.lock`` file whose advisory lock this store holds.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with Store.create(d, {"format": FORMAT, "runs": 4, "grid_size": 1}) as st:
    ...         st.runs, st.grid_size, st.done().shape, st.results_format
    (4, 1, (1, 4), 'netcdf3')
    """

    def __init__(self, root: Path, manifest: dict[str, Any], lock: Any) -> None:
        self.root, self.manifest, self._lock = root, manifest, lock

    # -- opening ---------------------------------------------------------------------
    @staticmethod
    def _acquire(root: Path) -> Any:
        import fcntl

        fh = open(root / ".lock", "a+")  # noqa: SIM115 - held while the store is open
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise InputError(
                f"--out {root}: the store is in use by another sweep (lock on {root / '.lock'})"
            ) from None
        return fh

    @classmethod
    def create(cls, root: str | os.PathLike[str], manifest: dict[str, Any]) -> Store:
        """A new store at ``root`` (which must be absent or empty).

        Parameters
        ----------
        root : str or path-like
            The store's directory, created if absent.
        manifest : dict
            Written as ``sweep.json``.

        Returns
        -------
        Store
            The store, holding its lock.

        Raises
        ------
        InputError
            ``root`` is not empty, or another sweep holds its lock.
        """
        root = Path(root)
        if root.exists() and any(p.name != ".lock" for p in root.iterdir()):
            raise InputError(f"--out {root}: exists and is not empty")
        root.mkdir(parents=True, exist_ok=True)
        lock = cls._acquire(root)
        (root / "batches").mkdir(exist_ok=True)
        if manifest.get("save_series"):
            (root / "series").mkdir(exist_ok=True)
        write_text(root / "sweep.json", json.dumps(manifest, indent=2) + "\n")
        return cls(root, manifest, lock)

    @classmethod
    def open(cls, root: str | os.PathLike[str], manifest: dict[str, Any] | None = None) -> Store:
        """The store at ``root``; refused when its manifest differs from ``manifest``.

        Temporary files of an interrupted commit, and series of a batch whose metrics
        never landed, are removed.

        Parameters
        ----------
        root : str or path-like
            An existing store.
        manifest : dict, optional
            The sweep asked for: each :data:`IDENTITY` field must match the store's.

        Returns
        -------
        Store
            The store, with the manifest it holds.

        Raises
        ------
        InputError
            ``root`` has no readable ``sweep.json``, or the store is in use.
        ConfigError
            The store was made by a different sweep.
        """
        root = Path(root)
        path = root / "sweep.json"
        if not path.exists():
            raise InputError(f"--out {root}: not a sweep store (no sweep.json)")
        try:
            have = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"{path}: unreadable manifest: {exc}") from None
        if manifest is not None:

            def field(doc: dict[str, Any], k: str) -> Any:
                return doc.get(k, IDENTITY_DEFAULTS.get(k))

            diff = [k for k in IDENTITY if field(have, k) != field(manifest, k)]
            if diff:
                lines = "; ".join(
                    f"`{k}`: store has {field(have, k)!r}, this sweep {field(manifest, k)!r}"
                    for k in diff
                )
                hint = (
                    f"; to resume it, add --format {field(have, 'results_format')}"
                    if diff == ["results_format"]
                    else ""
                )
                raise ConfigError(
                    f"--out {root}: the store was made by a different sweep ({lines}); "
                    f"use another --out, or --force to replace it{hint}"
                )
        lock = cls._acquire(root)
        st = cls(root, have, lock)
        for d in ("batches", "series"):
            for tmp in (root / d).glob(".*.tmp") if (root / d).exists() else ():
                tmp.unlink(missing_ok=True)  # left by an interrupted commit
        committed = {p.stem for *_, p in st.batches()}
        for p in st.series_files():
            if p.stem.rsplit("-p", 1)[0] not in committed:
                p.unlink(missing_ok=True)  # series of a batch whose metrics never landed
        return st

    @classmethod
    def check_target(cls, root: str | os.PathLike[str], force: bool = False) -> None:
        """Refuse, before any work, a ``root`` where this sweep's store cannot be made.

        ``root`` must be a place fomas may write (:func:`fomas.files.check_out`) and
        absent, empty, or (with ``force``) a store fomas wrote that holds nothing else
        (see :func:`store_foreign`) and that no other sweep is using.

        Parameters
        ----------
        root : str or path-like
            The ``--out`` of the sweep.
        force : bool, optional
            ``--force``: an existing store may be replaced.

        Raises
        ------
        InputError
            ``root`` exists, is not empty and ``force`` is not given.
        ConfigError
            With ``force``: ``root`` is not a store, or holds files fomas did not write.
        """
        root = Path(root)
        check_out(root)
        if not root.exists() or not any(p.name != ".lock" for p in root.iterdir()):
            return
        if not (root / "sweep.json").exists():
            if force:
                raise ConfigError(
                    f"--out {root} is not a sweep store (no sweep.json); --force replaces "
                    "only a store fomas wrote: remove it yourself or choose another --out"
                )
            raise InputError(f"--out {root}: exists and is not empty")
        if force:
            cls.open(root).close()  # refuse to wipe a store in use
            extra = store_foreign(root)
            if extra:
                more = f" and {len(extra) - 5} more" if len(extra) > 5 else ""
                raise ConfigError(
                    f"--out {root} holds files fomas did not write ({', '.join(extra[:5])}{more});"
                    " --force replaces only fomas's own store: move them away or choose "
                    "another --out"
                )

    @classmethod
    def open_or_create(
        cls, root: str | os.PathLike[str], manifest: dict[str, Any], force: bool = False
    ) -> Store:
        """Resume the store at ``root``, or create it.

        Parameters
        ----------
        root : str or path-like
            The ``--out`` of the sweep.
        manifest : dict
            The sweep asked for (checked against a store's own).
        force : bool, optional
            Replace an existing store first (only one :meth:`check_target` accepts).

        Returns
        -------
        Store
            The store, holding its lock.
        """
        root = Path(root)
        cls.check_target(root, force)
        if force and (root / "sweep.json").exists():
            shutil.rmtree(root)
        if (root / "sweep.json").exists():
            return cls.open(root, manifest)
        return cls.create(root, manifest)

    def close(self) -> None:
        """Release the store's lock (the store stays on disk)."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- batches -----------------------------------------------------------------------
    @property
    def runs(self) -> int:
        """Realizations per grid point."""
        return int(self.manifest["runs"])

    @property
    def grid_size(self) -> int:
        """Grid points (1 without ``--grid``)."""
        return int(self.manifest.get("grid_size", 1))

    def batches(self) -> list[tuple[int, int, int, Path]]:
        """The committed batches, sorted.

        Returns
        -------
        list of (int, int, int, pathlib.Path)
            ``(g, r0, r1, path)``: grid point ``g``, realizations ``r0`` to ``r1 - 1``.
        """
        out = []
        d = self.root / "batches"
        for p in d.iterdir() if d.exists() else ():
            m = _BATCH.match(p.name)
            if m:
                out.append((int(m[1]), int(m[2]), int(m[3]), p))
        return sorted(out)

    def done(self) -> np.ndarray:
        """Which realizations a committed batch holds.

        A realization held by two batch files is an error (it never happens through
        :meth:`commit`).

        Returns
        -------
        numpy.ndarray of bool, shape (grid_size, runs)
            True where a batch holds the realization.
        """
        count = np.zeros((self.grid_size, self.runs), dtype=np.int64)
        for g, r0, r1, p in self.batches():
            if not (0 <= g < self.grid_size and 0 <= r0 < r1 <= self.runs):
                raise InputError(f"{p}: outside the sweep's grid points or runs")
            count[g, r0:r1] += 1
        if (count > 1).any():
            g, r = np.argwhere(count > 1)[0]
            raise InputError(f"{self.root}: realization {r} of grid point {g} is in two batches")
        return count == 1

    def missing(self, batch: int | None = None) -> list[tuple[int, int, int]]:
        """The ranges not yet committed.

        Parameters
        ----------
        batch : int, optional
            Cut the ranges into pieces of at most ``batch`` realizations.

        Returns
        -------
        list of (int, int, int)
            ``(g, r0, r1)``: realizations ``r0`` to ``r1 - 1`` of grid point ``g``.
        """
        done = self.done()
        out = []
        for g in range(self.grid_size):
            todo = np.flatnonzero(~done[g])
            if todo.size == 0:
                continue
            cuts = np.flatnonzero(np.diff(todo) != 1) + 1
            for run in np.split(todo, cuts):
                lo, hi = int(run[0]), int(run[-1]) + 1
                step = hi - lo if batch is None else batch
                out.extend((g, a, min(a + step, hi)) for a in range(lo, hi, step))
        return out

    def commit(self, result: Any) -> Path:
        """Commit a batch: its series first (``--save-series``), its metrics last.

        Each file is written atomically in the store's :attr:`results_format`.

        Parameters
        ----------
        result : fomas.sweep.batch.BatchResult
            The batch's metrics (and series).

        Returns
        -------
        pathlib.Path
            The batch's metrics file, ``batches/g{g}-r{r0}-{r1}.nc``.

        Raises
        ------
        InputError
            The batch is already committed.
        """
        b = result.batch
        path = self.root / "batches" / f"{b.name}.nc"
        if path.exists():
            raise InputError(f"{path}: batch already committed")
        fmt = self.results_format
        if self.manifest.get("save_series"):
            for k, ds in enumerate(result.series):
                write_netcdf(ds, self.root / "series" / f"{b.name}-p{k}.nc", fmt)
        write_netcdf(result.metrics, path, fmt)
        return path

    @property
    def results_format(self) -> str:
        """The store's file format, ``"netcdf3"`` or ``"netcdf4"`` (``--format``)."""
        return str(self.manifest.get("results_format", "netcdf3"))

    def read_batches(self) -> Iterator[tuple[int, xr.Dataset]]:
        """Each committed batch's metrics, loaded.

        Yields
        ------
        (int, xarray.Dataset)
            The grid point and the batch's metrics (dims ``realization[, follower]``).
        """
        for g, r0, r1, p in self.batches():
            with xr.open_dataset(p, engine=netcdf_engine(p)) as ds:
                ds = ds.load()
            if ds.sizes.get("realization") != r1 - r0:
                raise InputError(f"{p}: holds {ds.sizes.get('realization')} realizations")
            yield g, ds

    def consolidate(self, grid_coords: dict[str, np.ndarray]) -> xr.Dataset:
        """Every committed batch in one dataset (see :func:`consolidate`).

        Parameters
        ----------
        grid_coords : dict of str to numpy.ndarray
            Each grid key's values, in the grid's order.

        Returns
        -------
        xarray.Dataset
            Dims (grid keys..., ``realization``[, ``follower``]).
        """
        return consolidate(self.read_batches(), self.grid_size, self.runs, grid_coords)

    def series_files(self) -> list[Path]:
        """The time-series files of the committed batches (``--save-series``), sorted.

        Returns
        -------
        list of pathlib.Path
            ``series/g{g}-r{r0}-{r1}-p{k}.nc`` files.
        """
        d = self.root / "series"
        return sorted(d.glob("g*.nc")) if d.exists() else []


def _fill(dtype: np.dtype) -> Any:
    if dtype.kind == "b":
        return False
    if dtype.kind in "iu":
        return -1
    return np.nan


def consolidate(
    batches: Any, grid_size: int, runs: int, grid_coords: dict[str, np.ndarray]
) -> xr.Dataset:
    """Batches as one dataset with dims (grid keys..., realization[, follower]).

    Missing realizations are NaN (False for flags, -1 for counts) and ``done`` is False
    there; with a different number of followers per grid point, the absent followers
    are filled the same way. Integer counts come back as int64.

    Parameters
    ----------
    batches : iterable of (int, xarray.Dataset)
        ``(g, metrics)`` pairs, each with a ``realization`` coordinate.
    grid_size : int
        The number of grid points.
    runs : int
        Realizations per grid point.
    grid_coords : dict of str to numpy.ndarray
        Each grid key's values; their product must have ``grid_size`` points.

    Returns
    -------
    xarray.Dataset
        Every metric, plus ``done``.

    Raises
    ------
    InputError
        ``grid_coords`` does not give ``grid_size`` points.

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> b = xr.Dataset({"err": ("realization", [0.1, 0.2])}, coords={"realization": [1, 2]})
    >>> ds = consolidate([(0, b)], 1, 4, {})
    >>> ds["err"].values.tolist(), ds["done"].values.tolist()
    ([nan, 0.1, 0.2, nan], [False, True, True, False])
    """
    shape = tuple(len(v) for v in grid_coords.values())
    keys = tuple(grid_coords)
    if int(np.prod(shape)) != grid_size:
        raise InputError(f"the grid coordinates give {np.prod(shape)} points, not {grid_size}")
    arrays: dict[str, np.ndarray] = {}
    dims: dict[str, tuple[str, ...]] = {}
    done = np.zeros((grid_size, runs), dtype=bool)
    n_f = 0
    attrs: dict[str, Any] = {}
    for g, ds in batches:
        r = np.asarray(ds["realization"].values, dtype=np.int64)
        done[g, r] = True
        nf = ds.sizes.get("follower", 0)
        if nf > n_f:
            for name, arr in arrays.items():
                if "follower" in dims[name]:
                    pad = np.full((*arr.shape[:-1], nf - arr.shape[-1]), _fill(arr.dtype))
                    arrays[name] = np.concatenate([arr, pad.astype(arr.dtype)], axis=-1)
            n_f = nf
        for name, da in ds.data_vars.items():
            vals = np.asarray(da.transpose("realization", ...).values)
            if vals.dtype.kind in "iu":
                vals = vals.astype(np.int64)
            if name not in arrays:
                dims[name] = tuple(da.dims)
                extra = (n_f,) if "follower" in da.dims else ()
                arrays[name] = np.full((grid_size, runs, *extra), _fill(vals.dtype), vals.dtype)
            if "follower" in da.dims:
                arrays[name][g, r, : vals.shape[1]] = vals
            else:
                arrays[name][g, r] = vals
        attrs = {k: v for k, v in ds.attrs.items() if k in ("band", "hull_tol")}
    data = {}
    for name, arr in arrays.items():
        extra = ("follower",) if "follower" in dims[name] else ()
        data[name] = ((*keys, "realization", *extra), arr.reshape(*shape, runs, *arr.shape[2:]))
    data["done"] = ((*keys, "realization"), done.reshape(*shape, runs))
    coords: dict[str, Any] = dict(grid_coords)
    coords["realization"] = np.arange(runs)
    if n_f:
        coords["follower"] = np.arange(n_f)
    return xr.Dataset(data, coords=coords, attrs=attrs)
