"""The ``fomas`` command: ``run``, ``compare``, ``bound``, ``plot``, ``list``, ``show``,
``validate`` (and ``sweep``, from :mod:`fomas.sweep.cli`).

A thin layer over :mod:`fomas.scenario`, :mod:`fomas.sim` and :mod:`fomas.analysis`.
Output goes to a temporary directory that is moved into place at the end, so an
interrupted run never leaves a complete-looking result.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import warnings
from dataclasses import replace
from pathlib import Path

from fomas.errors import ConfigError, FomasError

__all__ = ["main"]


def _progress(quiet: bool, label: str = "run"):
    """The engine's progress callback: a rich bar of the steps (none with ``--quiet`` or
    when stderr is not a terminal), made on the first call, when the total is known."""
    if quiet:
        return None
    from fomas.progress import Bar

    bar: list = []

    def progress(done: int, total: int) -> None:
        if not bar:
            bar.append(Bar(total, "steps", label))
        bar[0](done, total)

    return progress


@contextlib.contextmanager
def _live_warnings():
    """Print each distinct warning as ``warning: ...`` on stderr when it is raised."""
    seen: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None):
        text = str(message)
        if text not in seen:
            seen.add(text)
            print(f"warning: {text}", file=sys.stderr)  # above a live bar

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        yield


@contextlib.contextmanager
def _hidden(*names: str):
    """While the block runs, ``import`` finds none of the top-level packages ``names``
    (``sys.modules[name] = None``) that is not imported already; afterwards they import
    as usual."""
    hide = [n for n in names if n not in sys.modules]
    for n in hide:
        sys.modules[n] = None  # type: ignore[assignment]
    try:
        yield
    finally:
        for n in hide:
            if sys.modules.get(n, 0) is None:
                del sys.modules[n]


_NO_DASK = ("dask", "distributed")
_CONSOLE = False  # set by entry(): this process is the fomas command and ends with it


def _xarray_without_dask() -> bool:
    """Tell xarray, in a command that never uses Dask, that Dask is absent.

    xarray imports ``dask.array`` the first time it builds a dataset, and ``dask`` and
    ``distributed`` each time it writes one (to pick a write lock), only to learn that
    fomas's numpy arrays are not Dask arrays: about half a second of ``fomas run``.
    Imported and first used while Dask is hidden, xarray records Dask as absent for
    the rest of the process; writing with :func:`_hidden` keeps it so (``fomas run``
    and ``fomas compare`` do). So this is done only in the console script
    (:func:`entry`, whose process ends with the command), and not (False) where xarray
    or Dask was imported before.
    """
    if not _CONSOLE or any(n in sys.modules for n in ("xarray", *_NO_DASK)):
        return False
    with _hidden(*_NO_DASK):
        import numpy as np
        import xarray as xr

        xr.Dataset({"x": ("t", np.zeros(1))}, coords={"t": [0.0]})  # xarray's Dask checks
    return True


def _refuse_store(out: Path) -> str | None:
    if (out / "sweep.json").exists():
        return (
            "holds a sweep's store; give another --out (not even --force replaces a store "
            "from here: use fomas sweep --force)"
        )
    return None


def _check_indices(realization: int, grid_point: int | None) -> None:
    """``--realization`` and ``--grid-point``: the seed ``SeedSequence(seed, spawn_key=(g,
    r))`` of realization ``r`` of a sweep's grid point ``g`` (``(r,)`` without one)."""
    from fomas.scenario.schema import MAX_SEED

    for flag, v in (("--realization", realization), ("--grid-point", grid_point)):
        if v is not None and not 0 <= v <= MAX_SEED:
            raise ConfigError(f"{flag} must be in [0, 2**63 - 1], got {v}")


def _scenario(args):
    from fomas.scenario import load

    sc = load(args.scenario)
    sets = list(args.set or [])
    if args.seed is not None:
        sets.append(f"simulation.seed={args.seed}")
    return sc.with_overrides(sets) if sets else sc


def _simulate(sc, sw, progress, **kw):
    """Run one scenario on its built swarm: (its dataset, its summary, the SimResult)."""
    from fomas.analysis import summary
    from fomas.scenario.run import run

    ds, res = run(sc, swarm=sw, progress=progress, **kw)
    return ds, summary(ds), res


