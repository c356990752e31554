"""``fomas sweep``: the command over :func:`fomas.sweep.sweep`.

``fomas sweep NAME|FILE --runs R [--grid table.key=v1,v2,... ...] [--set table.key=value ...]
[--workers N | --scheduler ADDRESS] [--batch B] --out DIR [--save-series] [--force]
[--no-figures] [--report] [--format netcdf3|netcdf4] [--quiet]``

Re-running the same command after an interrupt resumes it: only the realizations that
no committed batch holds are computed.
"""

from __future__ import annotations

import argparse
import logging
import sys

__all__ = ["add_parser", "cmd_sweep"]

EPILOG = """\
grid points: g indexes the product of the --grid values in the order given, the last
key varying fastest; realization r of grid point g draws from
SeedSequence(simulation.seed, spawn_key=(g, r)), so it is the same as
`fomas run NAME --set ... --set KEY=VALUE ... --grid-point g --realization r`.
The store DIR holds sweep.json, batches/ (one file per committed batch), metrics.nc
(dims: grid keys, realization[, follower]), stats.nc, summary.csv, summary.md, figures/.
Exit status: 0 done, 2 refused before any work, 4 a file could not be written (the
committed batches are kept), 5 the Dask scheduler was lost mid-sweep, 130 interrupted;
after 4, 5 or 130 the same command resumes.
"""


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run ``fomas sweep`` with the parsed ``args`` (see :func:`add_parser`).

    Parameters
    ----------
    args : argparse.Namespace
        The options of ``fomas sweep``.

    Returns
    -------
    int
        0 when the sweep is complete; 130 when it was interrupted (committed batches
        are kept, the same command resumes).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from fomas.cli import build_parser
    >>> with tempfile.TemporaryDirectory() as d:
    ...     args = build_parser().parse_args(
    ...         ["sweep", "platoon", "--runs", "2", "--workers", "0", "--quiet",
    ...          "--no-figures", "--set", "simulation.t_end=0.04", "--out", f"{d}/s"])
    ...     cmd_sweep(args), (pathlib.Path(d) / "s" / "metrics.nc").exists()
    (0, True)
    """
    from fomas.sweep import sweep
    from fomas.sweep.interrupts import Interrupted
    from fomas.sweep.runner import dask_loggers, security
    from fomas.sweep.stats import format_summary

    quiet = args.quiet
    for lg in dask_loggers():
        # this command reports what happens in the cluster in its own words; Dask's log
        # lines (a client reconnecting as it closes, ...) would only repeat it
        lg.setLevel(logging.CRITICAL)
    sec = security(args.tls_ca_file, args.tls_cert, args.tls_key)
    if sec is not None and args.scheduler is None:
        from fomas.errors import InputError

        raise InputError("--tls-ca-file, --tls-cert and --tls-key are for --scheduler tls://...")
    from pathlib import Path

    args.interrupt_note = (
        f"committed batches are kept in {args.out}: run the same command again to compute "
        "only what is missing"
        if (Path(args.out) / "sweep.json").exists()
        else f"nothing was written to {args.out}"
    )
    try:
        res = sweep(
            args.scenario,
            args.runs,
            args.out,
            grid=args.grid or [],
            sets=args.set or [],
            workers=args.workers,
            scheduler=args.scheduler,
            batch=args.batch,
            save_series=args.save_series,
            force=args.force,
            figures=not args.no_figures,
            progress=not quiet,
            security=sec,
            results_format=args.format,
        )
    except Interrupted as exc:
        print(f"\nfomas: interrupted; {exc}", file=sys.stderr)
        return 130
    args.interrupt_note = f"the sweep is complete in {args.out}"
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if not quiet:
        print(format_summary(res.stats, res.metrics.sizes["realization"]))
        how = "in this process" if res.workers == 0 else f"on {res.workers} workers"
        if res.computed:
            print(
                f"computed {res.computed} of {res.total} realizations in {res.batches} batches "
                f"of <= {res.batch_size} {how} ({res.wall_time:.1f} s)"
            )
        else:
            print(f"all {res.total} realizations were already in the store")
        n_div = int(res.metrics["diverged"].sum()) if "diverged" in res.metrics else 0
        if n_div:
            print(f"note: {n_div} realizations diverged (see `diverged` in metrics.nc)")
        print(
            f"wrote {args.out}/metrics.nc, stats.nc, summary.csv, summary.md"
            + ("" if args.no_figures else ", figures/")
        )
    if args.report:
        from fomas.report import write_report

        path = write_report(args.out)
        if not quiet:
            print(f"wrote {path}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``fomas sweep`` on the ``fomas`` command's subparsers.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.

    Returns
    -------
    argparse.ArgumentParser
        The ``sweep`` subcommand's parser.

    Examples
    --------
    >>> import argparse
    >>> ap = argparse.ArgumentParser(prog="fomas")
    >>> p = add_parser(ap.add_subparsers())
    >>> p.prog, p.parse_args(["example2", "--runs", "3", "--out", "s"]).runs
    ('fomas sweep', 3)
    """
    p = subparsers.add_parser(
        "sweep",
        help="seeded realizations over a parameter grid, on Dask; resumable store",
        description=(
            "Run R seeded realizations at every grid point, in batches on Dask distributed "
            "(an embedded local cluster by default); every metric of summary.json per "
            "realization, statistics table and figures. Re-run the same command to resume."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", help="a shipped scenario name (fomas list) or a .toml file")
    p.add_argument("--runs", type=int, required=True, help="realizations per grid point")
    p.add_argument(
        "--grid",
        action="append",
        metavar="KEY.PATH=V1,V2,...",
        help="sweep a key over values (TOML syntax, as --set); repeat for a product grid",
    )
    p.add_argument(
        "--set", action="append", metavar="KEY.PATH=VALUE", help="override a key everywhere"
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        help="worker processes of the embedded local cluster (default: the number of cores; "
        "0: run in this process without Dask)",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="use the Dask scheduler at ADDRESS instead (tcp://host:port, or tls://host:port "
        "with --tls-ca-file, --tls-cert, --tls-key)",
    )
    p.add_argument("--tls-ca-file", metavar="PEM", help="CA certificate of a tls:// scheduler")
    p.add_argument("--tls-cert", metavar="PEM", help="this client's certificate (tls://)")
    p.add_argument("--tls-key", metavar="PEM", help="this client's private key (tls://)")
    p.add_argument(
        "--batch",
        type=int,
        help="realizations per batch (default: at most 20 and about 2 GiB, and two batches "
        "per worker at least)",
    )
    p.add_argument("--out", required=True, help="the store's directory (resumed if it exists)")
    p.add_argument("--save-series", action="store_true", help="also store every full time series")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the store at --out (only a store fomas wrote, holding nothing else)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument(
        "--format",
        choices=("netcdf3", "netcdf4"),
        default=None,
        help="the store's files as NetCDF-3 (any tool reads them) or NetCDF-4/HDF5, compressed, "
        "64-bit attributes kept (needs fomas[netcdf4]); default: the store's own when it is "
        "resumed, NetCDF-3 for a new one",
    )
    p.add_argument(
        "--report", action="store_true",
        help="also write DIR/report.html: the statistics and each metric's distribution, "
        "interactive and self-contained (fomas report)",
    )  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress bar or table")
    p.set_defaults(func=cmd_sweep)
    return p
