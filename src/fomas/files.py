"""Where fomas writes: output directories it owns, atomic files, NetCDF that round-trips.

What fomas guarantees about files (the README's "What fomas guarantees" says the same):

- Nothing outside the output directory it was pointed at is written or removed. A run
  is staged in a hidden directory ``.fomas-XXXXXXXX`` beside ``--out`` (on the same
  filesystem, so that it can be renamed into place) and moved to ``--out`` only when
  complete; the staging directory is locked while in use, and one that a killed process
  left behind (unlocked, older than :data:`STALE_AFTER_S`) is removed by the next run
  in the same place.
- Every directory fomas writes carries a marker, :data:`MARKER`, listing every file and
  directory it wrote. ``--force`` replaces only such a directory, and only while it
  holds nothing else: a file a user added there, a directory without the marker, the
  current directory or one above it, the home directory or ``/`` are never removed.
- The output location is probed (created and written) before any work starts, so a
  location that cannot be written is refused before the run, not after it.
- Directories get the modes of the user's umask.

Examples
--------
>>> import tempfile, pathlib
>>> with tempfile.TemporaryDirectory() as d:
...     out = pathlib.Path(d) / "run"
...     with OutputDir(out, command="demo") as stage:
...         _ = (stage.path / "a.txt").write_text("1")
...         _ = stage.commit()
...     sorted(p.name for p in out.iterdir()), owned(out)
(['.fomas-output', 'a.txt'], ['a.txt'])
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fomas.errors import ConfigError, OutputError

__all__ = [
    "FORMATS",
    "MARKER",
    "STALE_AFTER_S",
    "OutputDir",
    "atomic_write",
    "check_format",
    "check_out",
    "check_target",
    "clean_stale",
    "nc3_plan",
    "netcdf_attrs",
    "netcdf_engine",
    "owned",
    "read_marker",
    "write_marker",
    "write_nc3_plan",
    "write_netcdf",
]

#: The file that marks a directory as written by fomas (JSON: command, files, complete).
MARKER = ".fomas-output"
#: The lock file inside a staging directory, held while the staging is in use.
STAGING_LOCK = ".fomas-staging"
#: Where a replaced output waits inside the staging directory until it is removed.
REPLACED = ".fomas-replaced"
#: A staging directory left unlocked for longer than this (seconds) is stale.
STALE_AFTER_S = 60.0
_STAGING = re.compile(r"^\.fomas-[A-Za-z0-9_]{8}$")
_INT32 = (-(2**31), 2**31 - 1)


# -- the umask -------------------------------------------------------------------------
def umask() -> int:
    """This process's umask (read, not changed, where Linux says it)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    old = os.umask(0o022)  # pragma: no cover - not Linux
    os.umask(old)  # pragma: no cover
    return old  # pragma: no cover


def _dir_mode(path: Path) -> None:
    """Give ``path`` (made by :func:`tempfile.mkdtemp`, mode 0700) the umask's mode."""
    os.chmod(path, 0o777 & ~umask())