def _early_figures(figures, sw, path) -> None:
    """The figures drawn from the swarm alone, handed to the figure process before the
    run (drawn while it simulates; the same files as after it)."""
    from fomas._figure_process import EARLY
    from fomas.results import _graph_frame  # (matplotlib and xarray stay out of here)

    figures.submit_early(_graph_frame(sw), path, EARLY)


def _figures(figures, ds, path):
    """The run's figures in ``path``: the figure process's, or drawn here."""
    if figures is not None:
        return figures.result(path)
    from fomas.analysis import make_figures

    return make_figures(ds, path)


def _json(obj) -> str:
    return json.dumps(obj, indent=2, allow_nan=False)


def _interrupt_note(args, text: str) -> None:
    """What ``fomas`` says was kept if the command is interrupted from now on."""
    args.interrupt_note = text


def _figure_setup():
    """In the figure process: nothing to import in (it draws from the dataset's arrays,
    without xarray), and the command's ``warning: ...`` lines while drawing."""
    return contextlib.nullcontext, _live_warnings


def cmd_run(args) -> int:
    from fomas._figure_process import FigureProcess

    # forked first: it imports matplotlib on another core while this process works
    with FigureProcess.start(_figure_setup) or contextlib.nullcontext() as figures:
        return _run(args, figures)


def _run(args, figures) -> int:
    from fomas.files import OutputDir, check_format, check_target, write_nc3_plan, write_netcdf

    sc = _scenario(args)
    out = Path(args.out or f"results/{sc.name}")
    check_target(out, force=args.force, refuse=_refuse_store)  # before any part warns
    fmt = check_format(args.format)
    _check_indices(args.realization, args.grid_point)
    with _live_warnings():
        sw = sc.swarm()  # every part checked, the memory estimated: before any work
        need = sc.footprint().dataset
        with OutputDir(
            out, command="run", force=args.force, need_bytes=need, refuse=_refuse_store
        ) as stage:
            if figures is not None:  # stopped before a failed output is removed
                stage.on_discard(figures.close)
                _early_figures(figures, sw, stage.path / "figures")
            _interrupt_note(args, f"nothing was written and {out} is as it was")
            from fomas.results import _dataset_of, _dataset_parts, _frame_of, _nc3_of
            from fomas.scenario.run import simulated

            with _compile_note(args.quiet):
                res, _, extra, label = simulated(
                    sc, swarm=sw, progress=_progress(args.quiet), realization=args.realization,
                    grid_point=args.grid_point,
                )  # fmt: skip
            parts = _dataset_parts(res, sw, extra, sc, label, True)  # to_dataset's
            handed, frame = figures is None, None
            if not handed:  # drawn (from the arrays) while the results are written
                with contextlib.suppress(ValueError):  # (a run's is one realization's)
                    frame = _frame_of(parts)
                    figures.submit(frame, stage.path / "figures")
                    handed = True
            # results.nc as xarray writes it, without xarray (None: xarray writes it)
            plan = _nc3_of(frame) if frame is not None and fmt == "netcdf3" else None
            if plan is None:
                no_dask = _xarray_without_dask()  # (first needed by the run's dataset)
                ds = _dataset_of(parts)
                if not handed:
                    figures.submit(ds, stage.path / "figures")
                from fomas.analysis import summary

                summ = summary(ds)
            else:  # the same summary from the same arrays
                from fomas.analysis.metrics import _summary

                ds, no_dask, summ = None, False, _summary(frame)
            if args.bound and res.status == "ok":
                from fomas.bound import annotate, bound_claims, reach

                if not args.quiet:
                    print(
                        "computing what any controller can reach (fomas bound) ...", file=sys.stderr
                    )
                b = reach(sc, t0=5.0, realization=args.realization, grid_point=args.grid_point)
                summ["claims"] = annotate(summ["claims"], bound_claims(b))
                summ["bound"] = b.to_dict()
            if not args.quiet:
                from fomas.analysis import format_table

                print(format_table(summ))
                print(f"wall time {res.wall_time:.2f} s for {res.n_steps} steps")
            with _hidden(*_NO_DASK) if no_dask else contextlib.nullcontext():
                stage.write_all(
                    [
                        (
                            "results.nc",
                            lambda p: (
                                write_netcdf(ds, p, fmt)
                                if plan is None
                                else write_nc3_plan(plan, p)
                            ),
                        ),
                        ("summary.json", lambda p: p.write_text(_json(summ))),
                        ("figures", lambda p: _figures(figures, ds, p)),
                    ],
                    required=2,
                )
    if not args.quiet:
        print(f"wrote {out}/results.nc, {out}/summary.json, {out}/figures/")
    if res.status != "ok":
        print(f"fomas: run diverged: {res.message}", file=sys.stderr)
        try:  # the report of what was computed; its failure must not hide the divergence
            _maybe_report(args, out)
        except FomasError as exc:
            print(f"fomas: error: {exc}", file=sys.stderr)
        return 3
    _maybe_report(args, out)
    return 0


