"""The ``fomas`` command: ``run``, ``compare``, ``plot``, ``list``, ``show``, ``validate``
(and ``sweep``, from :mod:`fomas.sweep.cli`).

A thin layer over :mod:`fomas.scenario`, :mod:`fomas.sim` and :mod:`fomas.analysis`.
Output goes to a temporary directory that is moved into place at the end, so an
interrupted run never leaves a complete-looking result.
"""

from __future__ import annotations

import argparse
import json
import re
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
    from fomas.errors import ConfigError

    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a directory")
    if out.is_dir() and (out / "sweep.json").exists():
        raise ConfigError(
            f"--out {out} holds a sweep's store; give another --out (not even --force "
            "replaces a store from here: use fomas sweep --force)"
        )
    if out.exists() and any(out.iterdir()) and not force:
        raise ConfigError(f"--out {out} exists and is not empty (use --force to replace it)")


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


def _scenario(args):
    from fomas.scenario import load

    sc = load(args.scenario)
    sets = list(args.set or [])
    if args.seed is not None:
        sets.append(f"simulation.seed={args.seed}")
    return sc.with_overrides(sets) if sets else sc


def _simulate(sc, seeds, progress, extra_attrs=None):
    """Run one scenario: (its dataset, its summary, the SimResult)."""
    from fomas.analysis import summary
    from fomas.sim import simulate
    from fomas.sim.dataset import to_dataset

    sim = sc.data["simulation"]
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
            progress=progress,
        )
    _print_warnings(caught)
    attrs = {
        "scenario": sc.text,
        "scenario_name": sc.name,
        "kind": sc.kind,
        "seed": int(sim["seed"]),
        "save_every": int(sim["save_every"]),
        "overrides": json.dumps(sc.overrides),
        **(extra_attrs or {}),
    }
    ds = to_dataset(res, sw, attrs)
    return ds, summary(ds), res


def _write_atomically(out: Path, write) -> None:
    """``write(tmp_dir)``, then move ``tmp_dir`` to ``out`` (never a half-written ``out``)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".fomas-", dir=out.parent))
    try:
        write(tmp)
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _json(obj) -> str:
    return json.dumps(obj, indent=2, allow_nan=False)


def cmd_run(args) -> int:
    from fomas.analysis import format_table, make_figures

    sc = _scenario(args)
    sim = sc.data["simulation"]
    out = Path(args.out or f"results/{sc.name}")
    _prepare_out(out, args.force)
    seeds = _run_seeds(int(sim["seed"]), args.realization, args.grid_point)
    extra = {"realization": args.realization}
    if args.grid_point is not None:
        extra["grid_point"] = args.grid_point
    ds, summ, res = _simulate(sc, seeds, _progress(args.quiet), extra)
    if not args.quiet:
        print(format_table(summ))
        print(f"wall time {res.wall_time:.2f} s for {res.n_steps} steps")

    def write(tmp: Path) -> None:
        ds.to_netcdf(tmp / "results.nc", engine="scipy")
        (tmp / "summary.json").write_text(_json(summ))
        make_figures(ds, tmp / "figures")

    _write_atomically(out, write)
    if not args.quiet:
        print(f"wrote {out}/results.nc, {out}/summary.json, {out}/figures/")
    if res.status != "ok":
        print(f"fomas: run diverged: {res.message}", file=sys.stderr)
        return 3
    return 0


def _slug(name: str) -> str:
    return re.sub(r"[^0-9A-Za-z]+", "-", name).strip("-")


def cmd_compare(args) -> int:
    from fomas.analysis import compare_table, to_csv, to_latex, to_markdown
    from fomas.analysis.figures import compare_errors
    from fomas.scenario.baselines import baseline_overrides, table1_claims

    sc = _scenario(args)
    sim = sc.data["simulation"]
    out = Path(args.out or f"results/{sc.name}-compare")
    _prepare_out(out, args.force)
    rows = baseline_overrides(sc)
    variants = {name: sc.with_overrides(sets) for name, sets in rows.items()}  # all checked
    seeds = _run_seeds(int(sim["seed"]), 0, None)
    results, summaries = {}, {}
    for k, (name, var) in enumerate(variants.items()):
        if not args.quiet:
            print(f"[{k + 1}/{len(variants)}] {name}", file=sys.stderr)
        ds, summ, _ = _simulate(var, seeds, _progress(args.quiet), {"baseline": name})
        results[name], summaries[name] = ds, summ
    table = compare_table(summaries)
    claims = table1_claims(table, summaries)
    for row in table:
        row["status"] = summaries[row["controller"]]["status"]
    shown = [  # a diverged row says so in the printed tables
        {**r, "controller": r["controller"] + (" (diverged)" if r["status"] != "ok" else "")}
        for r in table
    ]
    md = to_markdown(shown)
    if not args.quiet:
        print(
            f"scenario {sc.name}, seed {sim['seed']}, q = {sim['q']:g}, t_end = {sim['t_end']:g} s"
        )
        print(md)
        for c in claims:
            mark = "holds" if c["holds"] else "FAILS"
            print(f"[{mark}] {c['claim']} ({c['source']}): {c['measured']}")

    def write(tmp: Path) -> None:
        to_csv(table, tmp / "compare.csv")
        (tmp / "compare.md").write_text(md + "\n")
        (tmp / "compare.tex").write_text(to_latex(shown) + "\n")
        doc = {
            "scenario": sc.name,
            "seed": int(sim["seed"]),
            "q": float(sim["q"]),
            "t_end": float(sim["t_end"]),
            "h": float(sim["h"]),
            "rows": [
                {**row, "overrides": rows[row["controller"]], "dir": _slug(row["controller"])}
                for row in table
            ],
            "claims": claims,
        }
        (tmp / "compare.json").write_text(_json(doc))
        for name, ds in results.items():
            d = tmp / _slug(name)
            d.mkdir()
            ds.to_netcdf(d / "results.nc", engine="scipy")
            (d / "summary.json").write_text(_json(summaries[name]))
        compare_errors(results, tmp / "figures")

    _write_atomically(out, write)
    if not args.quiet:
        print(f"wrote {out}/compare.csv, compare.md, compare.tex, compare.json, figures/")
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


def _scenario_arguments(p: argparse.ArgumentParser, default_out: str) -> None:
    p.add_argument("scenario", help="a shipped scenario name (fomas list) or a .toml file")
    p.add_argument("--out", help=f"output directory (default {default_out})")
    p.add_argument("--set", action="append", metavar="KEY.PATH=VALUE", help="override a key")
    p.add_argument("--seed", type=int, help="override simulation.seed")
    p.add_argument("--force", action="store_true", help="replace a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar or table")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="fomas",
        description="Fault-tolerant containment control of fractional-order swarms: run the "
        "paper's scenarios, compare the controllers, sweep parameters.",
    )
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser(
        "run", help="run a scenario: metrics table, results.nc, summary.json, figures"
    )
    _scenario_arguments(r, "results/NAME")
    r.add_argument(
        "--realization", type=int, default=0, help="which seeded realization to run (default 0)"
    )
    r.add_argument(
        "--grid-point",
        type=int,
        help="draw realization R as grid point G of a sweep does (seed keyed by (G, R))",
    )
    r.set_defaults(func=cmd_run)
    c = sub.add_parser(
        "compare", help="table 1: every baseline and the proposed scheme on one scenario"
    )
    _scenario_arguments(c, "results/NAME-compare")
    c.set_defaults(func=cmd_compare)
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
    from fomas.sweep.cli import add_parser as add_sweep_parser

    add_sweep_parser(sub)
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
