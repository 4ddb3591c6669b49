"""The report command on a small case: every file, figures with data, links that resolve."""

import json
import shutil
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from cases import cli_sets, small
from pages import numbers, page_tables
import montecarlo
import pem
from montecarlo.runner import run_mc
import reliability
from pem.case import ParameterError, load_case
from pem.pseudo_excitation import run_pem
from reliability import findings, plots
from reliability.comparison import analyse, history_outputs_for
from reliability.factors import factor_limits

SMALL = small(60)
SETS = cli_sets(SMALL)


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    cmd = [sys.executable, "-m", "reliability.cli", "report", *SETS, "--speeds", "250", "350", "--samples", "32",
           "--seed", "4", "--jobs", "2", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return out


@pytest.mark.slow
def test_report_writes_every_file(report_dir):
    for name in ("index.html", "provenance.json", "table6.csv", "exceedance.csv", "first_passage.csv",
                 "agreement.csv", "gates.csv", "envelopes.csv", "verdict.csv", "findings.csv"):
        assert (report_dir / name).stat().st_size > 0, name
    for v in ("v250", "v350"):
        for name in ("pem.nc", "pem_stats.csv", "mc.nc", "mc_stats.csv", "mc/manifest.json"):
            assert (report_dir / v / name).is_file(), (v, name)
    t6 = pd.read_csv(report_dir / "table6.csv")
    assert {"speed", "factor", "bin", "lower", "upper", "expected", "observed"} <= set(t6.columns)
    assert sorted(set(np.round(t6["speed"] * 3.6, 6))) == [250.0, 350.0]
    assert len(t6) == 2 * 5 * 10
    ex = pd.read_csv(report_dir / "exceedance.csv")
    assert {"speed", "factor", "wheelset", "limit", "probability"} <= set(ex.columns)
    assert ((ex["probability"] >= 0) & (ex["probability"] <= 1)).all()
    ag = pd.read_csv(report_dir / "agreement.csv")
    assert {"speed", "output", "max_rel_std_diff", "frac_in_chi2_band"} <= set(ag.columns)
    # figures: 4-11 (8), 12-15 (4), Table 6 per speed (2), envelopes (5), maxima per speed (2),
    # exceedance (1)
    pngs = sorted((report_dir / "figures").glob("*.png"))
    assert len(pngs) == 22, [p.name for p in pngs]
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000, p.name


@pytest.mark.slow
def test_html_references_only_existing_files(report_dir):
    text = (report_dir / "index.html").read_text()
    refs = re.findall(r"(?:src|href)='([^']+)'", text)
    assert len(refs) >= 20
    for ref in refs:
        assert not ref.startswith(("http:", "https:", "//")), ref  # opens offline
        assert (report_dir / ref).is_file(), ref
    assert "<script" not in text
    for needle in ("Provenance", "Table 6", "Three-sigma", "Accuracy gates", "TB 10621-2014"):
        assert needle in text


@pytest.mark.slow
def test_page_opens_with_the_verdict_of_each_speed(report_dir):
    """verdict.csv: per speed the governing factor is the one of largest utilisation (99.85 %
    extreme value over its limit) in first_passage.csv, the limits hold exactly when no factor's
    utilisation exceeds 1, and PEM and MC agree exactly when every gate passes; the page's first
    section says so, in engineering units."""
    v = pd.read_csv(report_dir / "verdict.csv")
    fp = pd.read_csv(report_dir / "first_passage.csv")
    gates = pd.read_csv(report_dir / "gates.csv")
    table6 = pd.read_csv(report_dir / "table6.csv")
    assert sorted(np.round(v["speed"] * 3.6, 6)) == [250.0, 350.0]
    for _, r in v.iterrows():
        worst = fp[(fp["scope"] == "max") & np.isclose(fp["speed"], r["speed"])]
        u = worst["extreme_value"] / worst["limit"]
        assert r["governing"] == worst.loc[u.idxmax(), "factor"]
        assert np.isclose(r["utilisation"], u.max(), rtol=1e-12)
        assert bool(r["limits_hold"]) == bool((u <= 1).all())
        g = gates[np.isclose(gates["speed"], r["speed"])]
        t6 = table6[np.isclose(table6["speed"], r["speed"])]
        assert bool(r["pem_mc_agree"]) == bool(g["passed"].all() and t6["passed"].all())
    text = (report_dir / "index.html").read_text()
    assert text.index("<h2>Verdict</h2>") < text.index("<h2>Provenance</h2>") < text.index("<h2>Figures</h2>")
    verdict = text.split("<h2>Verdict</h2>", 1)[1].split("<h2>", 1)[0]
    assert "250 km/h" in verdict and "350 km/h" in verdict and "governed by the" in verdict
    assert "limits hold" in verdict or "LIMIT EXCEEDED" in verdict
    assert "kN" in text.split("<h2>Probability of exceeding the limits</h2>", 1)[1].split("<h2>", 1)[0]


@pytest.mark.slow
def test_page_tables_in_engineering_units(report_dir):
    """The page's tables show kN, mm, m/s² and km/h, each named in the header or, where the rows
    differ, in a column ``unit``; the CSV files beside them stay SI. The lateral axle force's
    limit is SI / 1000 of first_passage.csv's on the page (and that one is the case's limit in
    N), a mid-span displacement's σ is SI x 1000 in the agreement table. Power check: the
    same comparisons with the scale 1 fail."""
    case = load_case("paper", SMALL)
    text = (report_dir / "index.html").read_text()
    fp = pd.read_csv(report_dir / "first_passage.csv")
    fp = fp[fp["scope"] == "max"]
    assert np.isclose(fp["speed"], 250 / 3.6).any()  # m/s in the CSV
    fay = fp[fp["factor"] == "lateral_axle_force"]
    np.testing.assert_allclose(fay["limit"], factor_limits(case)["lateral_axle_force"], rtol=1e-12)  # N
    assert (fay["limit"] > 1e4).all()
    (page,) = page_tables(text, "First passage over the crossing and extreme values")
    assert {"speed [km/h]", "unit", "limit", "extreme_value"} <= set(page.columns)
    assert sorted(set(numbers(page["speed [km/h]"]))) == [250.0, 350.0]
    units = dict(zip(page["factor"], page["unit"]))
    assert units == {"derailment_coefficient": "-", "wheel_unloading_rate": "-", "lateral_axle_force": "kN",
                     "car_body_acc_vertical": "m/s²", "car_body_acc_lateral": "m/s²", "deck_acceleration": "m/s²"}

    def shown_as(page_rows, csv_rows, column, scale):
        """The page's column is the CSV's times ``scale``, to the page's four digits."""
        return np.allclose(numbers(page_rows[column]), scale * csv_rows[column].to_numpy(), rtol=1e-3)

    page_fay = page[page["factor"] == "lateral_axle_force"]
    for column in ("limit", "extreme_value"):
        assert shown_as(page_fay, fay, column, 1e-3) and not shown_as(page_fay, fay, column, 1.0)
    dr_page, dr = page[page["factor"] == "derailment_coefficient"], fp[fp["factor"] == "derailment_coefficient"]
    assert shown_as(dr_page, dr, "extreme_value", 1.0)  # dimensionless, as it is
    # agreement: one output a row, each in its own unit
    ag = pd.read_csv(report_dir / "agreement.csv")
    (page,) = page_tables(text, "PEM against Monte Carlo")[:1]
    assert {"speed [km/h]", "unit", "pem_std_max", "mc_std_max", "max_rel_std_diff"} <= set(page.columns)
    for output, si_unit, unit, scale in (("bridge_disp_z", "m", "mm", 1e3), ("ws1_force_y", "N", "kN", 1e-3),
                                         ("car1_acc_z", "m s-2", "m/s²", 1.0)):
        csv_rows, page_rows = ag[ag["output"] == output], page[page["output"] == output]
        assert len(page_rows) == 2 and (csv_rows["units"] == si_unit).all()
        assert (page_rows["unit"] == unit).all()
        for column in ("pem_std_max", "mc_std_max"):
            assert shown_as(page_rows, csv_rows, column, scale)
            assert scale == 1.0 or not shown_as(page_rows, csv_rows, column, 1.0)
        assert shown_as(page_rows, csv_rows, "max_rel_std_diff", 1.0)  # a ratio stays one
    # the exceedance table names the time's unit, the envelopes' the speed's
    (page,) = page_tables(text, "Probability of exceeding the limits")
    assert {"speed [km/h]", "unit", "time [s]"} <= set(page.columns) and "time" not in page.columns
    assert "speed [km/h]" in page_tables(text, "Three-sigma envelopes")[0].columns


@pytest.mark.slow
def test_page_shows_the_paper_findings_beside_each_speeds_readings(report_dir):
    """The section "The paper's findings": per speed one table, a row per statement output, each
    reading's dominant frequency as findings.csv has it, "reproduced by" naming exactly the
    readings whose frequency lies in the band, the paper's words on each statement's first row.
    findings.csv equals reliability.findings on the run's own results (read back from pem.nc and
    mc.nc). Power check: a frequency shifted 10 % does not match."""
    df = pd.read_csv(report_dir / "findings.csv", keep_default_na=False, na_values=[""])
    text = (report_dir / "index.html").read_text()
    tables = page_tables(text, "The paper's findings")
    assert len(tables) == 2 and sorted(set(df["speed"] * 3.6)) == pytest.approx([250, 350])
    quotes = {s.key: s.quote for s in findings.STATEMENTS}
    for table, (speed, rows) in zip(tables, df.groupby("speed", sort=True)):
        outputs = list(dict.fromkeys(rows["output"]))
        assert table["output"].tolist() == outputs
        for _, line in table.iterrows():
            mine = rows[rows["output"] == line["output"]].set_index("reading")
            for reading in findings.READINGS:
                shown = numbers(line[[f"{reading} [Hz]"]])[0]
                np.testing.assert_allclose(shown, mine.loc[reading, "dominant_hz"], rtol=5e-3)
                assert not np.isclose(shown, 1.1 * mine.loc[reading, "dominant_hz"], rtol=5e-3)
            inside = [r for r in findings.READINGS
                      if mine.loc[r, "band_lo_hz"] <= mine.loc[r, "dominant_hz"] <= mine.loc[r, "band_hi_hz"]]
            assert line["reproduced by"] == (", ".join(inside) or "none")
        first = table.drop_duplicates("band [Hz]")
        assert set(first["the paper"].str.strip("“”")) <= set(quotes.values())
    # the table is the module's, on the results the report wrote
    v350 = report_dir / "v350"
    res, mc = pem.PEMResult.load(v350 / "pem.nc"), montecarlo.MCResult.load(v350 / "mc.nc")
    again = findings.dominant_frequencies(res.case, res, mc)
    mine = df[np.isclose(df["speed"], 350 / 3.6)].reset_index(drop=True)
    np.testing.assert_allclose(mine["dominant_hz"], again["dominant_hz"], rtol=1e-9)
    assert mine["reading"].tolist() == again["reading"].tolist()


@pytest.mark.slow
def test_resume_reuses_finished_runs(report_dir):
    cmd = [sys.executable, "-m", "reliability.cli", "report", *SETS, "--speeds", "250", "350", "--samples", "32",
           "--seed", "4", "--jobs", "2", "--out", str(report_dir), "--resume"]
    before = (report_dir / "table6.csv").read_text()
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (report_dir / "table6.csv").read_text() == before
    prov = json.loads((report_dir / "provenance.json").read_text())
    for v in ("250 km/h", "350 km/h"):
        assert prov["timings_s"][v]["pem_loaded"] is True
        assert prov["timings_s"][v]["mc_batches_computed"] == 0


@pytest.mark.slow
def test_every_figure_has_data():
    case = load_case("paper", SMALL)
    pem = run_pem(case)
    mc = run_mc(case, 16, seed=1, history_outputs=history_outputs_for(case))
    a = analyse(case, pem, mc)
    figs = [
        plots.plot_statistics(pem, mc, ["bridge_disp_z", "car1_acc_z", "ws1_force_y"], "std"),
        plots.plot_psd(pem, ["bridge_acc_z", "ws1_force_z_left"]),
        plots.plot_table6(a.table6),
        plots.plot_envelopes([a.envelopes[("derailment_coefficient", "left")]], [350], "DR"),
    ]
    for fig in figs + [plots.plot_exceedance([a])]:
        for ax in fig.axes:
            if ax.get_label() == "<colorbar>":
                continue
            data = [np.asarray(ln.get_ydata(), float) for ln in ax.lines]
            data += [np.ravel(c.get_array()).astype(float) for c in ax.collections if c.get_array() is not None]
            data += [np.ravel(im.get_array()).astype(float) for im in ax.images]
            data += [np.array([p.get_height() for p in ax.patches], float)] if ax.patches else []
            assert data and all(d.size > 1 and np.isfinite(d).all() for d in data), ax.get_title()
            if fig not in figs:
                continue  # exceedance probabilities may be ~0 throughout (flat at the floor)
            assert any(np.ptp(d) > 0 for d in data), ax.get_title()


@pytest.mark.parametrize("spacing", ["log", "uniform", "loglinear"])
def test_psd_map_cells_are_the_grid_cells(spacing):
    """The PSD map is an image whose pixels are the grid's cells: its frequency axis is the
    grid's coordinate (log10 f, f, or the log-linear u(f)) with the band's edges at the ends,
    labelled in Hz."""
    from pem.spectra import loglinear_coordinate

    pem = run_pem(load_case("paper", SMALL + [f"track.frequency_spacing={spacing}"]))
    fig = plots.plot_psd(pem, ["ws1_force_z_left"])
    (im,) = fig.axes[0].images
    lo, hi = (pem.speed * b for b in pem.grid.band)  # Hz
    y0, y1 = im.get_extent()[2:]
    if spacing == "uniform":
        np.testing.assert_allclose([y0, y1], [lo, hi], rtol=1e-12)
    else:
        inv = (lambda y: 10.0**y) if spacing == "log" else loglinear_coordinate(pem.grid.knee * pem.speed)[1]
        np.testing.assert_allclose([inv(y0), inv(y1)], [lo, hi], rtol=1e-12)
        fig.canvas.draw()
        labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
        assert labels and all(lo <= float(x) <= hi for x in labels)
        # each labelled tick sits where its frequency is on the axis
        for tick, text in zip(fig.axes[0].get_yticks(), labels):
            assert float(inv(tick)) == pytest.approx(float(text), rel=2e-3)
    assert im.get_array().shape[0] == len(pem.grid)


@pytest.mark.parametrize("args, needle", [
    (["--speeds", "0"], "must be a finite number > 0"),
    pytest.param(["--speeds", "5000"], "analysis.speed_kmh = 5000.0: must be in [1, 600] (km/h)",
                 marks=pytest.mark.slow),
    pytest.param(["--speeds", "500"], "analysis.dt", marks=pytest.mark.slow),
    pytest.param(["--samples", "1"], "--samples 1", marks=pytest.mark.slow),
    pytest.param(["--speeds", "300", "300"], "distinct", marks=pytest.mark.slow),
    (["--speeds", "300", "--set", "outputs.span=2", "--set", "analysis.duration=0.3"],
     "analysis.duration = 0.3, outputs.span = 2: the findings read the response while the train is on the "
     "reported span 2, which the first wheelset reaches at 0.452 s, and the run ends at 0.3 s"),
])
def test_report_bad_input(tmp_path, args, needle):
    r = subprocess.run([sys.executable, "-m", "reliability.cli", "report", *SETS, *args, "--out", str(tmp_path / "x")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert needle in lines[-1] and "Traceback" not in r.stderr
    assert sum("error:" in ln for ln in lines) == 1  # one error line (after argparse's usage, if any)
    assert not (tmp_path / "x" / "index.html").exists()


@pytest.mark.slow
def test_error_estimate_added_to_a_finished_report(report_dir):
    """``--error-estimate`` on a finished report (run last: it adds to the folder): each speed's
    pem.nc gains the estimate while the PEM and the Monte Carlo batches are read back; errors.csv,
    the HTML table and the figures' captions show it."""
    text = (report_dir / "index.html").read_text()
    assert "Discretisation error of the PEM" in text and "Not estimated" in text
    cmd = [sys.executable, "-m", "reliability.cli", "report", *SETS, "--speeds", "250", "350", "--samples", "32",
           "--seed", "4", "--jobs", "2", "--out", str(report_dir), "--resume", "--error-estimate"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    er = pd.read_csv(report_dir / "errors.csv")
    assert {"speed", "output", "std_error", "std_error_time", "std_error_grid", "mean_error", "flagged"} <= set(er.columns)
    assert sorted(set(np.round(er["speed"] * 3.6, 6))) == [250.0, 350.0]
    assert (er[["std_error", "std_error_time", "std_error_grid", "mean_error"]] >= 0).all().all()
    assert (er["std_error"] <= er["std_error_time"] + er["std_error_grid"] + 1e-15).all()
    text = (report_dir / "index.html").read_text()
    assert "Not estimated" not in text and "errors.csv" in text
    assert len(re.findall(r"estimated discretisation error of the PEM: σ [0-9.]+ %, mean [0-9.]+ %", text)) >= 8
    prov = json.loads((report_dir / "provenance.json").read_text())
    for v, folder in (("250 km/h", "v250"), ("350 km/h", "v350")):
        assert prov["timings_s"][v]["pem_loaded"] is True and prov["timings_s"][v]["mc_batches_computed"] == 0
        assert not (report_dir / folder / "error_estimate").exists()


@pytest.mark.parametrize("knee_hz", [None, 5.0, 30.0])
def test_frequency_ticks_are_readable(knee_hz):
    """The PSD maps' labelled frequencies keep plots.TICK_GAP of the axis between them on a log
    axis and on the log-linear grid's axis (logarithmic below the knee, linear above), mark both
    parts, and every other 1..9 x 10^d is a minor tick."""
    from pem.spectra import loglinear_coordinate

    coord = np.log10 if knee_hz is None else loglinear_coordinate(knee_hz)[0]
    f_lo, f_hi = 0.45, 120.0
    major, minor = plots.frequency_ticks(f_lo, f_hi, coord)
    y = np.sort([float(coord(f)) for f in major])
    assert len(major) >= 4 and np.diff(y).min() >= plots.TICK_GAP * float(coord(f_hi) - coord(f_lo)) - 1e-12
    assert sorted(major + minor) == sorted(k * 10.0**d for d in range(-1, 3) for k in range(1, 10)
                                           if f_lo <= k * 10.0**d <= f_hi)
    assert 1.0 in major and 100.0 in major
    if knee_hz is not None:  # labels on the linear part too
        assert sum(f > knee_hz for f in major) >= 2


@pytest.mark.slow
def test_write_report_of_analyses_made_before(tmp_path):
    """reliability.write_report: the page, the tables and the figures of analyses made in
    Python, one per speed, without running anything; speeds must be distinct."""
    analyses = []
    for v in (250.0, 350.0):
        case = load_case("paper", [*SMALL, f"analysis.speed_kmh={v}"])
        mc = run_mc(case, 16, seed=2, history_outputs=history_outputs_for(case))
        analyses.append(reliability.analyse(case, run_pem(case), mc))
    rep = reliability.write_report(analyses, tmp_path / "w", case_name="small")
    assert [a.speed_kmh for a in rep.analyses] == [250.0, 350.0]
    text = (tmp_path / "w" / "index.html").read_text()
    assert "<h2>Verdict</h2>" in text and "16 samples per speed, seed 2" in text
    for ref in re.findall(r"src='([^']+)'", text):
        assert (tmp_path / "w" / ref).is_file(), ref
    assert len(pd.read_csv(tmp_path / "w" / "verdict.csv")) == 2
    assert len(list((tmp_path / "w" / "figures").glob("*.png"))) == 22
    with pytest.raises(ParameterError, match="analyses = 250 km/h 250 km/h: speeds must be distinct"):
        reliability.write_report([analyses[0], analyses[0]], tmp_path / "x")


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
BROWSER_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files",
                 "--enable-logging=stderr", "--log-level=0", "--virtual-time-budget=20000"]
#: A page that loads the report in a frame and records how many of its images loaded.
IMAGE_PROBE = """<!DOCTYPE html><html><body><iframe id="f" src="{src}"></iframe><script>
document.getElementById("f").addEventListener("load", () => {{
  const doc = document.getElementById("f").contentDocument;
  const imgs = Array.from(doc.images);
  const ok = imgs.filter(i => i.complete && i.naturalWidth > 0).length;
  document.body.setAttribute("data-images", imgs.length + " " + ok);
}});
</script></body></html>"""


def browse(page, *extra):
    """Chromium, headless, on ``page``: (the DOM after loading, its console messages)."""
    r = subprocess.run([CHROMIUM, *BROWSER_FLAGS, *extra, "--dump-dom", page.as_uri()], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout, [ln for ln in r.stderr.splitlines() if ":CONSOLE" in ln]


@pytest.mark.skipif(CHROMIUM is None, reason="needs Chromium (.ci/run installs Debian's chromium)")
@pytest.mark.slow
def test_report_renders_in_a_headless_browser(report_dir, tmp_path):
    """The page in a real browser: it renders with its title, every image loads, the console
    stays silent, and a screenshot is taken. Power checks: a missing image and a script error
    are caught by the same probes."""
    dom, console = browse(report_dir / "index.html")
    assert "<h2>Verdict</h2>" in dom and console == []
    probe = report_dir / "probe.html"
    probe.write_text(IMAGE_PROBE.format(src="index.html"))
    n, ok = map(int, re.search(r'data-images="(\d+) (\d+)"', browse(probe)[0]).groups())
    assert n == ok == 22
    shot = tmp_path / "report.png"
    browse(report_dir / "index.html", f"--screenshot={shot}", "--window-size=1200,1400")
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 20_000
    # power checks on a copy: one image missing, one script error
    bad = tmp_path / "bad"
    shutil.copytree(report_dir, bad, ignore=shutil.ignore_patterns("v*"))
    next((bad / "figures").glob("*.png")).unlink()
    (bad / "probe.html").write_text(IMAGE_PROBE.format(src="index.html"))
    n, ok = map(int, re.search(r'data-images="(\d+) (\d+)"', browse(bad / "probe.html")[0]).groups())
    assert (n, ok) == (22, 21)
    (bad / "error.html").write_text("<html><body><script>undefinedFunction();</script></body></html>")
    assert any("undefinedFunction" in ln for ln in browse(bad / "error.html")[1])
