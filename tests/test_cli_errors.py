"""The pemvbi command line: user errors give one line on stderr and exit status 2."""

from __future__ import annotations

import os
import subprocess
import sys
import types
from contextlib import contextmanager
from pathlib import Path

import pytest

from pem.case import CaseError, load_case
from pem.parallel import available_cores
from reliability import cli

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def run_cli(tmp_path, monkeypatch, capsys):
    """Run ``cli.main(ARGS)`` in-process in ``tmp_path`` (after writing ``files`` there); returns
    the exit status and what the run printed, as a subprocess result would."""
    monkeypatch.chdir(tmp_path)

    def run(args, files=None):
        for name, text in (files or {}).items():
            (tmp_path / name).write_text(text, encoding="utf-8")
        capsys.readouterr()
        status = cli.main(list(args))
        out, err = capsys.readouterr()
        return types.SimpleNamespace(returncode=status, stdout=out, stderr=err)

    return run


BAD = {
    "bad_key.toml": '[bridge]\nn_spans = 3\ncolour = "red"\n',
    "bad_table.toml": "[wind]\nspeed = 20.0\n",
    "bad_syntax.toml": "[analysis]\nspeed_kmh = = 300\n",
    "bad_type.toml": "[train]\nn_cars = 2.5\n",
    "truncated.toml": '[bridge]\nn_spans = 3\nrayleigh_frequencies = [7.0, 1',
    "unsorted.csv": "n,S\n0.01,1e-5\n0.5,1e-7\n0.2,1e-7\n2,1e-9\n",
    "empty.csv": "",
}

#: A bridge inside every range and cross-check whose torsion target the calibration cannot
#: reach: a short overhang (one 0.1 m element) and a very low torsional frequency.
OUT_OF_REACH = ["--set", "bridge.overhang=0.1", "--set", "bridge.torsional_frequency=0.3"]
#: What such a bridge's error names: the target, and the keys that decide it with their values.
OUT_OF_REACH_PARTS = ["bridge.torsional_frequency = 0.3", "out of reach", "bridge.span_length = 31.5",
                      "bridge.torsional_inertia_per_length = 600000.0", "bridge.pier_diameter = 4.0"]

# (id, argv, substrings stderr must contain: the key or file name, and the offending value)
ERRORS = [
    ("unknown key in file", ["case", "check", "bad_key.toml"], ["bridge.colour", "red"]),
    ("unknown key via --set", ["case", "show", "--set", "bridge.colour=red"], ["bridge.colour", "red"]),
    ("unknown key via --set (modes)", ["modes", "--set", "vehicle.mass=1", "--out", "o"],
     ["vehicle.mass", "1"]),
    ("unknown table in file", ["case", "check", "bad_table.toml"], ["wind", "unknown table"]),
    ("unknown table via --set", ["case", "check", "paper", "--set", "wind.speed=20"],
     ["wind.speed", "20"]),
    ("wrong type int in file", ["case", "check", "bad_type.toml"], ["train.n_cars", "2.5"]),
    ("wrong type int", ["case", "check", "paper", "--set", "train.n_cars=2.5"], ["train.n_cars", "2.5"]),
    ("wrong type bool", ["case", "show", "--set", "bridge.rigid=3"], ["bridge.rigid", "3"]),
    ("speed zero", ["case", "check", "paper", "--set", "analysis.speed_kmh=0"],
     ["analysis.speed_kmh", "0"]),
    ("speed negative", ["deterministic", "--set", "analysis.speed_kmh=-5", "--out", "o"],
     ["analysis.speed_kmh", "-5"]),
    ("negative mass", ["case", "check", "paper", "--set", "vehicle.car_body_mass=-40000"],
     ["vehicle.car_body_mass", "-40000"]),
    ("NaN", ["case", "check", "paper", "--set", "vehicle.wheelset_mass=nan"],
     ["vehicle.wheelset_mass", "nan"]),
    ("inf", ["modes", "--case", "paper", "--set", "bridge.mass_per_length=inf", "--out", "o"],
     ["bridge.mass_per_length", "inf"]),
    ("dt too coarse", ["case", "check", "paper", "--set", "analysis.dt=0.01"],
     ["analysis.dt", "0.01", "0.00128571"]),
    ("precision not a choice", ["case", "check", "paper", "--set", "analysis.precision=float16"],
     ["analysis.precision", "float16", "float32"]),
    ("wavelength_min >= wavelength_max", ["case", "check", "paper", "--set", "track.wavelength_min=80"],
     ["track.wavelength_min", "80"]),
    ("outputs.span > n_spans", ["case", "check", "paper", "--set", "bridge.n_spans=3", "--set",
                                "outputs.span=4"], ["outputs.span", "4"]),
    ("missing case file (check)", ["case", "check", "missing.toml"], ["missing.toml", "not found"]),
    ("missing case file (show)", ["case", "show", "missing.toml"], ["missing.toml", "not found"]),
    ("missing case file (modes)", ["modes", "--case", "missing.toml", "--out", "o"], ["missing.toml"]),
    ("bad TOML syntax", ["case", "check", "bad_syntax.toml"], ["bad_syntax.toml", "line 2"]),
    ("override without =", ["case", "check", "paper", "--set", "analysis.speed_kmh"],
     ["analysis.speed_kmh", "KEY=VALUE"]),
    ("override without = (deterministic)", ["deterministic", "--set", "bridge.rigid", "--out", "o"],
     ["bridge.rigid"]),
    ("truncated case file", ["case", "check", "truncated.toml"], ["truncated.toml", "invalid TOML"]),
    # values that collapse the geometry or defeat the calibration: out of range before any build
    ("span collapses", ["case", "check", "paper", "--set", "bridge.span_length=1e-30"],
     ["bridge.span_length = 1e-30", "in [5, 200] (m)"]),
    ("pier collapses", ["modes", "--set", "bridge.pier_height=1e-30", "--out", "o"],
     ["bridge.pier_height = 1e-30", "in [1, 150] (m)"]),
    ("heavy span", ["case", "check", "paper", "--set", "bridge.mass_per_length=1e30"],
     ["bridge.mass_per_length = 1e+30", "in [1000, 100000] (kg/m)"]),
    ("lateral target", ["case", "check", "paper", "--set", "bridge.lateral_frequency=1e30"],
     ["bridge.lateral_frequency = 1e+30", "in [0.3, 200] (Hz)"]),
    ("torsional target", ["case", "check", "paper", "--set", "bridge.torsional_frequency=1e30"],
     ["bridge.torsional_frequency = 1e+30", "in [0.3, 200] (Hz)"]),
    ("span frequency for the span length", ["case", "check", "paper", "--set", "bridge.span_length=150"],
     ["bridge.vertical_frequency = 7.0", "bridge.span_length = 150.0"]),
]


