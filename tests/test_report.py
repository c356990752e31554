"""``fomas report``: one self-contained report.html, rendered in a real (headless) browser.

The browser test needs Chromium and its driver (Debian: ``chromium``, ``chromium-driver``)
and selenium; without them it is skipped with the reason, unless
``FOMAS_REQUIRE_BROWSER=1`` (set by ``.ci/run``), where their absence fails the test.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil

import numpy as np
import pytest

from fomas.cli import main
from fomas.errors import ConfigError, OutputError
from fomas.report import MAX_BYTES, report_kind, write_report

TINY = ["--set", "simulation.t_end=1.0", "--set", "network.followers=5", "--quiet"]


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """A run, a compare and a 20-realization sweep of Example 2, each with --report."""
    root = tmp_path_factory.mktemp("report")
    run, cmp_, swp = root / "run", root / "compare", root / "sweep"
    assert main(["run", "example2", "--out", str(run), "--report", *TINY]) == 0
    assert (
        main(["compare", "example2", "--out", str(cmp_), "--report", "--from", "0.5", *TINY]) == 0
    )
    assert (
        main(
            [
                "sweep",
                "example2",
                "--runs",
                "20",
                "--workers",
                "0",
                "--out",
                str(swp),
                "--report",
                "--no-figures",
                "--set",
                "simulation.t_end=0.3",
                "--quiet",
            ]
        )
        == 0
    )
    return {"run": run, "compare": cmp_, "sweep": swp}


def _figure_ids(page: str) -> list[str]:
    return re.findall(r'<div id="(fig-[^"]+)" class="plotly-graph-div fomas-figure"', page)


def test_each_report_is_self_contained(outputs):
    expect = {
        "run": {"fig-trajectories", "fig-error", "fig-hull-distance", "fig-events", "fig-inputs"},
        "compare": {
            "fig-compare-error",
            "fig-compare-max_error",
            "fig-compare-gap",
            "fig-compare-events",
        },
        "sweep": {"fig-metric-swarm_mean_final_error", "fig-metric-swarm_events_total"},
    }
    for kind, d in outputs.items():
        assert report_kind(d) == kind
        page = (d / "report.html").read_text(encoding="utf-8")
        assert "<script src" not in page  # nothing fetched: plotly.js is inlined
        assert "Plotly.newPlot" in page
        assert len(page.encode()) < MAX_BYTES
        ids = set(_figure_ids(page))
        assert expect[kind] <= ids, (kind, sorted(ids))
        # the report is fomas's own output: listed in the directory's marker
        marker = json.loads((d / ".fomas-output").read_text())
        assert "report.html" in marker["files"]


def test_run_report_holds_the_claims_and_the_slider(outputs):
    page = (outputs["run"] / "report.html").read_text(encoding="utf-8")
    summ = json.loads((outputs["run"] / "summary.json").read_text())
    import html

    for c in summ["claims"]:
        badge = (
            '<span class="badge ok">holds</span>'
            if c["holds"]
            else ('<span class="badge bad">fails</span>')
        )
        row = f"<td>{html.escape(c['claim'])}</td><td>{badge}</td>"
        assert row in page, row
    assert '"sliders"' in page
    assert "Plotly.addFrames" in page


def test_report_refuses_foreign_files_and_non_outputs(tmp_path, outputs):
    with pytest.raises(ConfigError, match=r"holds no results\.nc"):
        write_report(tmp_path)
    # a directory that looks like a run but that fomas did not write
    fake = tmp_path / "fake"
    shutil.copytree(outputs["run"], fake)
    (fake / ".fomas-output").unlink()
    with pytest.raises(ConfigError, match="not an output fomas wrote"):
        write_report(fake)
    # a user's own report.html inside a fomas output is never replaced
    mine = tmp_path / "mine"
    shutil.copytree(outputs["run"], mine)
    (mine / "report.html").write_text("my notes")
    marker = json.loads((mine / ".fomas-output").read_text())
    marker["files"].remove("report.html")  # as after a run without --report
    (mine / ".fomas-output").write_text(json.dumps(marker))
    with pytest.raises(ConfigError, match="fomas did not write it"):
        write_report(mine)
    assert (mine / "report.html").read_text() == "my notes"
    # too large: refused, nothing written
    again = tmp_path / "again"
    shutil.copytree(outputs["run"], again)
    (again / "report.html").unlink()
    with pytest.raises(OutputError, match="above the"):
        write_report(again, max_bytes=1000)
    assert not (again / "report.html").exists()
    assert main(["report", str(tmp_path / "nothing-here")]) == 2


def test_force_removes_the_report_fomas_wrote(tmp_path):
    out = tmp_path / "r"
    args = ["run", "example2", "--out", str(out), *TINY]
    assert main([*args, "--report"]) == 0
    assert (out / "report.html").exists()
    assert main([*args, "--force"]) == 0
    assert not (out / "report.html").exists()


def test_large_report_is_within_the_limit(tmp_path):
    out = tmp_path / "large"
    sets = ["--set", "simulation.t_end=2", "--quiet"]
    assert main(["run", "large", "--out", str(out), "--report", *sets]) == 0
    size = (out / "report.html").stat().st_size
    assert size < MAX_BYTES
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "the first 40 of 300 followers" in page  # thinned, and it says so


# ---------------------------------------------------------------------------- browser
def _driver():
    """A headless Chromium driven by selenium, or a skip (a failure in CI) with the reason."""
    required = os.environ.get("FOMAS_REQUIRE_BROWSER") == "1"

    def missing(why: str):
        if required:
            pytest.fail(f"FOMAS_REQUIRE_BROWSER=1 but {why}")
        pytest.skip(why)

    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        missing("selenium is not installed (pip install fomas[test])")
    browser = next(
        (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p),
        None,
    )
    driver = shutil.which("chromedriver")
    if browser is None or driver is None:
        missing(
            "no Chromium or chromedriver on PATH (Debian: apt-get install chromium chromium-driver)"
        )
    opts = webdriver.ChromeOptions()
    for a in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--window-size=1200,900",
        "--enable-unsafe-swiftshader",
    ):
        opts.add_argument(a)
    opts.binary_location = browser
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        return webdriver.Chrome(service=Service(driver), options=opts)
    except Exception as exc:  # selenium raises several kinds when the browser cannot start
        missing(f"Chromium did not start: {type(exc).__name__}: {exc}")


_PROBE = """
const out = [];
for (const d of document.querySelectorAll('div.fomas-figure')) {
  const full = d._fullData || [];
  let points = 0;
  for (const tr of full) {
    for (const key of ['x', 'y']) {
      if (tr[key] && tr[key].length) { points += tr[key].length; }
    }
  }
  out.push({id: d.id, traces: full.length, points: points,
            svg: !!d.querySelector('svg.main-svg'),
            drawn: d.querySelectorAll('.scatterlayer .trace, .boxlayer .trace, '
                                      + '.barlayer .trace, canvas').length});
}
return out;
"""


def _not_blank(png: bytes) -> None:
    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    colors = np.unique((img.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
    assert img.std() > 0.02, img.std()
    assert len(colors) > 50, len(colors)


def test_reports_render_in_a_real_browser(outputs, tmp_path):
    drv = _driver()
    try:
        for kind, d in outputs.items():
            page = d / "report.html"
            drv.get(page.resolve().as_uri())
            expected = _figure_ids(page.read_text(encoding="utf-8"))
            figs = drv.execute_script(_PROBE)
            assert [f["id"] for f in figs] == expected, kind
            for f in figs:
                assert f["svg"], (kind, f)
                assert f["traces"] > 0, (kind, f)
                assert f["points"] > 0, (kind, f)
                assert f["drawn"] > 0, (kind, f)
            logs = drv.get_log("browser")
            errors = [e for e in logs if e.get("level") == "SEVERE"]
            assert not errors, (kind, errors)
            height = drv.execute_script("return document.body.scrollHeight")
            drv.set_window_size(1200, min(int(height), 4000))
            png = drv.get_screenshot_as_png()
            (tmp_path / f"{kind}.png").write_bytes(png)
            _not_blank(png)
        # the slider moves the hull: a frame is applied without error
        drv.get((outputs["run"] / "report.html").resolve().as_uri())
        moved = drv.execute_async_script(
            """
            const done = arguments[arguments.length - 1];
            const d = document.getElementById('fig-trajectories');
            const before = JSON.stringify(d._fullData.map(t => t.x));
            const name = d._transitionData._frames[0].name;
            Plotly.animate(d, [name], {frame: {duration: 0}, transition: {duration: 0},
                                       mode: 'immediate'})
              .then(() => {
                // a frame carries x and y only: the markers keep their style
                const f = d._fullData.find(t => t.name === 'followers');
                done(JSON.stringify(d._fullData.map(t => t.x)) !== before
                     && f.mode === 'markers' && f.marker.color.length > 0);
              });
            """
        )
        assert moved
        assert not [e for e in drv.get_log("browser") if e.get("level") == "SEVERE"]
    finally:
        drv.quit()


def test_a_diverged_run_exits_3_even_when_its_report_fails(tmp_path, monkeypatch, capsys):
    import fomas.report

    monkeypatch.setattr(fomas.report, "MAX_BYTES", 1000)  # every report is refused
    monkeypatch.setattr(fomas.report.write_report, "__defaults__", (1000,))
    out = tmp_path / "div"
    args = [
        "run",
        "example2",
        "--out",
        str(out),
        "--report",
        "--quiet",
        "--set",
        "simulation.t_end=2",
        "--set",
        "agents.A=[[0.0, 1.0], [400.0, 30.0]]",
    ]
    assert main(args) == 3
    err = capsys.readouterr().err
    assert "run diverged" in err
    assert "above the" in err
    assert (out / "results.nc").exists()
    assert not (out / "report.html").exists()


def test_sweep_report_reads_grid_values_with_commas(tmp_path):
    out = tmp_path / "s"
    grid = "fault.rho={ uniform = [0.5, 1.0] },1.0"
    args = [
        "sweep",
        "platoon",
        "--runs",
        "2",
        "--workers",
        "0",
        "--out",
        str(out),
        "--report",
        "--no-figures",
        "--quiet",
        "--set",
        "simulation.t_end=0.1",
        "--grid",
        grid,
    ]
    assert main(args) == 0
    page = (out / "report.html").read_text(encoding="utf-8")
    table = page[page.index('<table class="compare">') :]
    table = table[: table.index("</table>")]
    rows = table.split("</tr>")[:-1]
    widths = {row.count("<td>") + row.count("<th>") for row in rows}
    assert len(widths) == 1, widths  # every row as wide as the header


def test_report_refusals_say_what_to_do(tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", "example2", "--out", str(out), "--no-bound", *TINY]) == 0
    row = next(p for p in out.iterdir() if (p / "results.nc").exists())
    with pytest.raises(ConfigError, match="one part of the output"):
        write_report(row)
