"""pem.bridges.modal_file: the built-in bridge written to a modal file and read back is the same
bridge; a bad file is refused with one line naming the file, the variable and what is allowed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import pem
from reliability import cli
from pem.bridges import modal_file
from pem.bridges.modal_file import content_hash, modal_dataset, read_modal_file, write_modal_file
from pem.case import CaseError
from pem.deck_line import DeckLine
from pem.model import case_bridge
from reliability.commands import run_bridge_export

from cases import cli_sets, small


@pytest.fixture(scope="module")
def paper():
    case = pem.load_case("paper", small(16))
    return case, case_bridge(case)


@pytest.fixture(scope="module")
def written(paper, tmp_path_factory):
    case, bridge = paper
    path = tmp_path_factory.mktemp("modal") / "bridge_modes.nc"
    write_modal_file(path, bridge, name="paper bridge", source="pemvbi FE", source_hash="abc")
    return path


def _read(path, bridge):
    return read_modal_file(path, eccentricity=bridge.parameters.eccentricity,
                           track_height=bridge.parameters.track_height)


def test_round_trip_is_the_built_in_bridge(paper, written):
    """Frequencies, damping, bearings and every shape along the deck (stations, between them,
    across the joints, outside the deck) equal the built-in bridge's: the stations are its deck
    nodes with all six components, so the deck line is the same piecewise cubic."""
    _, bridge = paper
    back = _read(written, bridge)
    assert isinstance(back, pem.bridge.ModalBridge)
    np.testing.assert_array_equal(back.frequencies_hz, bridge.frequencies_hz)
    np.testing.assert_allclose(back.damping, bridge.damping, rtol=1e-14)
    np.testing.assert_array_equal(back.bearings(), bridge.bearings())
    assert (back.deck_start, back.deck_end) == (bridge.deck_start, bridge.deck_end)
    x = np.linspace(bridge.deck_start - 2.0, bridge.deck_end + 2.0, 7919)
    x = np.concatenate([x, bridge.bearings(), bridge.deck.x])
    np.testing.assert_array_equal(back.track_shapes(x), bridge.track_shapes(x))
    np.testing.assert_array_equal(back.section_shapes(x), bridge.section_shapes(x))
    for span in range(1, back.n_spans + 1):
        assert back.midspan(span) == pytest.approx(bridge.midspan(span), abs=1e-12)
    assert back.descriptions == bridge.descriptions
    for cls in ("span_vertical", "span_lateral", "span_torsion"):
        np.testing.assert_array_equal(back.modes_of_class(cls), bridge.modes_of_class(cls))
    assert (back.name, back.source, back.source_hash) == ("paper bridge", "pemvbi FE", "abc")


def test_slopes_estimated_without_rotations_converge_at_second_order(paper):
    """Without ry and rz the slopes come from uz and uy by second-order differences: on a
    station grid refined by 2 the shape error along the deck falls by more than 3."""
    _, bridge = paper
    errors = []
    for step in (4, 2):
        ds = modal_dataset(bridge, name="coarse")
        keep = np.zeros(ds.sizes["station"], bool)
        for k in np.unique(ds["piece"].values):
            idx = np.flatnonzero(ds["piece"].values == k)
            keep[idx[::step]] = True
            keep[idx[-1]] = True
        ds = ds.isel(station=keep).drop_vars(["ry", "rz"])
        ds.attrs["content_hash"] = content_hash(ds)
        back = modal_file.bridge_from_dataset(ds, eccentricity=bridge.parameters.eccentricity,
                                              track_height=bridge.parameters.track_height)
        x = np.linspace(bridge.deck_start, bridge.deck_end, 4001)
        ref, got = bridge.section_shapes(x), back.section_shapes(x)
        errors.append(max(np.abs(got[c] - ref[c]).max() / np.abs(ref[c]).max() for c in (1, 2)))  # uy, uz
    assert errors[1] < errors[0] / 3, errors


def test_deck_line_interpolates_a_cubic_exactly():
    """A cubic with its slopes at the stations is reproduced between them (Hermite), a joint is
    linear between the two pieces' end values, and the deck is zero outside."""
    x = np.array([0.0, 1.0, 3.0, 3.5, 5.0])
    piece = np.array([0, 0, 0, 1, 1])
    u = lambda s: 0.2 * s**3 - s**2 + 0.5 * s + 1.0
    du = lambda s: 0.6 * s**2 - 2 * s + 0.5
    shapes = np.zeros((5, 6, 1))
    shapes[:, 2, 0], shapes[:, 4, 0] = u(x), -du(x)          # uz, ry = -duz/dx
    line = DeckLine.from_stations(x, piece, shapes)
    s = np.linspace(0.0, 3.0, 31)
    np.testing.assert_allclose(line.section_shapes(s)[2, :, 0], u(s), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(line.section_shapes(s)[4, :, 0], -du(s), rtol=1e-12, atol=1e-12)
    mid = line.section_shapes([3.25])[2, 0, 0]
    assert mid == pytest.approx(0.5 * (u(3.0) + u(3.5)), rel=1e-14)
    assert not np.any(line.section_shapes([-0.1, 5.1]))


def _with_rail(bridge, rail):
    """The modal dataset of ``bridge`` with ``uy_rail`` = rail(uy, rx) at its stations."""
    deck = bridge.deck
    uy, rx = deck.shapes[:, 1, :], deck.shapes[:, 3, :]
    return modal_file.dataset_of_arrays(
        frequency=bridge.frequencies_hz, damping_ratio=bridge.damping_ratios, x=deck.x, piece=deck.piece,
        shapes=deck.shapes, bearings=np.asarray(bridge.bearings()).reshape(-1, 2), name="rail",
        rail=rail(uy, rx))


def test_rail_lateral_replaces_uy_minus_h_rx(paper):
    """uy_rail = uy - h' rx at the stations: the track's lateral is the section's with the
    rail-top height h', whatever the case's height h (to round-off), and the other two rows are
    unchanged; a rail offset d at the stations is the lateral's difference there, and halfway
    between two stations the mean of theirs (linear between stations)."""
    _, bridge = paper
    h, h_rail = bridge.parameters.track_height, 0.7
    e = bridge.parameters.eccentricity
    x = np.linspace(bridge.deck_start - 1.0, bridge.deck_end + 1.0, 4001)
    x = np.concatenate([x, bridge.deck.x])
    rail = modal_file.bridge_from_dataset(_with_rail(bridge, lambda uy, rx: uy - h_rail * rx),
                                          eccentricity=e, track_height=h)
    ref = bridge.deck.track_shapes(x, e, h_rail)
    scale = np.abs(ref).max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(rail.track_shapes(x), ref, rtol=0, atol=1e-13 * scale.max())
    rng = np.random.default_rng(np.random.SeedSequence(5))
    d = rng.standard_normal(bridge.deck.shapes[:, 1, :].shape) * 1e-4
    shifted = modal_file.bridge_from_dataset(_with_rail(bridge, lambda uy, rx: uy - h * rx + d),
                                             eccentricity=e, track_height=h)
    base = bridge.track_shapes(bridge.deck.x)
    at = shifted.track_shapes(bridge.deck.x)
    # a joint's two stations are one point where the pieces meet without a gap: the later one wins
    keep = np.r_[np.diff(bridge.deck.x) > 0, True]
    np.testing.assert_allclose((at - base)[1][keep], d[keep], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(at[[0, 2]], base[[0, 2]])
    xs, same = bridge.deck.x, bridge.deck.piece[1:] == bridge.deck.piece[:-1]
    mid = 0.5 * (xs[:-1] + xs[1:])[same]
    diff = shifted.track_shapes(mid)[1] - bridge.track_shapes(mid)[1]
    np.testing.assert_allclose(diff, 0.5 * (d[:-1] + d[1:])[same], rtol=0, atol=1e-15)


def test_rail_lateral_survives_the_file_and_the_cutoff(paper, tmp_path):
    """Written and read back, and below a cut-off, the rail-top lateral is the one given."""
    _, bridge = paper
    ds = _with_rail(bridge, lambda uy, rx: uy - 0.7 * rx)
    path = tmp_path / "rail.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    back = _read(path, bridge)
    np.testing.assert_array_equal(back.deck.rail, ds["uy_rail"].values.T)
    low = back.below(40.0)
    np.testing.assert_array_equal(low.deck.rail, back.deck.rail[:, back.frequencies_hz < 40.0])
    again = modal_dataset(back, name="again")
    np.testing.assert_array_equal(again["uy_rail"].values, ds["uy_rail"].values)


def _broken(ds, change):
    ds = ds.copy(deep=True)
    change(ds)
    if "content_hash" not in getattr(change, "keep", ()):
        ds.attrs["content_hash"] = content_hash(ds)
    return ds


def _set(name, index, value):
    def change(ds):
        v = ds[name].values.copy()
        v[index] = value
        ds[name].values = v
    return change


def _attr(name, value):
    def change(ds):
        ds[name].attrs["units"] = value
    return change


def _drop(name):
    return lambda ds: ds.__delitem__(name)


def _tamper(ds):
    ds["uz"].values = ds["uz"].values * (1 + 1e-9)


_tamper.keep = ("content_hash",)


@pytest.mark.parametrize("change, needle", [
    (_drop("uz"), "variable uz missing"),
    (_attr("uz", "m"), "variable uz in units 'm': must be 'm kg-1/2'"),
    (_attr("frequency", "rad/s"), "variable frequency in units 'rad/s': must be 'Hz'"),
    (_set("uy", (0, 3), np.nan), "variable uy has values that are not finite"),
    (_set("frequency", 1, 0.5), "variable frequency: must be > 0 and ascending"),
    (_set("damping_ratio", 2, -0.01), "variable damping_ratio = -0.01 at mode 2: must be in [0, 1)"),
    (_set("x", 3, -1.0), "variable x: stations must increase"),
    (_set("piece", -1, 7), "variable piece: must be integers 0, 1, ..."),
    (_set("bearings", (0, 0), -50.0), "variable bearings: each span's two bearings must lie on the deck"),
    (_tamper, "attribute content_hash does not match"),
    (lambda ds: ds.attrs.update(format_version=1.7), "attribute format_version = 1.7: must be the integer 1"),
    (lambda ds: ds.attrs.update(format="other"), "attribute format = 'other': must be 'pemvbi-bridge-modes'"),
    (_set("bearings", slice(1, None), [0.55, 32.05]), "each span after the one before"),
    (lambda ds: ds.__setitem__("uy_rail", ds["uy"].T.assign_attrs(units="m kg-1/2")),
     "variable uy_rail has dimensions ('station', 'mode'): must be ('mode', 'station')"),
    (lambda ds: ds.__setitem__("uy_rail", (ds["uy"] * np.nan).assign_attrs(units="m kg-1/2")),
     "variable uy_rail has values that are not finite"),
    (lambda ds: ds.__setitem__("uy_rail", ds["uy"].copy().assign_attrs(units="mm")),
     "variable uy_rail in units 'mm': must be 'm kg-1/2'"),
])
def test_bad_file_is_refused_with_one_line(paper, tmp_path, change, needle):
    _, bridge = paper
    ds = _broken(modal_dataset(bridge, name="paper"), change)
    path = tmp_path / "bad.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    with pytest.raises(CaseError) as err:
        _read(path, bridge)
    message = str(err.value)
    assert "\n" not in message and message.startswith(repr(str(path))), message
    assert needle in message, message


def test_a_deck_of_fewer_than_two_stations_is_refused(paper, tmp_path):
    _, bridge = paper
    ds = modal_dataset(bridge, name="paper").isel(station=slice(0, 0))
    ds.attrs["content_hash"] = content_hash(ds)
    path = tmp_path / "empty.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    with pytest.raises(CaseError, match="dimension station has size 0: a deck needs at least 2 stations"):
        _read(path, bridge)


def test_shapes_of_other_stations_and_missing_file_are_refused(paper, tmp_path):
    _, bridge = paper
    ds = modal_dataset(bridge, name="paper")
    bad = xr.Dataset({k: v for k, v in ds.data_vars.items() if k != "uy"}, attrs=ds.attrs)
    bad["uy"] = (("mode", "other"), ds["uy"].values[:, :-1])
    bad["uy"].attrs["units"] = "m kg-1/2"
    bad.attrs["content_hash"] = content_hash(bad)
    path = tmp_path / "stations.nc"
    bad.to_netcdf(path, engine="h5netcdf")
    with pytest.raises(CaseError, match=r"variable uy has dimensions \('mode', 'other'\): must be \('mode', 'station'\)"):
        _read(path, bridge)
    with pytest.raises(CaseError, match="file not found"):
        _read(tmp_path / "absent.nc", bridge)


# --------------------------------------------------------------------------- the case's bridge.source

REPO = Path(__file__).resolve().parents[1]


def _pemvbi(*args, cwd):
    return subprocess.run([sys.executable, "-m", "reliability.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.mark.slow
def test_pem_from_the_exported_modal_file_equals_the_built_in_run(tmp_path):
    """``pemvbi bridge export`` writes the paper bridge's modal file; ``pemvbi pem`` in a fresh
    process with ``bridge.source = "modal"`` gives the built-in run's sigma, PSD and cov(P, Q)
    to the float32 columns' resolution (about 1e-6 of sigma, tests/test_precision.py; the
    damping passes through its ratios) and its mean to float64 round-off."""
    sets = cli_sets(small(24))
    r = _pemvbi("bridge", "export", *sets, "--out", "modal", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    modal = tmp_path / "modal" / "bridge_modes.nc"
    r = _pemvbi("pem", *sets, "--set", "bridge.source=modal", "--set", f"bridge.modal_file={modal}",
                "--jobs", "1", "--out", "run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    got = pem.PEMResult.load(tmp_path / "run" / "pem.nc")
    ref = pem.run_pem(pem.load_case("paper", small(24)))
    assert got.names == ref.names and got.case["bridge"]["source"] == "modal"
    for name in ("std", "std_rate", "psd", "pq_cov"):
        a, b = np.asarray(getattr(got, name), float), np.asarray(getattr(ref, name), float)
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 * np.abs(b).max(), err_msg=name)
    np.testing.assert_allclose(got.mean, ref.mean, rtol=1e-12, atol=1e-12 * np.abs(ref.mean).max())


def test_export_reads_back_through_the_case(tmp_path, small_case):
    """The exported file as the case's bridge: the same modes below the cut-off, and a lower
    cut-off keeps fewer of them."""
    case = small_case(16)
    path = run_bridge_export(case, tmp_path)
    built = case_bridge(case)
    modal = case_bridge(pem.load_case("paper", [*small(16), "bridge.source=modal", f"bridge.modal_file={path}"]))
    np.testing.assert_array_equal(modal.frequencies_hz, built.frequencies_hz)
    assert modal.source_hash == pem.case.case_hash(case)
    fewer = case_bridge(pem.load_case("paper", [*small(16), "bridge.source=modal", f"bridge.modal_file={path}",
                                                "bridge.mode_cutoff=40"]))
    np.testing.assert_array_equal(fewer.frequencies_hz, built.frequencies_hz[built.frequencies_hz < 40])
    # the shapes are products over a different number of modes (other BLAS shapes): equal to round-off
    ref = built.track_shapes([10.0])[..., built.frequencies_hz < 40]
    np.testing.assert_allclose(fewer.track_shapes([10.0]), ref, rtol=0, atol=1e-14 * np.abs(ref).max())


@pytest.mark.parametrize("extra, needle", [
    (["bridge.source=modal"], 'bridge.source = "modal": needs bridge.modal_file'),
    (["bridge.modal_file=MODAL"], 'bridge.modal_file = "MODAL": read only with bridge.source = "modal"'),
    (["bridge.source=modal", "bridge.modal_file=MODAL", "bridge.span_length=30"],
     "are not those of the case, 2 simply supported spans of 30 m (bridge.n_spans = 2, bridge.span_length = 30.0"),
    (["bridge.source=modal", "bridge.modal_file=MODAL", "bridge.n_spans=3"], "its 2 spans"),
    (["bridge.source=modal", "bridge.modal_file=MODAL", "bridge.mode_cutoff=2", "outputs.deck_filter_cutoff=1.5"],
     "bridge.mode_cutoff = 2.0: must be > the lowest mode of bridge.modal_file"),
    (["bridge.source=modal", "bridge.modal_file=absent.nc"], "bridge.modal_file = \"absent.nc\": file not found"),
])
def test_case_errors_of_the_modal_source_are_one_line_exit_2(tmp_path, monkeypatch, capsys, extra, needle):
    monkeypatch.chdir(tmp_path)
    path = run_bridge_export(pem.load_case("paper", small(16)), tmp_path)
    sets = cli_sets([*small(16), *(e.replace("MODAL", str(path)) for e in extra)])
    capsys.readouterr()
    status = cli.main(["case", "check", "paper", *sets])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and err.startswith("pemvbi: error: "), err
    assert needle.replace("MODAL", str(path)) in err, err