def assert_one_error_line(stdout: str, stderr: str, parts) -> None:
    """stderr is one line ``pemvbi: error: ...`` holding every part; stdout is empty."""
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pemvbi: error: "), stderr
    for part in parts:
        assert part in lines[0], (part, lines[0])
    assert stdout == ""


@pytest.mark.parametrize("argv, parts", [(a, p) for _, a, p in ERRORS], ids=[i for i, _, _ in ERRORS])
def test_user_error_is_one_line_exit_2(argv, parts, tmp_path, run_cli):
    r = run_cli(argv, BAD)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert_one_error_line(r.stdout, r.stderr, parts)
    assert not (tmp_path / "o").exists()  # an invalid case creates no output directory


#: Failures of the model build and of the PSD tables, for every command that computes:
#: (id, argv, substrings of the one stderr line).
BUILD_ERRORS = [
    ("calibration out of reach (check)", ["case", "check", "paper", *OUT_OF_REACH], OUT_OF_REACH_PARTS),
    ("calibration out of reach (modes)", ["modes", *OUT_OF_REACH, "--out", "o"], OUT_OF_REACH_PARTS),
    ("calibration out of reach (pem)", ["pem", *OUT_OF_REACH, "--out", "o"], OUT_OF_REACH_PARTS),
    ("calibration out of reach (mc)", ["mc", *OUT_OF_REACH, "--samples", "2", "--out", "o"],
     OUT_OF_REACH_PARTS),
    ("calibration out of reach (sweep)", ["sweep", *OUT_OF_REACH, "--speeds", "300", "--out", "o"],
     OUT_OF_REACH_PARTS),
    ("calibration out of reach (report)", ["report", *OUT_OF_REACH, "--out", "o"], OUT_OF_REACH_PARTS),
    ("no mode below the cutoff", ["deterministic", "--set", "bridge.mode_cutoff=1", "--set",
                                  "outputs.deck_filter_cutoff=0.5", "--out", "o"],
     ["bridge.mode_cutoff = 1.0", "no bridge mode below the cutoff", "lowest mode, 2.586"]),
    ("step beyond the stability limit (check)", ["case", "check", "paper", "--set", "bridge.mode_cutoff=500"],
     ["analysis.dt = 0.001", 'analysis.integrator = "fox-goodwin"', "bridge.mode_cutoff = 500.0",
      "(499.965 Hz)", "dt must be <= 0.00076"]),
    ("step beyond the stability limit (pem)", ["pem", "--set", "bridge.mode_cutoff=500", "--out", "o"],
     ["analysis.dt = 0.001", "step limit"]),
    ("unsorted PSD table (check)", ["case", "check", "paper", "--set", "track.profile_psd_file=unsorted.csv"],
     ['track.profile_psd_file = "unsorted.csv"', "line 4, column 1", "0.2 is below n = 0.5"]),
    ("empty PSD table (irregularity)", ["irregularity", "--set", "track.alignment_psd_file=empty.csv",
                                        "--length", "10", "--out", "o"],
     ['track.alignment_psd_file = "empty.csv"', "empty file"]),
    ("unsorted PSD table (mc)", ["mc", "--set", "track.cross_level_psd_file=unsorted.csv", "--samples", "2",
                                 "--out", "o"], ['track.cross_level_psd_file = "unsorted.csv"', "line 4"]),
]