def _slug(name: str) -> str:
    return re.sub(r"[^0-9A-Za-z]+", "-", name).strip("-")


def _compare_outputs(
    stage, sc, rows: dict, results: dict, summaries: dict, quiet: bool, bound=None,
    baseline: str | None = None, fmt: str = "netcdf3",
) -> None:  # fmt: skip
    """Table 1 of the compared rows: printed, then written (tables, rows, figures); with
    a ``bound`` (:func:`fomas.bound.reach`), each row's gap to it and its improvement
    against the ``baseline`` row."""
    from fomas.analysis import compare_table, to_csv, to_latex, to_markdown
    from fomas.analysis.figures import compare_errors
    from fomas.files import write_netcdf
    from fomas.paper.baselines import table1_claims

    sim = sc.data["simulation"]
    table = compare_table(summaries)
    claims = table1_claims(table, summaries)
    for row in table:
        row["status"] = summaries[row["controller"]]["status"]
    per = None
    if bound is not None:
        from fomas.bound import gap_columns

        per = gap_columns(table, results, bound, baseline)
    shown = [  # a diverged row says so in the printed tables
        {**r, "controller": r["controller"] + (" (diverged)" if r["status"] != "ok" else "")}
        for r in table
    ]
    md = to_markdown(shown)
    if not quiet:
        print(
            f"scenario {sc.name}, seed {sim['seed']}, q = {sim['q']:g}, t_end = {sim['t_end']:g} s"
        )
        print(md)
        if bound is not None:
            print(
                f"gap to bound: each follower's max inf-norm error on [{bound.t0:g}, "
                f"{bound.t_end:g}] s over the smallest any controller reaches (fomas bound; "
                f"1.0 is optimal), mean over followers; improvement against {baseline!r}"
            )
            nf = bound.noise
            if nf is not None and nf.times(bound.t0):
                print(
                    f"noise floor (fomas.floor): with the plant noise the input delay leaves "
                    f"unanswered, no controller's expected max inf-norm error on the window is "
                    f"below {nf.window_swarm(bound.t0):.3g} over the swarm (the window column's "
                    f"measure) or {nf.window(bound.t0).mean():.3g} per follower (mean)"
                )
        for c in claims:
            mark = "holds" if c["holds"] else "FAILS"
            print(f"[{mark}] {c['claim']} ({c['source']}): {c['measured']}")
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
    if bound is not None:
        doc["bound"] = bound.to_dict()
        doc["baseline"] = baseline
        for r in doc["rows"]:
            r["followers"] = per[r["controller"]]

    def row_dir(name):
        def write(d: Path) -> None:
            d.mkdir()
            write_netcdf(results[name], d / "results.nc", fmt)
            (d / "summary.json").write_text(_json(summaries[name]))

        return write

    steps = [
        ("compare.csv", lambda p: to_csv(table, p)),
        ("compare.md", lambda p: p.write_text(md + "\n")),
        ("compare.tex", lambda p: p.write_text(to_latex(shown) + "\n")),
        ("compare.json", lambda p: p.write_text(_json(doc))),
        *((_slug(name), row_dir(name)) for name in results),
    ]
    stage.write_all(
        [*steps, ("figures", lambda p: compare_errors(results, p))], required=len(steps)
    )


