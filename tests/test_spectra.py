"""TB/T 3352-2014 spectra and the shared frequency grid."""

import numpy as np
import pytest

from pem.case import CaseError, load_case
from pem.spectra import TBT3352, FrequencyGrid, TabulatedSpectrum, frequency_grid, track_spectra


@pytest.mark.parametrize("name, rms_mm", [("profile", 1.220), ("alignment", 0.668), ("cross_level", 0.524)])
def test_rms_over_2_to_200_m(name, rms_mm):
    """docs/paper_corrections.md section 2: regression facts (3 significant figures)."""
    S = TBT3352[name]
    assert np.sqrt(S.variance(1 / 200, 1 / 2)) * 1e3 == pytest.approx(rms_mm, abs=5e-4)


@pytest.mark.parametrize("name", ["profile", "alignment", "cross_level", "gauge"])
def test_continuous_at_breakpoints(name):
    """With the standard's coefficients (not the paper's two transposed ones) the spectra are
    continuous to the rounding of the published 5-digit coefficients and 3-digit breakpoints."""
    S = TBT3352[name]
    for b in S.breaks:
        assert S(b * (1 - 1e-12)) / S(b * (1 + 1e-12)) == pytest.approx(1.0, abs=5e-3)


def test_paper_table4_misprints_would_be_discontinuous():
    """The printed k = 1.9217 (profile 2) and A = 765.33e-6 (alignment 3) open jumps more than
    ten times larger than the standard's values do (docs/paper_corrections.md section 1)."""
    b = 0.0474
    seg3 = 1.9784e-2 / b**1.3643
    jump_printed = abs(3.5588e-3 / b**1.9217 / seg3 - 1)
    jump_standard = abs(3.5588e-3 / b**1.9271 / seg3 - 1)
    assert jump_printed > 10 * jump_standard
    b = 0.1234
    seg2 = 1.1047e-2 / b**1.5354
    assert abs(765.33e-6 / b**2.8171 / seg2 - 1) > 10 * abs(756.33e-6 / b**2.8171 / seg2 - 1)


@pytest.mark.parametrize("spacing", ["log", "uniform", "loglinear"])
def test_grid_integrates_variance(spacing):
    """sigma^2 = sum S(n_k) dn_k converges to the exact integral (midpoint rule, O(N^-2))."""
    S = TBT3352["profile"]
    exact = S.variance(1 / 80, 1.0)
    errs = []
    for N in (100, 200, 400):
        g = FrequencyGrid.make(1 / 80, 1.0, N, spacing, knee=0.2)
        assert g.dn.sum() == pytest.approx(1.0 - 1 / 80, rel=1e-12)
        assert g.band == pytest.approx((1 / 80, 1.0), rel=1e-12)
        errs.append(abs(g.variance(S) / exact - 1))
    assert errs[0] > errs[1] > errs[2]
    if spacing == "log":  # the breakpoint kinks limit the order; the error is tiny anyway
        assert errs[0] < 2e-4
    elif spacing == "loglinear":  # log cells 2.8 times wider at N = 100; still second order
        assert errs[0] < 1e-3 and errs[0] / errs[1] > 3
    else:  # a uniform grid under-resolves the steep low-n end (midpoint rule, O(N^-2))
        assert errs[0] / errs[1] > 3


