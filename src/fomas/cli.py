"""The ``fomas`` command: ``run``, ``plot``, ``list``, ``show``, ``validate``.

A thin layer over :mod:`fomas.scenario`, :mod:`fomas.sim` and :mod:`fomas.analysis`.
Output goes to a temporary directory that is moved into place at the end, so an
interrupted run never leaves a complete-looking result.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

__all__ = ["main"]


def _progress(quiet: bool):
    if quiet:
        return None
    state = {"shown": False}

    def show(done: int, total: int) -> None:
        frac = done / max(total, 1)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r  [{bar:<30}] {100 * frac:5.1f} %  step {done}/{total}")
        state["shown"] = True
        if done >= total:
            sys.stderr.write("\n")

    return show


def _print_warnings(caught) -> None:
    for msg in dict.fromkeys(str(w.message) for w in caught):
        print(f"warning: {msg}", file=sys.stderr)


def _prepare_out(out: Path, force: bool) -> None:
    if out.exists() and any(out.iterdir()) and not force:
        raise SystemExit(f"fomas: --out {out} exists and is not empty (use --force to replace it)")


def _run_seeds(seed: int, realization: int, grid_point: int | None):
    """The seed of one realization: ``SeedSequence(seed, spawn_key=(g, r))`` in a sweep's
    grid point ``g`` (``--grid-point``), ``spawn_key=(r,)`` otherwise (as ``simulate``)."""
    from fomas.errors import ConfigError
    from fomas.sim import realization_seeds

    if realization < 0:
        raise ConfigError(f"--realization must be >= 0, got {realization}")
    if grid_point is not None and grid_point < 0:
        raise ConfigError(f"--grid-point must be >= 0, got {grid_point}")
    key = () if grid_point is None else (grid_point,)
    return realization_seeds(seed, 1, start=realization, key=key)


def cmd_run(args) -> int:
    from fomas.analysis import format_table, make_figures, summary
    from fomas.scenario import load
    from fomas.sim import simulate
    from fomas.sim.dataset import to_dataset

    sc = load(args.scenario)
    sets = list(args.set or [])
    if args.seed is not None:
        sets.append(f"simulation.seed={args.seed}")
    if sets:
        sc = sc.with_overrides(sets)
    sim = sc.data["simulation"]
    out = Path(args.out or f"results/{sc.name}")
    _prepare_out(out, args.force)
    seeds = _run_seeds(int(sim["seed"]), args.realization, args.grid_point)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sw = sc.swarm()
        res = simulate(
            sw,
            float(sim["t_end"]),
            float(sim["h"]),
            seeds=seeds,
            method=sim["method"],
            history=sim["history"],
            save_every=int(sim["save_every"]),
            progress=_progress(args.quiet),
        )
    _print_warnings(caught)
    attrs = {
        "scenario": sc.text,
        "scenario_name": sc.name,
        "seed": int(sim["seed"]),
        "save_every": int(sim["save_every"]),
        "overrides": json.dumps(sets),
    }
    ds = to_dataset(res, sw, attrs)
    summ = summary(ds)
    if not args.quiet:
        print(format_table(summ))
        print(f"wall time {res.wall_time:.2f} s for {res.n_steps} steps")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".fomas-", dir=out.parent))
    try:
        ds.to_netcdf(tmp / "results.nc", engine="scipy")
        (tmp / "summary.json").write_text(json.dumps(summ, indent=2, allow_nan=False))
        make_figures(ds, tmp / "figures")
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if not args.quiet:
        print(f"wrote {out}/results.nc, {out}/summary.json, {out}/figures/")
    if res.status != "ok":
        print(f"fomas: run diverged: {res.message}", file=sys.stderr)
        return 3
    return 0


def cmd_plot(args) -> int:
    import xarray as xr

    from fomas.analysis import make_figures

    path = Path(args.results)
    if not path.exists():
        raise SystemExit(f"fomas: {path}: no such file")
    with xr.open_dataset(path, engine="scipy") as ds:
        ds = ds.load()
    out = Path(args.out) if args.out else path.parent / "figures"
    for p in make_figures(ds, out):
        print(p)
    return 0


def cmd_list(args) -> int:
    from fomas.scenario import load, shipped

    for name in shipped():
        print(f"{name:16} {load(name).data['scenario'].get('description', '')}")
    return 0


def cmd_show(args) -> int:
    from fomas.scenario import load

    print(load(args.scenario).text, end="")
    return 0


def cmd_validate(args) -> int:
    from fomas.scenario import load

    sc = load(args.file)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc.swarm()
    _print_warnings(caught)
    print(f"{args.file}: ok ({sc.name})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="fomas", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser(
        "run", help="run a scenario: metrics table, results.nc, summary.json, figures"
    )
    r.add_argument("scenario", help="a shipped scenario name (fomas list) or a .toml file")
    r.add_argument("--out", help="output directory (default results/NAME)")
    r.add_argument("--set", action="append", metavar="KEY.PATH=VALUE", help="override a key")
    r.add_argument("--seed", type=int, help="override simulation.seed")
    r.add_argument(
        "--realization", type=int, default=0, help="which seeded realization to run (default 0)"
    )
    r.add_argument(
        "--grid-point",
        type=int,
        help="draw realization R as grid point G of a sweep does (seed keyed by (G, R))",
    )
    r.add_argument("--force", action="store_true", help="replace a non-empty --out")
    r.add_argument("--quiet", action="store_true", help="no progress bar or table")
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("plot", help="remake every figure from a results.nc")
    p.add_argument("results")
    p.add_argument("--out")
    p.set_defaults(func=cmd_plot)
    sub.add_parser("list", help="list the shipped scenarios").set_defaults(func=cmd_list)
    s = sub.add_parser("show", help="print a shipped scenario file")
    s.add_argument("scenario")
    s.set_defaults(func=cmd_show)
    v = sub.add_parser("validate", help="check a scenario file")
    v.add_argument("file")
    v.set_defaults(func=cmd_validate)
    return ap


def main(argv: list[str] | None = None) -> int:
    from fomas.errors import FomasError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FomasError as exc:
        print(f"fomas: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