def cmd_compare(args) -> int:
    no_dask = _xarray_without_dask()
    from fomas.files import OutputDir, check_format, check_target
    from fomas.footprint import check
    from fomas.paper.baselines import baseline_overrides

    sc = _scenario(args)
    out = Path(args.out or f"results/{sc.name}-compare")
    check_target(out, force=args.force, refuse=_refuse_store)
    fmt = check_format(args.format)
    rows = baseline_overrides(sc)
    baseline = args.baseline
    if baseline is None:
        baseline = "scenario law" if "scenario law" in rows else next(iter(rows))
    if baseline not in rows:
        raise ConfigError(
            f"--baseline {baseline!r} is not a row; the rows are: " + ", ".join(map(repr, rows))
        )
    t_end = float(sc.data["simulation"]["t_end"])
    t0 = args.t0 if args.t0 is not None else (5.0 if t_end > 5.0 else t_end / 2)
    if not args.no_bound and not 0 <= t0 < t_end:
        raise ConfigError(f"`--from` must be in [0, t_end) = [0, {t_end:g}), got {t0:g}")
    with _live_warnings():
        # every row built and checked before the first one runs
        variants = {name: sc.with_overrides(sets) for name, sets in rows.items()}
        swarms = {name: var.swarm() for name, var in variants.items()}
        fps = [var.footprint() for var in variants.values()]
        # one row runs at a time; the datasets of all rows are held until the end
        peak = max(fps, key=lambda f: f.certain)
        held = sum(f.dataset for f in fps)
        try:
            check(replace(peak, series=peak.series + held), what=f"{sc.name}'s {len(rows)} rows")
        except FomasError as exc:
            raise ConfigError(f"{sc.source}: {exc}") from None
        with OutputDir(
            out, command="compare", force=args.force, need_bytes=held, refuse=_refuse_store
        ) as stage:
            _interrupt_note(args, f"nothing was written and {out} is as it was")
            from fomas.sim.blocks import AFTER_PECE

            results, summaries = {}, {}
            bound_job = warm = None
            cold = _first_row_cold(swarms)

            def helpers() -> None:
                # the bound needs nothing from the rows: computed beside them where it can
                # be; on a cold cache the later rows compiled from the end meanwhile
                nonlocal bound_job, warm
                bound_job = None if args.no_bound else _bound_beside(sc, t0)
                if bound_job is not None:  # stopped before a failed output is removed
                    stage.on_discard(bound_job.stop)
                warm = _warm_rows(list(variants.values())) if cold else None
                if warm is not None:
                    stage.on_discard(warm.stop)

            # forked once the first row's PECE kernels compiled (they inherit them), or now
            with _after_first_pece(helpers, cold), _compile_note(args.quiet):
                for k, (name, var) in enumerate(variants.items()):
                    label = f"[{k + 1}/{len(variants)}] {name}"
                    if warm is not None:
                        warm.before(k)  # claims the row, or waits while the process compiles it
                    if not args.quiet and not sys.stderr.isatty():
                        print(label, file=sys.stderr)  # a log gets the rows, a terminal the bars
                    with _compiles() as compiled:
                        ds, summ, _ = _simulate(
                            var,
                            swarms[name],
                            _progress(args.quiet, label),
                            attrs={"baseline": name},
                        )
                    results[name], summaries[name] = ds, summ
                    if helpers in AFTER_PECE:  # the first row took no block: forked now
                        AFTER_PECE.remove(helpers)
                        helpers()
                    if k == 0 and compiled and warm is None:  # a cold cache after all
                        warm = _warm_rows(list(variants.values()))
                        if warm is not None:
                            stage.on_discard(warm.stop)
            if warm is not None:
                warm.stop()
            bound = None
            if not args.no_bound:
                from fomas.bound import reach

                if not args.quiet:
                    print("bound: what any controller can reach (fomas bound)", file=sys.stderr)
                if bound_job is not None:
                    bound = bound_job.result()
                else:
                    bound = reach(sc, t0=t0, swarm=False)
            with _hidden(*_NO_DASK) if no_dask else contextlib.nullcontext():
                _compare_outputs(
                    stage, sc, rows, results, summaries, args.quiet, bound=bound,
                    baseline=baseline, fmt=fmt,
                )  # fmt: skip
    if not args.quiet:
        print(f"wrote {out}/compare.csv, compare.md, compare.tex, compare.json, figures/")
    _maybe_report(args, out)
    return 0