# -- atomic files and NetCDF -----------------------------------------------------------
def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write(path: Path, write: Callable[[Path], Any], *, exclusive: bool = False) -> None:
    """Write ``path`` through ``write(tmp_path)``, flush it to disk, rename it into place.

    The file is either complete or absent, never half-written; on any failure the
    temporary file is removed and the exception propagates. The temporary file is
    ``.NAME.PID-RANDOM.tmp`` beside ``path`` (same directory, so the rename is atomic;
    its own name, so that processes writing the same file at once never take each
    other's); an existing ``path`` is replaced.

    Parameters
    ----------
    path : pathlib.Path or str
        The file to write.
    write : callable
        ``write(tmp_path)`` writes the whole content to ``tmp_path``
        (a :class:`pathlib.Path`); its return value is ignored.
    exclusive : bool, optional
        Create ``path`` only if it does not exist: when another process made it first
        (a file of the same content, such as a composed kernel module), it is kept as
        it is, its modification time too, and the temporary file is removed.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from fomas.files import atomic_write
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "notes.txt"
    ...     atomic_write(path, lambda tmp: tmp.write_text("done"))
    ...     print(path.read_text())
    ...     def broken(tmp):
    ...         tmp.write_text("half")
    ...         raise OSError("disk full")
    ...     try:
    ...         atomic_write(Path(d) / "other.txt", broken)
    ...     except OSError as exc:
    ...         print(exc)
    ...     print(sorted(p.name for p in Path(d).iterdir()))
    done
    disk full
    ['notes.txt']
    """
    import secrets

    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        if exclusive:
            try:
                os.link(tmp, path)
            except FileExistsError:
                pass
            except OSError:  # a file system without hard links: replaced instead
                os.replace(tmp, path)
            tmp.unlink(missing_ok=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


def netcdf_attrs(attrs: dict[str, Any]) -> dict[str, Any]:
    """``attrs`` as NetCDF-3 can hold them: integers beyond 32 bits as decimal strings.

    Seeds go up to ``2**63 - 1`` (what :class:`numpy.random.SeedSequence` is given
    here) but NetCDF-3 attributes hold 32-bit integers; such a value is written as its
    decimal text, so ``int(ds.attrs["seed"])`` gives it back exactly. Booleans become
    0/1.

    Parameters
    ----------
    attrs : dict
        Dataset attributes.

    Returns
    -------
    dict
        A new dict with the same keys; ``attrs`` is unchanged. Other values are kept
        as they are.

    Examples
    --------
    >>> from fomas.files import netcdf_attrs
    >>> netcdf_attrs({"seed": 2**40, "n": 3, "complete": True, "h": 0.001})
    {'seed': '1099511627776', 'n': 3, 'complete': 1, 'h': 0.001}
    """
    out = {}
    for k, v in attrs.items():
        if isinstance(v, bool | np.bool_):
            v = int(v)
        if isinstance(v, int | np.integer) and not _INT32[0] <= int(v) <= _INT32[1]:
            v = str(int(v))
        out[k] = v
    return out


#: The file formats fomas writes datasets in (``--format``).
FORMATS = ("netcdf3", "netcdf4")


def _h5netcdf() -> None:
    try:
        import h5netcdf  # noqa: F401
        import h5py  # noqa: F401
    except ImportError:
        raise ConfigError(
            "--format netcdf4 needs h5netcdf and h5py: `pip install 'fomas[netcdf4]'`"
        ) from None


def check_format(fmt: str) -> str:
    """``fmt`` checked against :data:`FORMATS` (and its library installed).

    Parameters
    ----------
    fmt : str
        ``"netcdf3"`` or ``"netcdf4"`` (the ``--format`` option).

    Returns
    -------
    str
        ``fmt`` itself.

    Raises
    ------
    ConfigError
        When ``fmt`` is not in :data:`FORMATS`, or is ``"netcdf4"`` and h5netcdf or
        h5py is not installed.

    Examples
    --------
    >>> from fomas.files import check_format
    >>> check_format("netcdf3")
    'netcdf3'
    >>> check_format("csv")
    Traceback (most recent call last):
        ...
    fomas.errors.ConfigError: --format must be one of netcdf3, netcdf4, got 'csv'
    """
    if fmt not in FORMATS:
        raise ConfigError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if fmt == "netcdf4":
        _h5netcdf()
    return fmt


def write_netcdf(ds: Any, path: Path, format: str = "netcdf3") -> None:
    """``ds`` as a NetCDF file, written atomically (see :func:`atomic_write`).

    Parameters
    ----------
    ds : xarray.Dataset
        The dataset (e.g. from :func:`fomas.results.to_dataset`); it is not changed.
    path : pathlib.Path or str
        The file to write (replaced if it exists).
    format : {"netcdf3", "netcdf4"}, optional
        ``"netcdf3"`` (the default, readable by every tool, scipy's engine):
        attributes go through :func:`netcdf_attrs`, on a shallow copy.
        ``"netcdf4"``: NetCDF-4/HDF5 through h5netcdf, every numeric variable
        gzip-compressed (level 4, byte-shuffled); booleans become 0/1 and 64-bit
        integer attributes are kept as they are. Any other value is written as
        ``"netcdf3"``; check it first with :func:`check_format`.

    Raises
    ------
    ConfigError
        For ``"netcdf4"`` when h5netcdf or h5py is not installed.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.files import netcdf_engine, write_netcdf
    >>> ds = xr.Dataset({"x": ("time", np.arange(3.0))}, attrs={"seed": 2**40})
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "run.nc"
    ...     write_netcdf(ds, path)
    ...     with xr.open_dataset(path, engine=netcdf_engine(path)) as back:
    ...         print(back["x"].values, int(back.attrs["seed"]))
    [0. 1. 2.] 1099511627776
    """
    ds = ds.copy(deep=False)
    if format == "netcdf4":
        _h5netcdf()
        ds.attrs = {k: int(v) if isinstance(v, bool | np.bool_) else v for k, v in ds.attrs.items()}
        enc = {
            name: {"compression": "gzip", "compression_opts": 4, "shuffle": True}
            for name, v in ds.variables.items()
            if v.ndim > 0 and v.dtype.kind in "fiub"
        }
        atomic_write(Path(path), lambda p: ds.to_netcdf(p, engine="h5netcdf", encoding=enc))
        return
    ds.attrs = netcdf_attrs(ds.attrs)
    atomic_write(Path(path), lambda p: ds.to_netcdf(p, engine="scipy"))


#: Names NetCDF-3 and xarray take as they are (anything else is left to xarray).
_NC3_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _nc3_attr(value: Any) -> Any:
    """An attribute's value as xarray's NetCDF-3 encoding gives it to scipy (a 1-d array
    or bytes), or None where this module does not encode it itself."""
    if isinstance(value, bytes):
        return value
    if isinstance(value, str):
        return value.encode("utf-8")
    if not isinstance(value, int | float | np.integer | np.floating | list | tuple | np.ndarray):
        return None
    arr = np.atleast_1d(np.asarray(value))
    if arr.ndim != 1 or arr.size == 0:
        return None
    return _nc3_array(arr)


def _nc3_array(arr: Any) -> Any:
    """``arr`` in NetCDF-3's types as xarray writes it (64-bit integers as 32-bit ones
    where they fit), or None (another type: left to xarray)."""
    if arr.dtype == np.float64 or arr.dtype == np.int32:
        return arr
    if arr.dtype == np.int64:
        small = arr.astype(np.int32)
        return small if np.array_equal(small, arr) else None
    return None


def nc3_plan(variables: Sequence[tuple], attrs: dict[str, Any]) -> tuple | None:
    """What :func:`write_netcdf` (``"netcdf3"``) writes for a dataset of these
    variables and attributes, prepared without xarray; None where a value needs an
    encoding done only by xarray (then write the dataset with :func:`write_netcdf`).

    The file is the one xarray writes through scipy, byte for byte: the attributes
    through :func:`netcdf_attrs`, then as xarray encodes them for NetCDF-3 (text as
    UTF-8, numbers as 1-d arrays, 64-bit integers as 32-bit ones); float variables with
    a NaN ``_FillValue`` after their own attributes; 64-bit integer variables as 32-bit
    ones; the dimensions in the order the variables first use them. Only float64 and
    (32- or 64-bit) integer arrays of one dimension or more are taken here.

    Parameters
    ----------
    variables : sequence of (name, dims, array, attrs)
        The dataset's variables, coordinates included, in the dataset's order.
    attrs : dict
        The dataset's attributes.

    Returns
    -------
    tuple or None
        The plan for :func:`write_nc3_plan`, or None.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.files import nc3_plan, write_nc3_plan, write_netcdf
    >>> t, x = np.arange(3.0), np.arange(6.0).reshape(3, 2)
    >>> variables = [("x", ("time", "state"), x, {}), ("time", ("time",), t, {"units": "s"})]
    >>> plan = nc3_plan(variables, {"seed": 2**40, "q": 0.85})
    >>> ds = xr.Dataset({"x": (("time", "state"), x)}, coords={"time": ("time", t, {"units": "s"})},
    ...                 attrs={"seed": 2**40, "q": 0.85})
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_nc3_plan(plan, Path(d) / "a.nc")
    ...     write_netcdf(ds, Path(d) / "b.nc")
    ...     (Path(d) / "a.nc").read_bytes() == (Path(d) / "b.nc").read_bytes()
    True
    >>> nc3_plan([("flags", ("time",), np.array([True, False, True]), {})], {}) is None
    True
    """
    ok = _NC3_NAME.fullmatch
    enc_attrs = {}
    for k, v in netcdf_attrs(attrs).items():
        e = _nc3_attr(v)
        if not (isinstance(k, str) and ok(k)) or e is None:
            return None
        enc_attrs[k] = e
    dims: dict[str, int] = {}
    out = []
    for name, vdims, arr, vattrs in variables:
        arr = np.asarray(arr)
        data = _nc3_array(arr) if arr.ndim >= 1 else None
        if data is None or not (isinstance(name, str) and ok(name)):
            return None
        if len(vdims) != arr.ndim or not all(isinstance(d, str) and ok(d) for d in vdims):
            return None
        for d, n in zip(vdims, arr.shape, strict=True):
            if dims.setdefault(d, n) != n:
                return None
        va = {}
        for k, v in vattrs.items():
            e = _nc3_attr(v)
            if not (isinstance(k, str) and ok(k)) or k == "_FillValue" or e is None:
                return None
            va[k] = e
        if data.dtype == np.float64:
            va["_FillValue"] = np.atleast_1d(np.float64(np.nan))
        out.append((name, tuple(vdims), data, va))
    if any(n == 0 for n in dims.values()):
        return None  # (a zero length is NetCDF-3's unlimited dimension: left to xarray)
    return enc_attrs, dims, out


def write_nc3_plan(plan: tuple, path: Path) -> None:
    """Write :func:`nc3_plan`'s ``plan`` as a NetCDF-3 (64-bit offset) file, atomically
    (see :func:`atomic_write`): the file :func:`write_netcdf` writes for its dataset.

    Parameters
    ----------
    plan : tuple
        From :func:`nc3_plan`.
    path : pathlib.Path or str
        The file to write (replaced if it exists).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from scipy.io import netcdf_file
    >>> from fomas.files import nc3_plan, write_nc3_plan
    >>> plan = nc3_plan([("x", ("time",), np.arange(3.0), {})], {"seed": 7})
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_nc3_plan(plan, Path(d) / "run.nc")
    ...     f = netcdf_file(Path(d) / "run.nc", mmap=False)
    ...     print(f.variables["x"][:].tolist(), int(f.seed))
    ...     f.close()
    [0.0, 1.0, 2.0] 7
    """
    from scipy.io import netcdf_file

    attrs, dims, variables = plan

    def write(p: Path) -> None:
        f = netcdf_file(str(p), mode="w", mmap=None, version=2)
        try:
            for k, v in attrs.items():
                setattr(f, k, v)
            for d, n in dims.items():
                f.createDimension(d, n)
            for name, vdims, data, va in variables:
                var = f.createVariable(name, data.dtype, vdims)
                for k, v in va.items():
                    setattr(var, k, v)
                var[...] = data
        finally:
            f.close()

    atomic_write(Path(path), write)


def netcdf_engine(path: Path) -> str:
    """The xarray engine that reads ``path``: scipy for NetCDF-3, h5netcdf for NetCDF-4.

    The two are told apart by the file's first bytes (the HDF5 signature).

    Parameters
    ----------
    path : pathlib.Path or str
        A NetCDF file written by :func:`write_netcdf`.

    Returns
    -------
    str
        ``"scipy"`` or ``"h5netcdf"``, for :func:`xarray.open_dataset`'s ``engine``.

    Raises
    ------
    ConfigError
        For a NetCDF-4 file when h5netcdf or h5py is not installed.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import xarray as xr
    >>> from fomas.files import netcdf_engine, write_netcdf
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "run.nc"
    ...     write_netcdf(xr.Dataset({"x": ("time", [1.0, 2.0])}), path, format="netcdf3")
    ...     print(netcdf_engine(path))
    scipy
    """
    with open(path, "rb") as fh:
        head = fh.read(8)
    if head.startswith(b"\x89HDF"):
        _h5netcdf()
        return "h5netcdf"
    return "scipy"


# -- the marker --------------------------------------------------------------------------
def _tree(root: Path) -> list[str]:
    """Every file and directory under ``root`` (relative, sorted), the marker excluded."""
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        rel = Path(dirpath).relative_to(root)
        for name in (*dirnames, *filenames):
            p = (rel / name).as_posix()
            if p not in (MARKER, STAGING_LOCK, REPLACED) and not p.startswith(REPLACED + "/"):
                out.append(p)
    return sorted(out)


def write_marker(
    root: Path,
    command: str,
    *,
    complete: bool = True,
    keep: Callable[[str], bool] | None = None,
    **extra: Any,
) -> None:
    """Mark ``root`` as written by fomas: :data:`MARKER` lists everything now in it.

    The marker is a JSON file (written atomically) with the fomas version, the
    command, whether the output is complete, the ``extra`` keys and ``files``: every
    file and directory under ``root`` (relative, sorted, the marker itself excluded),
    or only those ``keep`` accepts where ``root`` may hold files fomas did not write (a
    sweep's store is written in place, not staged).

    Parameters
    ----------
    root : pathlib.Path
        The directory fomas wrote.
    command : str
        The command that wrote it (e.g. ``"run"``).
    complete : bool, optional
        False when some of the output is missing (see :meth:`OutputDir.write_all`).
    keep : callable, optional
        ``keep(relative_path)``: whether an entry is fomas's own (default: all are).
    **extra
        More JSON-serializable keys of the marker (e.g. ``missing``).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from fomas.files import read_marker, write_marker
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "run.nc").write_text("")
    ...     write_marker(Path(d), "run", seed=3)
    ...     doc = read_marker(d)
    >>> doc["command"], doc["complete"], doc["seed"], doc["files"]
    ('run', True, 3, ['run.nc'])
    """
    from fomas import __version__

    doc = {
        "fomas": __version__,
        "command": command,
        "complete": bool(complete),
        **extra,
        "files": [p for p in _tree(root) if keep is None or keep(p)],
    }
    atomic_write(root / MARKER, lambda p: p.write_text(json.dumps(doc, indent=1) + "\n"))


def read_marker(root: Path) -> dict[str, Any] | None:
    """The marker of ``root``, or None when it has none (or an unreadable one).

    Parameters
    ----------
    root : pathlib.Path or str
        A directory.

    Returns
    -------
    dict or None
        The marker's JSON content (see :func:`write_marker`); None when ``root`` has
        no :data:`MARKER` file, it cannot be read or parsed, or it is not an object
        with a ``files`` list.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from fomas.files import read_marker, write_marker
    >>> with tempfile.TemporaryDirectory() as d:
    ...     print(read_marker(d))
    ...     write_marker(Path(d), "sweep", complete=False)
    ...     doc = read_marker(d)
    ...     print(doc["command"], doc["complete"], doc["files"])
    None
    sweep False []
    """
    try:
        doc = json.loads((Path(root) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("files"), list):
        return None
    return doc


def adopt(root: Path, paths: Iterable[Path]) -> None:
    """Add ``paths`` (written by fomas under ``root``) to ``root``'s marker, if it has one."""
    doc = read_marker(root)
    if doc is None:
        return
    doc["files"] = sorted(set(doc["files"]) | entries(root, paths))
    atomic_write(Path(root) / MARKER, lambda p: p.write_text(json.dumps(doc, indent=1) + "\n"))


def entries(root: Path, paths: Iterable[Path]) -> set[str]:
    """The marker entries of ``paths`` under ``root``: each path and its parent folders.

    Parameters
    ----------
    root : pathlib.Path
        A directory.
    paths : iterable of pathlib.Path
        Paths under ``root`` (others are left out).

    Returns
    -------
    set of str
        ``/``-separated paths relative to ``root``.

    Examples
    --------
    >>> sorted(entries(Path("/out"), [Path("/out/figures/a.png"), Path("/elsewhere")]))
    ['figures', 'figures/a.png']
    """
    root = Path(root).resolve()
    out: set[str] = set()
    for p in paths:
        try:
            parts = Path(p).resolve().relative_to(root).parts
        except ValueError:
            continue
        out.update("/".join(parts[: k + 1]) for k in range(len(parts)))
    return out


def owned(root: Path) -> list[str] | None:
    """What fomas wrote in ``root`` (relative paths), or None if ``root`` has no marker.

    Parameters
    ----------
    root : pathlib.Path or str
        A directory.

    Returns
    -------
    list of str or None
        The marker's ``files``: every file and directory fomas wrote there, relative
        to ``root`` (``/``-separated); None when ``root`` has no readable marker (see
        :func:`read_marker`).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from fomas.files import owned, write_marker
    >>> with tempfile.TemporaryDirectory() as d:
    ...     root = Path(d)
    ...     (root / "figures").mkdir()
    ...     _ = (root / "figures" / "x.png").write_text("")
    ...     print(owned(root))
    ...     write_marker(root, "plot")
    ...     _ = (root / "added-later.txt").write_text("")
    ...     print(owned(root))
    None
    ['figures', 'figures/x.png']
    """
    doc = read_marker(root)
    return None if doc is None else [str(p) for p in doc["files"]]


def foreign(root: Path, allowed: Callable[[str], bool] | None = None) -> list[str]:
    """Entries of ``root`` fomas did not write: not in its marker (nor ``allowed``)."""
    have = owned(root)
    listed = set(have or ())
    return [p for p in _tree(root) if p not in listed and not (allowed is not None and allowed(p))]


# -- where --out may be ------------------------------------------------------------------
def _describe(path: Path) -> str:
    if path.is_symlink():
        target = os.readlink(path)
        return (
            f"a symbolic link (to {target}{', which does not exist' if not path.exists() else ''})"
        )
    if path.exists() and not path.is_dir():
        return "a file, not a directory"
    return "not a directory"


def check_target(
    out: Path | str,
    *,
    force: bool = False,
    flag: str = "--out",
    refuse: Callable[[Path], str | None] | None = None,
) -> Path:
    """What :class:`OutputDir` refuses about ``out`` before it stages anything: a command
    calls it first, so that a bad ``--out`` is named before any work (or warning).

    :func:`check_out`, then, for a directory that exists: ``refuse(out)`` (a reason, or
    None), and, when it is not empty, ``force`` and fomas's marker with nothing foreign
    in it. Nothing is created or changed.

    Parameters
    ----------
    out : pathlib.Path or str
        The output directory asked for.
    force : bool, optional
        Whether a non-empty ``out`` that fomas wrote may be replaced.
    flag : str, optional
        The option named in the error message.
    refuse : callable, optional
        ``refuse(path)``: why this command must not replace the existing directory
        ``path`` (None: it may).

    Returns
    -------
    pathlib.Path
        ``out``, resolved.

    Raises
    ------
    ConfigError
        When ``out`` is refused; the message says why.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from fomas.files import check_target
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "mine.txt").write_text("my notes")
    ...     check_target(d, force=True)
    Traceback (most recent call last):
        ...
    fomas.errors.ConfigError: --out ... was not written by fomas ...
    """
    out = Path(out)
    real = check_out(out, flag=flag)
    if real.exists():
        why = refuse(real) if refuse is not None else None
        if why:
            raise ConfigError(f"{flag} {out} {why}")
        if any(real.iterdir()):
            if not force:
                raise ConfigError(
                    f"{flag} {out} exists and is not empty (use --force to replace "
                    "an output fomas wrote)"
                )
            _check_replaceable(real, out, flag)
    return real


def _check_replaceable(real: Path, out: Path, flag: str) -> None:
    """Refuse replacing ``real`` unless fomas wrote it and nothing foreign is in it."""
    if owned(real) is None:
        raise ConfigError(
            f"{flag} {out} was not written by fomas (no {MARKER} marker in it); "
            "--force replaces only fomas's own output: remove it yourself or choose "
            "another --out"
        )
    extra = foreign(real)
    if extra:
        shown = ", ".join(extra[:5]) + (f" and {len(extra) - 5} more" if len(extra) > 5 else "")
        raise ConfigError(
            f"{flag} {out} holds files fomas did not write ({shown}); --force "
            "replaces only fomas's own output: move them away or choose another --out"
        )


def check_out(out: Path, *, flag: str = "--out") -> Path:
    """Refuse an output location fomas must never replace; return it, resolved.

    Refused: the current directory or one above it, the home directory or one above
    it, a filesystem root, a mount point, a symbolic link (dangling or not), a path
    under a file, and anything that is not a directory. A path that does not exist yet
    is accepted (nothing is created here).

    Parameters
    ----------
    out : pathlib.Path or str
        The output directory asked for.
    flag : str, optional
        The option named in the error message.

    Returns
    -------
    pathlib.Path
        ``out``, resolved (absolute, symbolic links of its parents followed).

    Raises
    ------
    ConfigError
        When ``out`` is refused; the message says why.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from fomas.files import check_out
    >>> with tempfile.TemporaryDirectory() as d:
    ...     out = Path(d) / "results" / "run"
    ...     print(check_out(out) == out.resolve())
    True
    >>> check_out(".")
    Traceback (most recent call last):
        ...
    fomas.errors.ConfigError: --out . is the current directory or one above it; ...
    """
    out = Path(out)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ConfigError(f"{flag} {out} is {_describe(out)}; give a directory path")
    try:
        real = out.resolve()
    except (OSError, RuntimeError) as exc:
        raise ConfigError(f"{flag} {out}: cannot be resolved ({exc})") from None
    cwd, home = Path.cwd().resolve(), Path.home().resolve()
    if real == cwd or real in cwd.parents:
        raise ConfigError(
            f"{flag} {out} is the current directory or one above it; fomas writes its output "
            "into a directory of its own: give a new directory, e.g. --out results/NAME"
        )
    if real == home or real in home.parents or real == Path(real.anchor):
        raise ConfigError(
            f"{flag} {out} is the home directory, one above it, or /; give a new directory "
            "for fomas's output"
        )
    for parent in real.parents:  # the nearest existing parent must be a directory
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{flag} {out}: {parent} is a file, not a directory")
            break
    if real.is_dir() and os.path.ismount(real):
        raise ConfigError(
            f"{flag} {out} is a mount point; give a directory inside it for fomas's output"
        )
    return real


def clean_stale(parent: Path, older_than: float = STALE_AFTER_S) -> list[Path]:
    """Remove the staging directories a killed fomas left in ``parent``; return them.

    Only a directory named ``.fomas-XXXXXXXX`` that holds fomas's staging lock file,
    whose lock no process holds and that was last touched more than ``older_than``
    seconds ago is removed; or one with that name that is empty and as old (a fomas
    killed between making it and locking it). Nothing else in ``parent`` is touched, and
    a ``parent`` that cannot be listed removes nothing.

    Parameters
    ----------
    parent : pathlib.Path or str
        The directory to clean (the parent of an ``--out``).
    older_than : float, optional
        The age (s) of the lock file's last modification beyond which an unlocked
        staging directory is stale; :data:`STALE_AFTER_S` by default.

    Returns
    -------
    list of pathlib.Path
        The staging directories removed.

    Examples
    --------
    A staging directory whose lock file was last touched in 1970:

    >>> import os, tempfile
    >>> from pathlib import Path
    >>> from fomas.files import clean_stale
    >>> with tempfile.TemporaryDirectory() as d:
    ...     stale = Path(d) / ".fomas-abcd1234"
    ...     stale.mkdir()
    ...     (stale / ".fomas-staging").touch()
    ...     os.utime(stale / ".fomas-staging", (0, 0))
    ...     (Path(d) / "results").mkdir()
    ...     print([p.name for p in clean_stale(d)], [p.name for p in Path(d).iterdir()])
    ['.fomas-abcd1234'] ['results']
    """
    import fcntl

    removed = []
    try:
        entries = list(Path(parent).iterdir())
    except OSError:
        return removed
    now = time.time()
    for d in entries:
        if not _STAGING.match(d.name) or d.is_symlink() or not d.is_dir():
            continue
        lock = d / STAGING_LOCK
        try:
            if not lock.exists():  # killed between making it and its lock: empty
                if now - d.stat().st_mtime >= older_than and not any(d.iterdir()):
                    d.rmdir()
                    removed.append(d)
                continue
            if now - lock.stat().st_mtime < older_than:
                continue
            fh = open(lock, "a")  # noqa: SIM115 - closed below
        except OSError:
            continue
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()  # in use by a running fomas
            continue
        try:
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
        finally:
            fh.close()
    return removed


def _os_reason(exc: OSError) -> str:
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "no space left on the device"
    if exc.errno == errno.EROFS:
        return "read-only filesystem"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return "permission denied"
    return exc.strerror or str(exc)


class OutputDir:
    """The output directory of one command, staged beside it and moved into place.

    ``OutputDir(out, command=..., force=...)`` checks ``out`` (:func:`check_out`; an
    existing non-empty ``out`` needs ``force`` and must hold only what fomas wrote),
    removes stale staging directories (:func:`clean_stale`), creates the missing
    parents and the locked staging directory and writes a probe file there:
    everything that can fail about the location fails here, before any work. Then
    write into ``path`` (directly, or through :meth:`write_all`) and :meth:`commit`.
    Used as a context manager, an exception (an interrupt included) before the commit
    removes the staging directory and the parents it created, leaving ``out`` as it
    was.

    Parameters
    ----------
    out : pathlib.Path or str
        The output directory.
    command : str
        The command writing it, recorded in the marker (:func:`write_marker`).
    force : bool, optional
        Replace an existing non-empty ``out``; only one with fomas's marker that
        holds nothing but what its marker lists is replaced.
    need_bytes : int, optional
        Refuse before any work when the filesystem has fewer free bytes.
    flag : str, optional
        The option named in the error messages.
    refuse : callable, optional
        A check ``refuse(out)`` of an existing ``out`` that returns an error message
        (e.g. ``"holds a sweep's store"``, shown after ``flag out``), or None to
        accept it.

    Attributes
    ----------
    out : pathlib.Path
        ``out`` as given.
    real : pathlib.Path
        ``out`` resolved (:func:`check_out`).
    path : pathlib.Path
        The staging directory, ``.fomas-XXXXXXXX`` beside ``out``: write here.
    committed : bool
        Whether :meth:`commit` has moved the staging directory to ``out``.

    Raises
    ------
    ConfigError
        When ``out`` is refused (:func:`check_out`, ``refuse``, non-empty without
        ``force``, not replaceable), cannot be written, or has too little free space.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from fomas.errors import ConfigError
    >>> from fomas.files import OutputDir, owned
    >>> with tempfile.TemporaryDirectory() as d:
    ...     out = Path(d) / "run"
    ...     with OutputDir(out, command="demo") as stage:
    ...         _ = (stage.path / "a.txt").write_text("1")
    ...         _ = stage.commit()
    ...     try:
    ...         OutputDir(out, command="demo")
    ...     except ConfigError as exc:
    ...         print("not empty:", "--force" in str(exc))
    ...     with OutputDir(out, command="demo", force=True) as stage:
    ...         _ = (stage.path / "b.txt").write_text("2")
    ...         _ = stage.commit()
    ...     print(owned(out))
    ...     _ = (out / "mine.txt").write_text("a user's file")
    ...     try:
    ...         OutputDir(out, command="demo", force=True)
    ...     except ConfigError as exc:
    ...         print("kept:", "did not write (mine.txt)" in str(exc))
    not empty: True
    ['b.txt']
    kept: True

    An exception before the commit leaves nothing behind:

    >>> with tempfile.TemporaryDirectory() as d:
    ...     try:
    ...         with OutputDir(Path(d) / "new" / "run", command="demo") as stage:
    ...             _ = (stage.path / "a.txt").write_text("1")
    ...             raise KeyboardInterrupt
    ...     except KeyboardInterrupt:
    ...         pass
    ...     print(list(Path(d).iterdir()))
    []
    """

    def __init__(
        self,
        out: Path | str,
        *,
        command: str,
        force: bool = False,
        need_bytes: int = 0,
        flag: str = "--out",
        refuse: Callable[[Path], str | None] | None = None,
    ) -> None:
        import fcntl

        self.out = Path(out)
        self.command, self.flag = command, flag
        self.real = check_target(self.out, force=force, flag=flag, refuse=refuse)
        self._lock: Any = None
        self._made: list[Path] = []
        self._before_discard: list[Callable[[], Any]] = []
        self.committed = False
        parent = self.real.parent
        try:
            missing = [p for p in (parent, *parent.parents) if not p.exists()]
            for p in reversed(missing):
                p.mkdir()
                self._made.append(p)
            clean_stale(parent)
            self.path = Path(tempfile.mkdtemp(prefix=".fomas-", dir=parent))
            self._made.append(self.path)
            _dir_mode(self.path)
            self._lock = open(self.path / STAGING_LOCK, "w")  # noqa: SIM115 - held until commit
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            probe = self.path / ".fomas-probe"
            with open(probe, "wb") as fh:
                fh.write(b"fomas")
                fh.flush()
                os.fsync(fh.fileno())
            probe.unlink()
            free = shutil.disk_usage(self.path).free
        except OSError as exc:
            self.discard()
            raise ConfigError(
                f"{flag} {self.out}: cannot write there "
                f"({_os_reason(exc)}: {exc.filename or parent})"
            ) from None
        if need_bytes > free:
            self.discard()
            raise ConfigError(
                f"{flag} {self.out}: the output needs about {size_text(need_bytes)} but only "
                f"{size_text(free)} is free on that filesystem; free space, choose another --out, "
                "or shrink the output (simulation.save_every, simulation.t_end)"
            )

    # -- context ---------------------------------------------------------------------
    def __enter__(self) -> OutputDir:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.committed:
            self.discard()

    # -- writing -----------------------------------------------------------------------
    def write_all(
        self, steps: Sequence[tuple[str, Callable[[Path], Any]]], *, required: int
    ) -> None:
        """Run ``steps`` (``(name, write(path))``, ``path = self.path / name``), then commit.

        On an :class:`OSError` in a step, that step's partial output is removed. If the
        first ``required`` steps completed, the complete ones are committed (marked
        incomplete, with the ``missing`` names in the marker) and
        :class:`~fomas.errors.OutputError` says what is missing; otherwise ``out`` is
        left as it was and the error says nothing was written.

        Parameters
        ----------
        steps : sequence of (str, callable)
            ``(name, write)`` pairs, run in order; ``write(path)`` writes the file or
            directory ``path = self.path / name``.
        required : int
            How many of the first steps must succeed for the rest to be kept.

        Raises
        ------
        OutputError
            When a step raises :class:`OSError`.

        Examples
        --------
        >>> import errno, tempfile
        >>> from pathlib import Path
        >>> from fomas.errors import OutputError
        >>> from fomas.files import OutputDir, read_marker
        >>> def full(path):
        ...     raise OSError(errno.ENOSPC, "No space left on device")
        >>> a = ("a.txt", lambda p: p.write_text("1"))
        >>> with tempfile.TemporaryDirectory() as d:
        ...     out = Path(d) / "run"
        ...     try:
        ...         OutputDir(out, command="demo").write_all([a, ("b.txt", full)], required=1)
        ...     except OutputError as exc:
        ...         print("no space left" in str(exc))
        ...     doc = read_marker(out)
        True
        >>> doc["files"], doc["complete"], doc["missing"]
        (['a.txt'], False, ['b.txt'])
        """
        done: list[str] = []
        for k, (name, write) in enumerate(steps):
            target = self.path / name
            try:
                write(target)
            except OSError as exc:
                if target.is_dir() and not target.is_symlink():
                    shutil.rmtree(target, ignore_errors=True)
                else:
                    with contextlib.suppress(OSError):
                        target.unlink()
                where = f"{self.out / name}"
                missing = [n for n, _ in steps[k:]]
                if k >= required:
                    try:
                        self.commit(complete=False, missing=missing)
                    except OSError as exc2:
                        self.discard()
                        raise OutputError(
                            f"could not write {where} ({_os_reason(exc)}) nor keep the rest "
                            f"({_os_reason(exc2)}); nothing was written and {self.out} is as it was"
                        ) from None
                    raise OutputError(
                        f"could not write {where} ({_os_reason(exc)}); kept in {self.out}: "
                        f"{', '.join(done)} (complete); missing: {', '.join(missing)}"
                    ) from None
                self.discard()
                raise OutputError(
                    f"could not write {where} ({_os_reason(exc)}); nothing was written and "
                    f"{self.out} is as it was (the computed results are lost: free space or "
                    "choose another --out, and run again)"
                ) from None
            done.append(name)
        self.commit()

    def commit(self, *, complete: bool = True, **extra: Any) -> Path:
        """Mark the staging directory and move it to ``out`` (replacing a forced one).

        The marker (:func:`write_marker`) lists everything in the staging directory;
        an existing ``out`` is checked again (nothing added by a user meanwhile),
        moved aside and removed once the staging directory is in its place.

        Parameters
        ----------
        complete : bool, optional
            False marks the output as incomplete.
        **extra
            More keys of the marker.

        Returns
        -------
        pathlib.Path
            ``out`` as given.

        Raises
        ------
        ConfigError
            When an existing ``out`` now holds files fomas did not write.
        """
        write_marker(self.path, self.command, complete=complete, **extra)
        if self.real.exists():
            if any(self.real.iterdir()):
                _check_replaceable(self.real, self.out, self.flag)  # nothing added meanwhile
            os.rename(self.real, self.path / REPLACED)
        (self.path / STAGING_LOCK).unlink()
        os.rename(self.path, self.real)
        self.committed = True
        self._release()
        self._made.clear()
        shutil.rmtree(self.real / REPLACED, ignore_errors=True)
        _fsync_dir(self.real.parent)
        return self.out

    def on_discard(self, stop: Callable[[], Any]) -> None:
        """Call ``stop()`` before the staging directory is removed (:meth:`discard`).

        Parameters
        ----------
        stop : callable
            Ends a process that may still write into the staging directory, and waits
            for it (the directory is removed even if ``stop`` raises).
        """
        self._before_discard.append(stop)

    def discard(self) -> None:
        """Remove the staging directory and the parents this created (if still empty)."""
        try:
            while self._before_discard:
                self._before_discard.pop()()
        finally:
            self._release()
            for p in reversed(self._made):
                if p == getattr(self, "path", None):
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    with contextlib.suppress(OSError):
                        p.rmdir()
            self._made.clear()

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def size_text(n: float) -> str:
    """``n`` bytes as ``12.3 MiB``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(n) < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"  # pragma: no cover