def test_loglinear_grid_cells():
    """Log-linear cells: equal in log n below the knee, equal in n above it, the same width on
    both sides of the knee (continuous slope of u(n)), midpoints in that coordinate; refined()
    keeps the knee; a knee outside the band is refused."""
    lo, hi, knee, N = 1 / 80, 1.0, 0.2, 300
    g = FrequencyGrid.make(lo, hi, N, "loglinear", knee=knee)
    assert len(g) == N and g.knee == knee
    assert g.band == pytest.approx((lo, hi), rel=1e-12)
    assert g.dn.sum() == pytest.approx(hi - lo, rel=1e-12)
    below, above = g.n < knee, g.n > knee
    edges = np.concatenate([[lo], lo + np.cumsum(g.dn)])
    ratio = edges[1:] / edges[:-1]
    du = np.log(ratio[below][0])
    np.testing.assert_allclose(ratio[below][:-1], np.exp(du), rtol=1e-12)
    np.testing.assert_allclose(g.dn[above][1:], knee * du, rtol=1e-10)  # equal cells of n_c du
    np.testing.assert_allclose(g.n[below][:-1], np.sqrt(edges[:-1] * edges[1:])[below][:-1], rtol=1e-12)
    np.testing.assert_allclose(g.n[above][1:], 0.5 * (edges[:-1] + edges[1:])[above][1:], rtol=1e-12)
    fine = g.refined(4)
    assert len(fine) == 4 * N and fine.knee == knee and fine.band == pytest.approx(g.band, rel=1e-12)
    for bad in (None, lo, 2.0):
        with pytest.raises(ValueError, match="knee"):
            FrequencyGrid.make(lo, hi, N, "loglinear", knee=bad)


def test_case_grid_and_roll_conversion():
    case = load_case("paper")
    g = frequency_grid(case)
    assert len(g) == case["track"]["n_frequencies"]
    assert g.band == pytest.approx((1 / 80, 1.0))
    sp = track_spectra(case)
    g0 = case["vehicle"]["contact_spacing"]
    n = np.array([0.02, 0.2])
    np.testing.assert_allclose(sp["cross_level"](n), TBT3352["cross_level"](n) / g0**2)
    np.testing.assert_allclose(sp["profile"](n), TBT3352["profile"](n))