#: What a terminal is told when the command's process first compiles a kernel.
COMPILE_NOTE = (
    "compiling fomas's kernels for this combination of parts (once: they are cached on "
    "disk, and later runs load them) ..."
)


@contextlib.contextmanager
def _compile_note(quiet: bool, stream=None):
    """On a terminal, unless ``quiet``: :data:`COMPILE_NOTE` once, when this process first
    compiles a kernel rather than loading it from the cache (the first run of a
    combination of parts on a machine), so that the seconds before the first step are
    not taken for a hang. A log (stderr not a terminal) gets nothing, as it gets no bar;
    printing starts no thread, so the processes the run forks are forked as before."""
    stream = stream if stream is not None else sys.stderr
    if quiet or not getattr(stream, "isatty", lambda: False)():
        yield
        return
    said: list[bool] = []
    pid = os.getpid()  # not a process forked meanwhile (one compiling ahead inherits this)

    def note(_) -> None:
        if not said and os.getpid() == pid:
            said.append(True)
            print(COMPILE_NOTE, file=stream, flush=True)

    with _on_compile(note):
        yield


@contextlib.contextmanager
def _on_compile(fn):
    """``fn(dispatcher)`` each time numba starts compiling a function (not loading it
    from its cache) while the ``with`` statement runs."""
    from numba.core import event

    class Listener(event.Listener):
        def on_start(self, ev) -> None:
            fn(ev.data.get("dispatcher") if isinstance(ev.data, dict) else None)

        def on_end(self, ev) -> None:
            pass

    with event.install_listener("numba:compile", Listener()):
        yield


@contextlib.contextmanager
def _compiles():
    """A list that holds one entry per function numba compiles (not loads from its
    cache) while the block runs."""
    seen: list[object] = []
    with _on_compile(seen.append):
        yield seen


@contextlib.contextmanager
def _after_first_pece(fn, wait: bool):
    """``fn()`` now, or (``wait``) once the next run of this process that takes the
    compiled blocks has compiled their PECE kernels (:data:`fomas.sim.blocks.AFTER_PECE`);
    not once the ``with`` statement has ended."""
    from fomas.sim.blocks import AFTER_PECE

    if not wait:
        fn()
        yield
        return
    AFTER_PECE.append(fn)
    try:
        yield
    finally:
        if fn in AFTER_PECE:
            AFTER_PECE.remove(fn)


def _first_row_cold(swarms: dict) -> bool:
    """Whether the compiled loop of the first row is not in the kernel cache (then the
    others are likely not either); False where that cannot be told."""
    try:
        from fomas.compose import compose_block
        from fomas.sim.blocks import _cached
        from fomas.sim.loop import kernel_bindings

        return not _cached(compose_block(kernel_bindings(next(iter(swarms.values())).parts())))
    except Exception:  # a plug-in part the composer refuses: its run will say so
        return False


def _warm_rows(variants: list):
    """The rows' kernels compiled ahead, from the last row back, by a short run of each
    in a forked process (:class:`fomas._forked.Warmer`), or None where none is forked."""
    from fomas._forked import Warmer

    def job(var):
        def warm() -> None:  # (FOMAS_FORK=0 in that process: no helper of its own)
            from fomas.scenario.run import run

            h = float(var.data["simulation"]["h"])
            run(var.with_overrides([f"simulation.t_end={4 * h!r}"]))

        return warm

    return Warmer.start([job(v) for v in variants])


def _bound_beside(sc, t0: float):
    """``fomas.bound.reach(sc, t0=t0, swarm=False)`` started in a forked process
    (:class:`fomas._forked.Forked`), or None where none is forked."""
    from fomas._forked import Forked

    def bound():
        from fomas.bound import reach

        b = reach(sc, t0=t0, swarm=False)
        return replace(b, problem=None)  # what the comparison uses travels back

    return Forked.start(bound)


def _maybe_report(args, out: Path) -> None:
    """``--report``: ``out/report.html`` from what the command just wrote."""
    if not getattr(args, "report", False):
        return
    from fomas.report import write_report

    args.interrupt_note = f"the results in {out} are complete; report.html is complete or absent"
    path = write_report(out)
    if not getattr(args, "quiet", False):
        print(f"wrote {path}")


