"""A design outside the paper's family through every command: a mixed consist (a power car, a
trailer, a power car) on a girder continuous over two unequal spans. The report, the speed sweep
and the safety gate run on it and name its cars, its wheelsets and its spans."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from pem.case import car_centres, load_case, span_layout
from reliability.safety import safety_check
from reliability.sweep import resonance_speeds, run_sweep

POWER = ('name = "power car"\ncount = 1\ncar_body_mass = 52000.0\ncar_body_pitch_inertia = 2.6e6\n'
         'car_length = 27.0\n')
CASE = f"""[bridge]
span_lengths = [24.0, 32.0]
continuity = "continuous"

[track]
n_frequencies = 40

[analysis]
approach_length = 5.0

[[train.vehicles]]
{POWER}
[[train.vehicles]]
name = "trailer"
count = 1

[[train.vehicles]]
{POWER}"""


@pytest.fixture(scope="module")
def case_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("design") / "design.toml"
    path.write_text(CASE, encoding="utf-8")
    return path


def test_the_design_is_what_its_file_says(case_file):
    case = load_case(str(case_file))
    assert case["train"]["n_cars"] == 3 and car_centres(case) == [0.0, 26.0, 52.0]
    assert span_layout(case).girders == (2,) and span_layout(case).spans == (24.0, 32.0)


@pytest.mark.slow
def test_report_runs_on_the_design(case_file, tmp_path):
    """pemvbi report at one speed: every table is written, with a row for each of the 12
    wheelsets and the deck rows of both spans."""
    out = tmp_path / "report"
    r = subprocess.run([sys.executable, "-m", "reliability.cli", "report", "--case", str(case_file), "--speeds", "300",
                        "--samples", "16", "--seed", "3", "--jobs", "2", "--out", str(out)],
                       capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr
    for name in ("index.html", "table6.csv", "exceedance.csv", "first_passage.csv", "gates.csv", "verdict.csv"):
        assert (out / name).stat().st_size > 0, name
    fp = pd.read_csv(out / "first_passage.csv")
    assert set(fp["wheelset"].dropna().astype(int)) >= set(range(1, 13))
    deck = fp[(fp["factor"] == "deck_acceleration") & (fp["scope"] == "each")]
    assert sorted(deck["span"].astype(int)) == [1, 2]
    agreement = pd.read_csv(out / "agreement.csv")
    assert {"span1_deck_acc_z", "span2_deck_acc_z"} <= set(agreement["output"])
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "2 spans of 24, 32 m, one continuous girder" in page
    assert "3 (1 power car of 27 m, 1 trailer of 25 m, 1 power car of 27 m)" in page


@pytest.mark.slow
def test_sweep_and_safety_gate_run_on_the_design(case_file, tmp_path):
    """The sweep at two speeds marks the resonance speeds of both car lengths (25 and 27 m), and
    the safety gate names the governing factor, speed and wheelset among the 12."""
    case = load_case(str(case_file))
    summary = run_sweep(case, [250, 300], tmp_path / "sweep", n_jobs=1, progress=False)
    assert sorted(set(np.round(summary["speed"] * 3.6, 6))) == [250.0, 300.0]
    assert (tmp_path / "sweep" / "sweep.png").stat().st_size > 0
    assert {d for _, _, d in resonance_speeds(case, [20, 400])} == {25.0, 27.0}
    worst = safety_check(case, [300], n_jobs=1).first_passage_max()
    assert 0.0 <= float(worst) <= 1.0 and 1 <= int(worst.row["wheelset"]) <= 12, worst.explain()
