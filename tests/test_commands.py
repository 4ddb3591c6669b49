"""End-to-end: `pemvbi modes` and `pemvbi deterministic` write complete, SI-unit files."""

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from cases import cli_sets, small
from pem.model import DeterministicResult

SMALL = cli_sets(small())


def _run(args, tmp_path):
    return subprocess.run([sys.executable, "-m", "reliability.cli", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)


def test_modes_command(tmp_path):
    r = _run(["modes", "--case", "paper", "--out", str(tmp_path / "out")], tmp_path)
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(tmp_path / "out" / "modes.csv")
    assert list(df.columns) == ["mode", "frequency_hz", "description"]
    assert (df["mode"] == np.arange(1, len(df) + 1)).all()
    bridge = df[df.description.str.startswith("bridge:")]
    assert bridge.frequency_hz.is_monotonic_increasing
    v = bridge[bridge.description.str.contains("span vertical bending")].frequency_hz.min()
    t = bridge[bridge.description.str.contains("span torsion")].frequency_hz.min()
    assert v == pytest.approx(7.0, rel=1e-6) and t == pytest.approx(15.0, rel=1e-6)
    assert df.description.str.contains("vehicle: car body bounce").any()


@pytest.mark.slow
def test_deterministic_command(tmp_path):
    out = tmp_path / "det"
    r = _run(["deterministic", "--case", "paper", *SMALL, "--out", str(out)], tmp_path)
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(out / "deterministic.csv")
    expected = (["time", "bridge_disp_z", "bridge_disp_y", "bridge_rot_x", "bridge_acc_z",
                 "bridge_acc_y", "bridge_acc_rx", "bridge_deck_acc_z", "span1_deck_acc_z", "span2_deck_acc_z",
                 "car1_acc_z", "car1_acc_y", "car1_acc_rx"]
                + [f"ws{j}_{f}" for j in range(1, 5) for f in ("force_z_left", "force_z_right", "force_y")])
    assert list(df.columns) == expected
    dt = np.diff(df.time)
    np.testing.assert_allclose(dt, 0.001, rtol=1e-9)
    # the train leaves the bridge: duration auto = (5 + 65.3 + 20) m / 97.22 m/s
    assert df.time.iloc[-1] == pytest.approx((5 + 2 * 32.6 + 0.1 + 20.0) / (350 / 3.6), abs=1e-3)
    assert df.bridge_disp_z.min() < -1e-4  # SI: metres (a fraction of a millimetre)
    assert df.ws1_force_z_left.iloc[0] == pytest.approx(132.4e3 / 2, rel=2e-3)  # newtons
    back = DeterministicResult.load(out / "deterministic.nc")
    assert back.values.shape == (len(expected) - 1, len(df)) and list(back.names) == expected[1:]
    np.testing.assert_allclose(df[expected[1]].to_numpy(), back.values[0], rtol=1e-9, atol=0)  # CSV: %.10g
    assert back.modal_coordinates.shape[1] == len(df) and back.vehicle_dofs.shape[1] == len(df)
    assert back.vehicle_dof_labels[0].startswith("car1.") and back.case["train"]["n_cars"] == 1
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left