def cmd_report(args) -> int:
    from fomas.report import write_report

    root = Path(args.dir)
    _interrupt_note(args, f"{root / 'report.html'} is as it was, or complete")
    path = write_report(root)
    print(path)
    return 0


#: What a results.nc of ``fomas run`` holds at least (the contract of fomas.results).
_RESULTS_VARS = ("x", "xL", "e", "u_sat", "event_time", "event_follower")


def open_results(path: Path):
    """A ``results.nc`` written by fomas, loaded; :class:`ConfigError` for anything else
    (missing, a directory, truncated, not NetCDF, NetCDF but not fomas's)."""
    import xarray as xr

    if not path.exists():
        raise ConfigError(f"{path}: no such file")
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory; give the results.nc file in it")
    from fomas.files import netcdf_engine

    try:
        with xr.open_dataset(path, engine=netcdf_engine(path)) as ds:
            ds = ds.load()
    except Exception as exc:  # scipy and xarray raise many kinds for a bad file
        why = " ".join(str(exc).split())
        raise ConfigError(
            f"{path}: not a NetCDF file fomas can read ({type(exc).__name__}: {why}); "
            "give a results.nc that fomas run or fomas compare wrote"
        ) from None
    missing = [v for v in _RESULTS_VARS if v not in ds.variables]
    if missing or "scenario" not in ds.attrs:
        what = f"no {', '.join(missing)}" if missing else "no embedded scenario"
        raise ConfigError(
            f"{path}: a NetCDF file, but not the results of a fomas run ({what}); give a "
            "results.nc that fomas run or fomas compare wrote"
        )
    return ds


def _check_json_out(path: Path, force: bool) -> None:
    """``--json FILE``: a new file in an existing directory, or (with ``--force``) one
    that ``fomas bound`` wrote; anything else is refused before any work."""
    if path.is_symlink() or path.is_dir():
        raise ConfigError(f"--json {path} is a directory or a link; give a file path")
    if not path.parent.is_dir():
        raise ConfigError(f"--json {path}: the directory {path.parent} does not exist")
    if path.exists():
        try:
            ours = json.loads(path.read_text()).get("written_by") == "fomas bound"
        except (OSError, ValueError, AttributeError):
            ours = False
        if not ours:
            raise ConfigError(
                f"--json {path} exists and fomas bound did not write it; give a new file"
            )
        if not force:
            raise ConfigError(f"--json {path} exists; add --force to replace it")


def cmd_bound(args) -> int:
    from fomas.bound import ASSUMPTIONS, bound_claims, check_window, reach
    from fomas.files import atomic_write

    sc = _scenario(args)
    if args.json:
        _check_json_out(Path(args.json), args.force)
    _check_indices(args.realization, None)
    check_window(sc, args.t0, args.grid_h)  # before the swarm is built and warns
    with _live_warnings():
        sc.swarm()  # every part checked before any work
        with _compile_note(args.quiet):
            b = reach(sc, t0=args.t0, grid_h=args.grid_h, realization=args.realization)
    claims = bound_claims(b)
    seed = int(sc.data["simulation"]["seed"])
    doc = {"written_by": "fomas bound", "scenario": sc.name, "seed": seed,
           "realization": args.realization, **b.to_dict(claims)}  # fmt: skip
    if not args.quiet:
        print(
            f"scenario {sc.name}, seed {doc['seed']}, realization {args.realization}: the "
            f"smallest max_t ||e_i(t)||_inf any controller reaches on [{b.t0:g}, {b.t_end:g}] s "
            f"(input grid {b.grid_h:g} s)"
        )
        hull = b.hull_bounds
        print(f"{'follower':>8}  {'bound':>8}  {'hull at t_end':>13}")
        for k, (i, v) in enumerate(zip(b.ids, b.bounds, strict=True)):
            print(f"{int(i):>8}  {v:8.4g}  {'' if hull is None else format(hull[k], '13.3g')}")
        print(
            f"followers: mean {b.bounds.mean():.4g}, from {b.bounds.min():.4g} to "
            f"{b.bounds.max():.4g}"
        )
        if b.swarm_mean_bound is not None:
            print(
                f"swarm mean error (the abstract's metric): at least {b.swarm_mean_bound:.4g} "
                f"for any controller (an input reaches {b.swarm_mean_reached:.4g})"
            )
        nf = b.noise
        if nf is not None and nf.times(b.t0):
            per, win = nf.per_time, nf.window(b.t0)
            print(
                f"noise floor (the plant noise the input delay of {int(nf.lag.min())} steps "
                f"leaves unanswered; any controller, in expectation): ||e_i(t)||_inf at "
                f"least {per.mean():.4g} at any time; its max on [{b.t0:g}, {b.t_end:g}] s at "
                f"least {win.mean():.4g} per follower (mean), {nf.window_swarm(b.t0):.4g} "
                f"over the swarm"
            )
        for c in claims:
            mark = {False: "unreachable", True: "reachable", None: "undecided"}[c["reachable"]]
            print(f"[{mark}] {c['claim']} ({c['source']}): {c['measured']}")
        print("assumes: " + "; ".join(ASSUMPTIONS))
        print(f"wall time {b.wall_time:.1f} s")
    if args.json:
        atomic_write(Path(args.json), lambda p: p.write_text(_json(doc) + "\n"))
        if not args.quiet:
            print(f"wrote {args.json}")
    return 0