@pytest.mark.parametrize("argv, parts", [(a, p) for _, a, p in BUILD_ERRORS], ids=[i for i, _, _ in BUILD_ERRORS])
def test_build_failure_is_one_line_exit_2_nothing_written(argv, parts, tmp_path, monkeypatch, capsys):
    """In-process (the bridge calibration is cached between the commands)."""
    for name, text in BAD.items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv) == 2
    assert_one_error_line(*capsys.readouterr(), parts)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(BAD)  # no output folder


@pytest.mark.parametrize("argv", [["case"], ["case", "check"], ["nosuchcommand"],
                                  ["modes", "--case", "paper"], ["case", "show", "--nope"],
                                  ["mc", "--samples", "2", "--seed", "-1", "--out", "o"],
                                  ["irregularity", "--length", "10", "--sample", "-3", "--out", "o"]])
def test_usage_errors_exit_2(argv, tmp_path, run_cli):
    r = run_cli(argv)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "usage:" in r.stderr


def test_the_entry_point_runs_as_a_process(tmp_path):
    """``python -m reliability.cli``: the exit status of a user error and of --version, and the
    one line on stderr with no traceback."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [env.get("PYTHONPATH")] if p])
    bad = subprocess.run([sys.executable, "-m", "reliability.cli", "case", "check", "paper", "--set",
                          "train.n_cars=0"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stdout == "" and "Traceback" not in bad.stderr
    assert bad.stderr.startswith("pemvbi: error: train.n_cars = 0") and bad.stderr.count("\n") == 1
    version = subprocess.run([sys.executable, "-m", "reliability.cli", "--version"], cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=120)
    assert version.returncode == 0 and version.stdout.startswith("pemvbi ")


def test_version(tmp_path, run_cli):
    r = run_cli(["--version"])
    assert r.returncode == 0
    assert r.stdout.startswith("pemvbi ")
    assert r.stdout.split()[1][0].isdigit()


def test_case_show_round_trips_through_case_check(tmp_path, run_cli):
    overrides = ["--set", "analysis.speed_kmh=300", "--set", "bridge.rayleigh_frequencies=[6,14]",
                 "--set", "track.frequency_spacing=uniform", "--set", "analysis.duration=auto"]
    shown = run_cli(["case", "show", *overrides])
    assert shown.returncode == 0, shown.stderr
    assert shown.stderr == ""
    (tmp_path / "shown.toml").write_text(shown.stdout, encoding="utf-8")
    checked = run_cli(["case", "check", "shown.toml"])
    assert checked.returncode == 0, checked.stderr
    assert checked.stderr == ""
    expected = load_case("paper", overrides[1::2])
    assert load_case(tmp_path / "shown.toml") == expected
    out = dict(line.split(":", 1) for line in checked.stdout.splitlines())
    out = {k.strip(): v.strip() for k, v in out.items()}
    assert out["speed"].startswith("300 km/h")
    assert out["wheelsets"] == "32"
    # aligned: every value starts in the same column
    starts = {len(line) - len(line.split(":", 1)[1].lstrip()) for line in checked.stdout.splitlines()
              if line.startswith(("speed", "cars", "limits"))}
    assert len(starts) == 1
    # check of the rendered text gives the same hash as check of paper with the overrides
    direct = run_cli(["case", "check", "paper", *overrides])
    assert direct.returncode == 0
    h1 = next(ln for ln in checked.stdout.splitlines() if ln.startswith("case:")).split("hash ")[1]
    h2 = next(ln for ln in direct.stdout.splitlines() if ln.startswith("case:")).split("hash ")[1]
    assert h1 == h2


def test_case_show_paper_is_paper_toml(tmp_path, run_cli):
    r = run_cli(["case", "show"])
    assert r.returncode == 0
    assert r.stdout == (REPO / "pem" / "data" / "paper.toml").read_text(encoding="utf-8")


# --------------------------------------------------------------------------- in-process, with fakes


@pytest.fixture
def fake_modules(monkeypatch):
    """Replace functions of the command line's computing modules (reliability.commands,
    pem.summary) for one test; return the call log and the installer."""
    calls = []

    def install(name, **functions):
        mod = cli.computing_module(name)
        for fname, f in functions.items():
            monkeypatch.setattr(mod, fname, f)

    return calls, install


def test_modes_and_deterministic_call_commands(fake_modules, tmp_path):
    calls, install = fake_modules
    install("reliability.commands",
            run_modes=lambda case, out: calls.append(("modes", case, out)),
            run_deterministic=lambda case, out: calls.append(("det", case, out)))
    assert cli.main(["modes", "--out", str(tmp_path / "m"), "--set", "bridge.n_spans=3"]) == 0
    assert cli.main(["deterministic", "--case", "paper", "--out", str(tmp_path / "d")]) == 0
    (name1, case1, out1), (name2, case2, out2) = calls
    assert name1 == "modes" and case1 == load_case("paper", ["bridge.n_spans=3"])
    assert out1 == tmp_path / "m" and out1.is_dir()
    assert name2 == "det" and case2 == load_case() and out2.is_dir()


def test_case_error_from_command_is_one_line(fake_modules, tmp_path, capsys):
    _, install = fake_modules

    def run_modes(case, out):
        raise CaseError("bridge.mode_cutoff = 1.0: no bridge mode below the cutoff")

    install("reliability.commands", run_modes=run_modes)
    assert cli.main(["modes", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == "pemvbi: error: bridge.mode_cutoff = 1.0: no bridge mode below the cutoff\n"


def test_out_is_a_file_is_a_user_error(fake_modules, tmp_path, capsys):
    _, install = fake_modules
    install("reliability.commands", run_modes=lambda case, out: None)
    f = tmp_path / "file"
    f.write_text("x")
    assert cli.main(["modes", "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pemvbi: error: ") and "file" in err and err.count("\n") == 1


def test_case_check_prints_model_summary_when_available(fake_modules, capsys):
    _, install = fake_modules
    install("pem.summary", model_summary=lambda case: [("bridge DOFs", "1234"),
                                                       ("first vertical frequency", "7.00 Hz")])
    assert cli.main(["case", "check", "paper"]) == 0
    out = capsys.readouterr().out
    assert "bridge DOFs:" in out and "1234" in out and "7.00 Hz" in out
    assert out.index("limits:") < out.index("bridge DOFs:")


def test_case_check_propagates_other_errors_of_model_summary(fake_modules):
    _, install = fake_modules

    def model_summary(case):
        raise ZeroDivisionError("bug in summary")

    install("pem.summary", model_summary=model_summary)
    with pytest.raises(ZeroDivisionError):
        cli.main(["case", "check", "paper"])


def test_every_command_is_registered_once():
    paths = [c.path for c in cli.COMMANDS]
    assert len(paths) == len(set(paths))
    assert {("case", "show"), ("case", "check"), ("modes",), ("deterministic",)} <= set(paths)


@pytest.mark.parametrize("command", ["pem", "mc", "report", "sweep"])
def test_parallel_options_default_to_every_core_and_take_a_scheduler(command, fake_modules, tmp_path):
    """--jobs defaults to the cores this process may use; --backend dask with --scheduler runs
    on that cluster (a local one of J workers without it), for every parallel command."""
    extra = {"mc": ["--samples", "2"], "sweep": ["--speeds", "300"], "report": [], "pem": []}[command]
    out = ["--out", str(tmp_path / "o")]
    args = cli.build_parser().parse_args([command, *extra, *out])
    assert args.jobs == available_cores() >= 1 and args.backend == "loky" and args.scheduler is None
    calls, install = fake_modules
    clients = []

    @contextmanager
    def fake_client(address=None, n_workers=2):
        clients.append((address, n_workers))
        yield None

    def fake(name, result=None):
        return lambda *a, **kw: calls.append((name, kw)) or result

    install("reliability.commands", dask_client=fake_client, run_pem=fake("pem"), run_mc=fake("mc"),
            save_mc=fake("save_mc"), run_report=fake("report", types.SimpleNamespace(timings={"total_s": 0.0})),
            run_sweep=fake("sweep"))
    argv = [command, *extra, "--jobs", "3", "--backend", "dask", "--scheduler", "tcp://10.0.0.1:8786", *out]
    assert cli.main(argv) == 0
    name, kw = next(c for c in calls if c[0] == command)
    assert kw.get("n_jobs") == 3 and kw["backend"] == "dask"
    assert clients == [("tcp://10.0.0.1:8786", 3)]
