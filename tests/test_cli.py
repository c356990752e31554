"""The fomas command on the shipped scenarios (short horizons)."""

import json

import pytest

from fomas.cli import main
from fomas.scenario import shipped

KEYS_F = {
    "id",
    "settling_time",
    "settling_time_2pct",
    "settling_time_5pct",
    "max_error",
    "final_error",
    "iae",
    "events",
    "saturated_fraction",
    "final_hull_distance",
}
KEYS_S = {
    "mean_final_error",
    "max_final_error",
    "mean_settling_time",
    "events_total",
    "events_periodic",
    "communication_saving",
    "min_inter_event_time",
    "all_contained_final",
}


@pytest.mark.parametrize("name", shipped())
def test_run_and_plot_every_shipped_scenario(name, tmp_path):
    out = tmp_path / name
    rc = main(["run", name, "--out", str(out), "--set", "simulation.t_end=0.5", "--quiet"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["scenario"] == name
    assert s["t_end"] == pytest.approx(0.5)
    assert s["status"] == "ok"
    assert set(s["followers"][0]) >= KEYS_F
    assert set(s["swarm"]) >= KEYS_S
    assert {c["source"] for c in s["claims"]} >= {"abstract"}
    figs = sorted(p.name for p in (out / "figures").iterdir())
    assert "trajectories_2d.png" in figs
    assert "containment_error.png" in figs
    again = tmp_path / "again"
    assert main(["plot", str(out / "results.nc"), "--out", str(again)]) == 0
    assert sorted(p.name for p in again.iterdir()) == figs


def test_set_q1_integer_twin_and_seed(tmp_path):
    out = tmp_path / "o"
    args = [
        "run",
        "example2",
        "--out",
        str(out),
        "--quiet",
        "--seed",
        "5",
        "--set",
        "simulation.q=1",
        "--set",
        "simulation.t_end=0.2",
    ]
    assert main(args) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["q"] == 1.0
    assert s["seed"] == 5


@pytest.mark.parametrize(
    ("sets", "match"),
    [
        ("simulation.qq=1", r"unknown key `simulation.qq`; did you mean `q`"),
        ("simulation.q=1.5", r"`simulation\.q` = 1\.5: must be in \(0, 1\]"),
        ("controller.law='pid'", r"`controller.law` = 'pid': must be one of"),
        ("simulaton.q=1", r"unknown table `\[simulaton\]`; did you mean `simulation`"),
    ],
)
def test_bad_set_is_refused(tmp_path, capsys, sets, match):
    import re

    rc = main(["run", "example2", "--out", str(tmp_path / "x"), "--quiet", "--set", sets])
    assert rc == 2
    assert re.search(match, capsys.readouterr().err)
    assert not (tmp_path / "x").exists()


def test_missing_scenario_lists_shipped(capsys):
    assert main(["show", "exampel2"]) == 2
    err = capsys.readouterr().err
    assert "did you mean `example2`" in err
    assert "example1" in err


def test_non_empty_out_refused(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("x")
    assert main(["run", "example1", "--out", str(tmp_path), "--quiet"]) == 2
    assert "exists and is not empty (use --force" in capsys.readouterr().err
    assert main(["compare", "example1", "--out", str(tmp_path / "keep.txt")]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err
    (tmp_path / "store").mkdir()
    (tmp_path / "store" / "sweep.json").write_text("{}")
    assert main(["run", "example1", "--out", str(tmp_path / "store"), "--force"]) == 2
    assert "holds a sweep's store" in capsys.readouterr().err
    assert (tmp_path / "store" / "sweep.json").exists()


def test_list_show_validate(capsys, tmp_path):
    assert main(["list"]) == 0
    assert "example2" in capsys.readouterr().out
    assert main(["show", "example1"]) == 0
    text = capsys.readouterr().out
    f = tmp_path / "mine.toml"
    f.write_text(text.replace("[noise]", "[noise]\nsigmaa = 1"))
    assert main(["validate", str(f)]) == 2
    assert "unknown key `noise.sigmaa`; did you mean `sigma`" in capsys.readouterr().err


def test_compare_table1(tmp_path, capsys):
    import csv

    out = tmp_path / "cmp"
    rc = main(["compare", "example2", "--out", str(out), "--set", "simulation.t_end=0.6"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "| proposed (event-triggered) |" in printed
    for name in ("compare.csv", "compare.md", "compare.tex", "compare.json"):
        assert (out / name).stat().st_size > 0
    doc = json.loads((out / "compare.json").read_text())
    names = [r["controller"] for r in doc["rows"]]
    assert names == [
        "no fault tolerance",
        "fault tolerance only",
        "fault tolerance + saturation",
        "proposed (event-triggered)",
        "scenario law",  # example2's own law is the plain u = -K C e
        "memory-aware MPC",  # fomas's law, at its own updates
    ]
    assert {c["source"] for c in doc["claims"]} == {"table 1"}
    assert all(isinstance(c["holds"], bool) for c in doc["claims"])
    rows = list(csv.DictReader((out / "compare.csv").open()))
    assert [r["controller"] for r in rows] == names
    # time-triggered rows fire every step, the event-triggered ones fewer
    periodic = doc["rows"][0]["events"]
    assert doc["rows"][1]["events"] == doc["rows"][2]["events"] == periodic
    assert doc["rows"][3]["events"] < periodic
    from fomas.control.mpc import MPCLaw

    assert doc["rows"][5]["events"] == 18 * (round(0.6 / MPCLaw.every) + 1)  # one per update
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "compare_error.png",
        "compare_events.png",
    ]
    # each row is the scenario with its --set overrides: `fomas run` gives the same numbers
    row = doc["rows"][3]
    again = tmp_path / "again"
    args = ["run", "example2", "--out", str(again), "--quiet", "--set", "simulation.t_end=0.6"]
    for s in row["overrides"]:
        args += ["--set", s]
    assert main(args) == 0
    a = json.loads((again / "summary.json").read_text())
    b = json.loads((out / row["dir"] / "summary.json").read_text())
    assert a["followers"] == b["followers"]
    assert a["swarm"] == b["swarm"]


def test_compare_needs_invertible_cb(tmp_path, capsys):
    rc = main(
        ["compare", "example1", "--out", str(tmp_path / "c"), "--set", "compare.C=[1.0, 0.0]"]
    )
    assert rc == 2
    assert "not invertible" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_run_one_realization_of_a_grid_point(tmp_path):
    from fomas.scenario import load
    from fomas.sim import realization_seeds, simulate

    out = tmp_path / "r"
    args = ["run", "example1", "--out", str(out), "--quiet", "--set", "simulation.t_end=0.3"]
    assert main([*args, "--grid-point", "2", "--realization", "3"]) == 0
    sc = load("example1").with_overrides(["simulation.t_end=0.3"])
    sim = sc.data["simulation"]
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate(
            sc.swarm(),
            0.3,
            sim["h"],
            seeds=realization_seeds(sim["seed"], 1, start=3, key=(2,)),
            save_every=sim["save_every"],
        )
    import xarray as xr

    with xr.open_dataset(out / "results.nc", engine="scipy") as ds:
        assert ds.attrs["grid_point"] == 2
        assert ds.attrs["realization"] == 3
        assert (ds["x"].values == res.x[:, 0]).all()


def test_progress_is_richs_bar_on_a_terminal_and_nothing_elsewhere():
    import io

    from fomas.progress import Bar, stop_all

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty, log = Tty(), io.StringIO()
    bar = Bar(10, "steps", "run", stream=tty)
    bar(4, 10)
    assert bar.progress is not None
    bar(10, 10)  # done: stops itself
    assert bar.progress is None
    import re

    assert "10/10 steps" in re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", tty.getvalue())
    quiet = Bar(10, "steps", "run", stream=log)
    quiet(10, 10)
    assert log.getvalue() == ""
    assert Bar(3, "x", stream=tty, enabled=False).progress is None
    left = Bar(5, "realizations", "sweep", stream=Tty(), done=2, extra="{task.fields[b]} b", b=0)
    left.advance(1, b=1)
    stop_all()  # what an error or an interrupt does before its message
    assert left.progress is None


def test_a_terminal_is_told_once_when_the_kernels_compile_and_a_log_never():
    import io
    import os

    import numba

    from fomas.cli import COMPILE_NOTE, _compile_note

    class Tty(io.StringIO):
        def isatty(self):
            return True

    def fresh():  # a function numba has never compiled (no disk cache)
        return numba.njit(lambda x: x + 1.0)

    tty = Tty()
    with _compile_note(False, tty):
        assert fresh()(1.0) == 2.0
        assert fresh()(2.0) == 3.0  # a second compile: said once
    assert tty.getvalue() == COMPILE_NOTE + "\n"
    with _compile_note(False, tty):
        f = fresh()
        f(1.0)
        tty.truncate(0)
        tty.seek(0)
    with _compile_note(False, tty):
        f(2.0)  # compiled already: nothing compiles, nothing is said
    assert tty.getvalue() == ""
    for quiet, stream in ((True, Tty()), (False, io.StringIO())):
        with _compile_note(quiet, stream):
            fresh()(1.0)
        assert stream.getvalue() == ""
    # a process forked inside it (one compiling ahead) says nothing
    r, w = os.pipe()
    tty = Tty()
    with _compile_note(False, tty):
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child's side
            fresh()(1.0)
            os.write(w, tty.getvalue().encode() or b"-")
            os._exit(0)
        os.waitpid(pid, 0)
    assert os.read(r, 4096) == b"-"
    os.close(r)
    os.close(w)


def test_results_as_compressed_netcdf4(tmp_path):
    import numpy as np
    import xarray as xr

    pytest.importorskip("h5netcdf")
    seed = 2**40 + 3  # beyond NetCDF-3's 32-bit integer attributes
    base = ["run", "example2", "--quiet", "--seed", str(seed), "--set", "simulation.t_end=1"]
    assert main([*base, "--out", str(tmp_path / "n3")]) == 0
    assert main([*base, "--out", str(tmp_path / "n4"), "--format", "netcdf4"]) == 0
    n3, n4 = tmp_path / "n3" / "results.nc", tmp_path / "n4" / "results.nc"
    assert n3.read_bytes()[:3] == b"CDF"
    assert n4.read_bytes()[:4] == b"\x89HDF"
    assert n4.stat().st_size < 0.8 * n3.stat().st_size  # compressed
    with xr.open_dataset(n3, engine="scipy") as a, xr.open_dataset(n4, engine="h5netcdf") as b:
        assert a.attrs["seed"] == str(seed)  # NetCDF-3 keeps it as text
        assert b.attrs["seed"] == seed  # NetCDF-4 as the integer it is
        for name in ("x", "xL", "e", "u_sat", "event_time"):
            assert np.array_equal(a[name].values, b[name].values)
    s3 = json.loads((tmp_path / "n3" / "summary.json").read_text())
    s4 = json.loads((tmp_path / "n4" / "summary.json").read_text())
    assert s3 == s4
    assert main(["plot", str(n4), "--out", str(tmp_path / "figs")]) == 0  # read back
    assert (tmp_path / "figs").is_dir()


def test_compare_in_a_fresh_process_writes_without_importing_dask(tmp_path):
    """``fomas compare`` never uses Dask either: its rows are written with xarray told so."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import fomas.cli as cli\n"
        "cli._CONSOLE = True\n"
        f"rc = cli.main(['compare', 'platoon', '--out', {str(tmp_path / 'a')!r}, '--quiet',\n"
        "               '--no-bound', '--set', 'simulation.t_end=0.1'])\n"
        "print(rc, *(sys.modules.get(m) is not None for m in ('dask', 'distributed')))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["0", "False", "False"]
    assert (tmp_path / "a" / "memory-aware-MPC" / "results.nc").stat().st_size > 0


def test_run_in_a_fresh_process_writes_without_importing_dask(tmp_path):
    """``fomas run`` never uses Dask: xarray, told so, imports none of it (half a second
    of the command), the results are those of a process where xarray knows Dask; and
    ``import dask`` works again after the command."""
    import subprocess
    import sys

    import xarray as xr

    code = (
        "import sys\n"
        "import fomas.cli as cli\n"
        "cli._CONSOLE = True  # as in the console script, whose process ends with the command\n"
        f"rc = cli.main(['run', 'platoon', '--out', {str(tmp_path / 'a')!r}, '--quiet',\n"
        "               '--set', 'simulation.t_end=0.2'])\n"
        "print(rc, *(sys.modules.get(m) is not None for m in ('dask', 'distributed')))\n"
        "from fomas._figure_process import figure_workers\n"  # where the figure process
        "print(figure_workers(2) < 2 or 'matplotlib' not in sys.modules)\n"  # draws: not here
        "import dask\n"
        "print(dask.__name__)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["0", "False", "False", "True", "dask"]
    # called from Python, main leaves xarray knowing Dask (its later work may need it)
    code = (
        "import numpy as np\n"
        "from fomas.cli import main\n"
        f"rc = main(['run', 'platoon', '--out', {str(tmp_path / 'c')!r}, '--quiet',\n"
        "           '--set', 'simulation.t_end=0.2'])\n"
        "import xarray as xr\n"
        "ds = xr.Dataset({'x': ('t', np.arange(4.0))}).chunk({'t': 2})\n"
        "print(rc, float(ds['x'].sum().compute()))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["0", "6.0"]
    assert main(["run", "platoon", "--out", str(tmp_path / "b"), "--quiet",
                 "--set", "simulation.t_end=0.2"]) == 0  # fmt: skip
    with (
        xr.open_dataset(tmp_path / "a" / "results.nc", engine="scipy") as a,
        xr.open_dataset(tmp_path / "b" / "results.nc", engine="scipy") as b,
    ):
        xr.testing.assert_identical(a.drop_attrs(), b.drop_attrs())


def test_import_fomas_stays_light_and_knows_its_version():
    """``import fomas`` reads no package metadata (four fifths of its time) until
    ``fomas.__version__`` is asked for; then it is the installed distribution's."""
    import subprocess
    import sys
    from importlib.metadata import version

    code = (
        "import sys\n"
        "before = 'importlib.metadata' in sys.modules\n"
        "import fomas\n"
        "print(before or 'importlib.metadata' not in sys.modules)\n"
        "from fomas import __version__\n"
        "print(__version__, fomas.__version__ is __version__)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["True", version("fomas"), "True"]


_OPT = """
import os, sys
from fomas import cli

def main():
    import numba.core.config

    print(os.environ.get("NUMBA_OPT"), int(numba.core.config.OPT))
    return 0

cli.main = main
sys.argv = ["fomas", "list"]
cli.entry()
"""


@pytest.mark.parametrize(("given", "seen"), [(None, "1 1"), ("3", "3 3"), ("0", "0 0")])
def test_the_command_compiles_at_llvms_level_1_unless_numba_opt_is_set(given, seen):
    """The console script compiles at LLVM's O1 (the same bits and speed as O3, a shorter
    first compile); a user's NUMBA_OPT is left as it is."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_OPT"}
    if given is not None:
        env["NUMBA_OPT"] = given
    r = subprocess.run(
        [sys.executable, "-c", _OPT], capture_output=True, text=True, env=env, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == seen.split()