def cmd_plot(args) -> int:
    from fomas.analysis import make_figures
    from fomas.errors import OutputError
    from fomas.files import adopt, check_out

    path = Path(args.results)
    out = Path(args.out) if args.out else path.parent / "figures"
    check_out(out)
    ds = open_results(path)
    _interrupt_note(args, f"the figures in {out} are each complete (old or new)")
    try:
        paths = make_figures(ds, out)
    except OSError as exc:
        raise OutputError(f"could not write the figures to {out}: {exc}") from None
    adopt(out.parent, paths)  # figures remade inside a fomas output stay fomas's own
    for p in paths:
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
    with _live_warnings():
        sc.swarm().check_horizon(float(sc.data["simulation"]["t_end"]))
    print(f"{args.file}: ok ({sc.name})")
    return 0


def _scenario_arguments(p: argparse.ArgumentParser, default_out: str) -> None:
    p.add_argument("scenario", help="a shipped scenario name (fomas list) or a .toml file")
    p.add_argument("--out", help=f"output directory (default {default_out})")
    p.add_argument("--set", action="append", metavar="KEY.PATH=VALUE", help="override a key")
    p.add_argument("--seed", type=int, help="override simulation.seed")
    p.add_argument("--force", action="store_true", help="replace a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar or table")
    p.add_argument(
        "--report", action="store_true",
        help="also write report.html: interactive figures, self-contained (fomas report)",
    )  # fmt: skip
    p.add_argument(
        "--format", choices=("netcdf3", "netcdf4"), default="netcdf3",
        help="results.nc as NetCDF-3 (default, any tool reads it) or NetCDF-4/HDF5, "
        "compressed (needs fomas[netcdf4])",
    )  # fmt: skip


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
        "--bound",
        action="store_true",
        help="also compute what any controller can reach (fomas bound) and say, for each "
        "failed claim, whether it is the controller's failure or no controller's",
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
    c.add_argument(
        "--from", dest="t0", type=float, metavar="T0",
        help="the window [T0, t_end] of the gap to bound (default 5 s, or t_end / 2 when "
        "the run is shorter)",
    )  # fmt: skip
    c.add_argument(
        "--baseline", metavar="ROW",
        help="the row the improvement is measured against (default: the scenario's own law "
        "when it is a row, else the first row)",
    )  # fmt: skip
    c.add_argument("--no-bound", action="store_true", help="skip the bound and its columns")
    c.set_defaults(func=cmd_compare)
    b = sub.add_parser(
        "bound",
        help="what any controller can reach: per-follower and swarm lower bounds on the "
        "error, and whether the paper's claims are reachable at all",
    )
    b.add_argument("scenario", help="a shipped scenario name (fomas list) or a .toml file")
    b.add_argument(
        "--from", dest="t0", type=float, default=5.0, metavar="T0",
        help="the window [T0, t_end] of the max error (default 5 s, the abstract's)",
    )  # fmt: skip
    b.add_argument(
        "--grid-h", type=float, metavar="H",
        help="the input grid in seconds (default 0.05; halving it moves no bound by 2 %%)",
    )  # fmt: skip
    b.add_argument("--json", metavar="FILE", help="also write the bounds as JSON to FILE")
    b.add_argument("--set", action="append", metavar="KEY.PATH=VALUE", help="override a key")
    b.add_argument("--seed", type=int, help="override simulation.seed")
    b.add_argument("--realization", type=int, default=0, help="which realization (default 0)")
    b.add_argument("--force", action="store_true", help="replace a --json FILE fomas bound wrote")
    b.add_argument("--quiet", action="store_true", help="print nothing but errors")
    b.set_defaults(func=cmd_bound)
    rep = sub.add_parser(
        "report",
        help="write DIR/report.html: interactive figures of a run, compare or sweep, one "
        "self-contained file that opens offline",
    )
    rep.add_argument("dir", metavar="DIR", help="what fomas run, compare or sweep wrote")
    rep.set_defaults(func=cmd_report)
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
    """The ``fomas`` command, callable from Python.

    Errors are printed as ``fomas: error: ...`` on stderr, not raised.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``fomas`` (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status (see the README's guarantees): 0 done, 2 refused before any
        work (bad input, unwritable ``--out``), 3 the run diverged (its results are
        written), 4 output could not be written after the work (the message says what
        was kept), 5 a sweep lost its Dask cluster, 130 interrupted.

    Examples
    --------
    >>> main(["validate", "no-such-file.toml"])
    2
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     out = pathlib.Path(d) / "run"
    ...     status = main(["run", "platoon", "--out", str(out), "--quiet",
    ...                    "--set", "simulation.t_end=0.04"])
    ...     status, sorted(p.name for p in out.iterdir())
    (0, ['.fomas-output', 'figures', 'results.nc', 'summary.json'])
    """
    from fomas._sigint import installed

    args = argparse.Namespace(interrupt_note="nothing was written")
    with installed():  # Ctrl-C lands where Python code can take it (see fomas._sigint)
        try:
            args = build_parser().parse_args(argv, namespace=args)
            return int(args.func(args) or 0)
        except FomasError as exc:
            _end_line()
            print(f"fomas: error: {exc}", file=sys.stderr)
            return exc.exit_status
        except KeyboardInterrupt:
            _end_line()
            print(f"fomas: interrupted; {args.interrupt_note}", file=sys.stderr)
            return 130
        except MemoryError:
            _end_line()
            print(
                "fomas: error: out of memory; shrink the run with simulation.save_every, "
                f"simulation.t_end or network.followers ({args.interrupt_note})",
                file=sys.stderr,
            )
            return 2


