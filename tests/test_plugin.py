"""A controller from a user's own package: installed, registered, run and compared.

``examples/plugin-law`` (its own ``pyproject.toml``, one law with a state of its own,
one test) is installed with pip into a temporary directory; through its ``fomas.laws``
entry point the name ``pi`` then works in scenario files and ``--set`` like a
built-in law, with its keys checked the same way.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import xarray as xr

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "plugin-law"
PI = 'controller={ law = "pi", Kp = 2.5, Ki = 1.0, C = [1.0, 0.0] }'


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> dict[str, str]:
    target = tmp_path_factory.mktemp("site")
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(EXAMPLE)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    path = os.pathsep.join([str(target), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return {**os.environ, "PYTHONPATH": path}


def _fomas(env, *args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "fomas.cli", *args], env=env, capture_output=True, text=True,
        timeout=600, cwd=cwd,
    )  # fmt: skip


def test_plugin_law_runs_and_compares_by_name(site, tmp_path):
    out = tmp_path / "run"
    r = _fomas(site, "run", "example2", "--set", PI, "--set", "simulation.t_end=2", "--out",
               str(out), "--quiet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "ok"
    with xr.open_dataset(out / "results.nc", engine="scipy") as ds:
        assert ds.attrs["controller"] == "pi"
    cmp = tmp_path / "cmp"
    r = _fomas(site, "compare", "example2", "--set", PI, "--set", "simulation.t_end=1",
               "--out", str(cmp), "--quiet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = {
        row["controller"]: row for row in json.loads((cmp / "compare.json").read_text())["rows"]
    }
    assert rows["scenario law"]["overrides"] == []
    with xr.open_dataset(cmp / "scenario-law" / "results.nc", engine="scipy") as ds:
        assert ds.attrs["controller"] == "pi"
    with xr.open_dataset(cmp / "proposed-event-triggered" / "results.nc", engine="scipy") as ds:
        assert ds.attrs["controller"] == "smc"


def test_plugin_keys_are_checked_like_built_in_ones(site, tmp_path):
    bad = PI.replace("Ki = 1.0", "Kj = 1.0")
    r = _fomas(site, "run", "example2", "--set", bad, "--quiet", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "`controller.Kj`" in r.stderr
    assert "Ki" in r.stderr  # the keys the law takes
    f = tmp_path / "pi.toml"
    text = (
        EXAMPLE.parents[1] / "src" / "fomas" / "scenario" / "files" / "example1.toml"
    ).read_text()
    f.write_text(text.replace('law = "plain"\nK = 2.0', 'law = "pi"\nKp = 2.0\nKi = 0.5'))
    r = _fomas(site, "validate", str(f))
    assert r.returncode == 0, r.stderr
    r = _fomas({k: v for k, v in site.items() if k != "PYTHONPATH"}, "validate", str(f))
    assert r.returncode == 2  # not installed: an unknown law, with the known ones named
    assert "`controller.law` = 'pi'" in r.stderr


def test_the_plugin_packages_own_test(site):
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(EXAMPLE / "tests")],
        env=site, capture_output=True, text=True, timeout=600, cwd=EXAMPLE,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