def test_tabulated_spectrum_from_csv(tmp_path):
    n = np.geomspace(0.01, 2.0, 50)
    S = TBT3352["alignment"](n)
    path = tmp_path / "align.csv"
    path.write_text("n,S\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(n, S)))
    T = TabulatedSpectrum.from_csv(path)
    x = np.geomspace(0.0125, 1.0, 17)
    # log-log interpolation of a piecewise power law is exact within segments
    np.testing.assert_allclose(T(x), TBT3352["alignment"](x), rtol=5e-3)
    with pytest.raises(ValueError, match="outside the table"):
        T(np.array([5.0]))


def test_case_psd_file_replaces_the_standard(tmp_path, monkeypatch):
    n = np.geomspace(0.005, 2.0, 40)
    path = tmp_path / "profile.csv"
    path.write_text("n,S\n" + "".join(f"{float(a)!r},{float(4 * b)!r}\n" for a, b in zip(n, TBT3352['profile'](n))))
    monkeypatch.chdir(tmp_path)
    case = load_case("paper", ["track.profile_psd_file=profile.csv"])
    x = np.array([0.03, 0.3])
    np.testing.assert_allclose(track_spectra(case)["profile"](x), 4 * TBT3352["profile"](x), rtol=5e-3)
    from pem.case import CaseError
    with pytest.raises(CaseError, match="file not found"):
        load_case("paper", ["track.alignment_psd_file=missing.csv"])


GOOD = "n,S\n0.005,1e-2\n0.1,1e-5\n2,1e-8\n"

#: (file content, substrings of the message after the key and the file name)
DAMAGED = [
    ("n,S\n0.005,1e-2\nnan,1e-5\n2,1e-8\n", ["line 3, column 1 (n (1/m))", "nan: must be a finite number > 0"]),
    ("n,S\n-0.005,1e-2\n0.1,1e-5\n2,1e-8\n", ["line 2, column 1", "-0.005: must be a finite number > 0"]),
    ("n,S\n0.005,1e-2\n0.5,1e-5\n0.1,1e-6\n2,1e-8\n", ["line 4, column 1", "0.1 is below n = 0.5",
                                                       "increase strictly"]),
    ("n,S\n0.005,1e-2\n0.1,1e-5\n0.1,1e-5\n2,1e-8\n", ["line 4, column 1", "0.1 repeats n = 0.1",
                                                       "no duplicates"]),
    ("n,S\n0.005,1e-2\n0.1,-1e-5\n2,1e-8\n", ["line 3, column 2 (S (m^2/(1/m)))", "-1e-5: must be a finite"]),
    ("n,S\n0.005,1e-2\n0.1,nan\n2,1e-8\n", ["line 3, column 2", "nan: must be a finite number > 0"]),
    ("n,S\n0.005,1e-2\n0.1,inf\n2,1e-8\n", ["line 3, column 2", "inf: must be a finite number > 0"]),
    ("n,S\n0.005,1e-2\n", ["1 row of data", "at least 2 rows"]),
    ("n,S\n", ["0 rows of data"]),
    ("n,S\n0.005,1e-2\n0.1\n2,1e-8\n", ["line 3: 1 column (0.1)", "expected 2 columns: n (1/m), S"]),
    ("n,S\n0.005,1e-2,7\n2,1e-8\n", ["line 2: 3 columns", "expected 2 columns"]),
    ("n,S\n0.005,1e-2\n0.1,abc\n2,1e-8\n", ["line 3, column 2", "'abc' is not a number"]),
    ("", ["empty file", "header row"]),
    ("# only a comment\n\n", ["empty file"]),
    ("0.005,1e-2\n0.1,1e-5\n2,1e-8\n", ["line 1", "expected a header row"]),
    ("n\n0.005\n2\n", ["line 1: 1 column (n)", "expected a header row"]),
]


@pytest.mark.parametrize("text, parts", DAMAGED, ids=[t.replace("\n", "|")[:40] for t, _ in DAMAGED])
def test_damaged_psd_table_is_one_line_naming_file_and_place(text, parts, tmp_path, monkeypatch):
    (tmp_path / "psd.csv").write_text(text, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    case = load_case("paper", ["track.profile_psd_file=psd.csv"])  # the file exists
    with pytest.raises(CaseError) as info:
        track_spectra(case)
    msg = str(info.value)
    assert msg.startswith('track.profile_psd_file = "psd.csv": ') and "\n" not in msg, msg
    for part in parts:
        assert part in msg, (part, msg)


def test_psd_table_not_text_or_not_covering_the_band(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bin.csv").write_bytes(b"n,S\n\xff\xfe0.1,1\n")
    (tmp_path / "narrow.csv").write_text("n,S\n0.05,1e-4\n0.5,1e-6\n", encoding="utf-8")
    with pytest.raises(CaseError, match=r'^track\.alignment_psd_file = "bin\.csv": not UTF-8 text'):
        track_spectra(load_case("paper", ["track.alignment_psd_file=bin.csv"]))
    with pytest.raises(CaseError, match=r'^track\.cross_level_psd_file = "narrow\.csv": the table covers '
                                        r'n = 0\.05 to 0\.5 1/m; the case\'s band needs 0\.0125 to 1 1/m'):
        track_spectra(load_case("paper", ["track.cross_level_psd_file=narrow.csv"]))
    # the same table is enough for a band inside it
    case = load_case("paper", ["track.cross_level_psd_file=narrow.csv", "track.wavelength_max=20",
                               "track.wavelength_min=2.5", "track.wavelength_knee=5"])
    assert track_spectra(case, roll=False)["cross_level"](np.array([0.1])) > 0


def test_psd_table_with_comments_and_blank_lines(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("# measured, line 7\n\nn,S\n0.005,1e-2\n\n# a note\n2,1e-8\n", encoding="utf-8")
    T = TabulatedSpectrum.from_csv(path)
    np.testing.assert_array_equal(T.n, [0.005, 2.0])
    with pytest.raises(CaseError, match=r"^'.*x\.csv': cannot read"):
        TabulatedSpectrum.from_csv(tmp_path / "x.csv")