def _end_line() -> None:
    from fomas.progress import stop_all

    stop_all()


def entry() -> int:
    """The console script: :func:`main`, then an interpreter exit that a late Ctrl-C
    cannot turn into a traceback (the command's work and message are done by then).

    The exit skips the interpreter's teardown, which only frees every module's objects
    (a third of a second after a run, with numba, xarray and matplotlib loaded): the
    exit handlers run and the standard streams are flushed first. Where another thread
    still runs, the usual exit waits for it instead.

    Unless ``NUMBA_OPT`` is set, the command's kernels compile at LLVM's level 1, not 3:
    the same code runs as fast there (fomas's kernels are scalar loops in a fixed order,
    which O3's passes do not speed up) and gives the same bits, while O3 adds about 1.8 s
    to the first run of a combination of parts. The compiled code is cached either way.
    """
    import atexit
    import os
    import signal
    import threading

    if "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_OPT", "1")

    def flush() -> None:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):  # a closed pipe, a closed stream
                stream.flush()

    global _CONSOLE
    _CONSOLE = True
    rc = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if rc == 130:  # interrupted: said what was kept, cleaned up; no finalization to await
        flush()
        os._exit(rc)
    if threading.active_count() == 1:
        atexit._run_exitfuncs()
        flush()
        os._exit(rc)
    return rc


if __name__ == "__main__":  # pragma: no cover
    sys.exit(entry())
