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
        ("simulation.q=1.5", r"`q` must be in \(0, 1\]"),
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


def test_non_empty_out_refused(tmp_path):
    (tmp_path / "keep.txt").write_text("x")
    with pytest.raises(SystemExit, match="not empty"):
        main(["run", "example1", "--out", str(tmp_path), "--quiet"])


def test_list_show_validate(capsys, tmp_path):
    assert main(["list"]) == 0
    assert "example2" in capsys.readouterr().out
    assert main(["show", "example1"]) == 0
    text = capsys.readouterr().out
    f = tmp_path / "mine.toml"
    f.write_text(text.replace("[noise]", "[noise]\nsigmaa = 1"))
    assert main(["validate", str(f)]) == 2
    assert "unknown key `noise.sigmaa`; did you mean `sigma`" in capsys.readouterr().err
