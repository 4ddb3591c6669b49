"""Runs that survive faults (pem.runfolder): SIGKILL and --resume, damaged pieces, stale
temporary files, the lock of a run folder.

Every interrupted run is compared with an uninterrupted run of the same command and settings
(the same --jobs and batches), file by file, to the bit: resuming reuses pieces saved to the bit
(npz, netCDF) and recomputes the others with the same arithmetic.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from cases import cli_sets, small
from pem import pseudo_excitation, runfolder
from pem.case import CaseError, load_case

SMALL = small(24)
SETS = cli_sets(SMALL)
MC = ["mc", *SETS, "--speed", "300", "--samples", "64", "--batch", "16", "--seed", "3", "--jobs", "2"]
# one job: one PEM chunk and one MC batch per speed, which the kill-and-resume counts below assume
REPORT = ["report", *SETS, "--speeds", "300", "--samples", "32", "--seed", "3", "--jobs", "1"]
SWEEP = ["sweep", *SETS, "--speeds", "250", "300", "350", "--jobs", "1"]
REPORT_TABLES = ("table6.csv", "exceedance.csv", "first_passage.csv", "agreement.csv", "gates.csv",
                 "envelopes.csv")
TIMEOUT = 300


def _start(args, out: Path) -> subprocess.Popen:
    """``pemvbi ARGS --out OUT`` in a process group of its own (its workers included)."""
    return subprocess.Popen([sys.executable, "-m", "reliability.cli", *args, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _run(args, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "reliability.cli", *args, "--out", str(out)], capture_output=True,
                          text=True, timeout=TIMEOUT)


def _finish(proc: subprocess.Popen) -> None:
    """Wait for `proc` and assert that it succeeded."""
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 0, err


def _kill_when(proc: subprocess.Popen, out: Path, patterns) -> list[str]:
    """SIGKILL the run's process group as soon as a file matching one of the glob `patterns`
    exists below `out`; return the paths (relative to `out`) of those files after the kill."""
    deadline = time.monotonic() + TIMEOUT
    while not any(next(out.glob(p), None) for p in patterns):
        assert proc.poll() is None, f"the run ended before it could be killed: {proc.communicate()[1]}"
        assert time.monotonic() < deadline
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it was killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == -signal.SIGKILL
    return sorted(str(p.relative_to(out)) for pat in patterns for p in out.glob(pat))


def _notices(stderr: str) -> list[str]:
    """The ``pemvbi: ...`` lines of a run's stderr (progress bars aside)."""
    return [ln for ln in stderr.replace("\r", "\n").splitlines() if ln.startswith("pemvbi:")]


def _same_bytes(a: Path, b: Path, names) -> None:
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def _same_netcdf(a: Path, b: Path) -> None:
    """Every variable and coordinate of two netCDF files equal to the bit (attributes hold timings)."""
    with xr.open_dataset(a, engine="h5netcdf") as x, xr.open_dataset(b, engine="h5netcdf") as y:
        assert set(x.variables) == set(y.variables), a
        for name in x.variables:
            np.testing.assert_array_equal(x[name].values, y[name].values, err_msg=f"{a}: {name}")


def _mtimes(folder: Path, names) -> dict:
    return {name: (folder / name).stat().st_mtime_ns for name in names}


def _record_names(notices, recorded) -> list[str]:
    """The notices that name one of the files in `recorded` (relative paths)."""
    return [ln for ln in notices for r in recorded if f"/{r.removesuffix(runfolder.RECORD_SUFFIX)})" in ln]


# --------------------------------------------------------------------------- verified store


def test_store_reuses_only_verified_pieces(tmp_path, capsys):
    """Each kind of damage gives None and one line naming the file and why; a good piece comes
    back to the bit, 0-d arrays as Python scalars."""
    piece = {"a": np.arange(12.0).reshape(3, 4), "b": np.float32([1.5, -2.0]), "n": 7, "wall_s": 0.25}
    path = tmp_path / "piece.npz"
    runfolder.save_npz(path, piece, "k1")
    back = runfolder.load_npz(path, "k1", "piece")
    assert back.keys() == piece.keys() and back["n"] == 7 and back["wall_s"] == 0.25
    assert all(np.array_equal(back[k], piece[k]) and np.asarray(back[k]).dtype == np.asarray(piece[k]).dtype
               for k in piece)
    assert capsys.readouterr().err == ""
    good, record = path.read_bytes(), Path(str(path) + runfolder.RECORD_SUFFIX)

    def damaged(why, damage):
        runfolder.save_npz(path, piece, "k1")
        damage()
        assert runfolder.load_npz(path, "k1", "piece") is None
        err = capsys.readouterr().err
        assert err == f"pemvbi: piece ({path}): {why}, recomputing\n"

    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0x10
    damaged("checksum mismatch", lambda: path.write_bytes(bytes(flipped)))
    damaged(f"truncated (100 of {len(good)} bytes)", lambda: path.write_bytes(good[:100]))
    damaged("file missing", path.unlink)
    damaged("no checksum recorded", record.unlink)
    damaged("checksum record unreadable", lambda: record.write_text("{not json"))
    runfolder.save_npz(path, piece, "k2")
    assert runfolder.load_npz(path, "k1", "piece") is None
    assert "recorded for another run or other code, recomputing" in capsys.readouterr().err
    # a file whose record matches but that does not parse: one line, no traceback
    path.write_bytes(b"PK\x03\x04 is how a zip file starts, and nothing more")
    runfolder.record(path, "k1")
    assert runfolder.load_npz(path, "k1", "piece") is None
    assert "unreadable (BadZipFile" in capsys.readouterr().err
    # nothing there: not finished, said nothing
    runfolder.discard(path)
    assert runfolder.load_npz(path, "k1", "piece") is None and capsys.readouterr().err == ""


def test_lock_is_exclusive_and_released(tmp_path, capsys):
    folder = tmp_path / "run"
    with runfolder.locked(folder, "test") as out:
        holder = json.loads((out / runfolder.LOCK_FILE).read_text())
        assert holder["pid"] == os.getpid() and holder["command"] == "test"
        with pytest.raises(CaseError, match=f"{folder} is in use by pid {os.getpid()} on "):
            with runfolder.locked(folder, "second"):
                pass
    assert (folder / runfolder.LOCK_FILE).read_text() == ""  # released cleanly: nothing to take over
    with runfolder.locked(folder, "again"):
        pass
    assert capsys.readouterr().err == ""


PEM_FIELDS = ("mean", "std", "std_by_type", "std_rate", "cov_rate", "mean_rate", "psd", "pq_cov", "pq_rate_cov",
              "spectral_moments")


@pytest.mark.slow
def test_pem_resume_reuses_only_this_plans_chunks(tmp_path):
    """A PEM run stopped after its first chunk keeps it; --resume computes the others and
    gives the uninterrupted result to the bit, then reads pem.nc back; a plan with another
    chunking reads none of the chunk files it does not share and removes them."""
    case = load_case("paper", SMALL)
    full = pseudo_excitation.run_pem(case, chunk_size=8)
    out = tmp_path / "pem"
    plan = pseudo_excitation.plan_pem(case, chunk_size=8, out_dir=out)
    fn, args = plan.tasks()[0]
    fn(*args)  # the first chunk finishes and is saved; the run stops there
    chunk_dir = out / pseudo_excitation.CHUNK_FOLDER
    assert [p.name[:17] for p in sorted(chunk_dir.glob("*.npz"))] == ["chunk_00000-00000"]  # slab 0
    # another chunking (in a copy of the folder): the one-slab chunk is not read, and is removed
    shutil.copytree(out, tmp_path / "other")
    twelve = pseudo_excitation.plan_pem(case, chunk_size=12, out_dir=tmp_path / "other", resume=True)
    assert twelve.result is None and twelve.loaded == {} and twelve.todo == (0, 1)
    assert list((tmp_path / "other" / pseudo_excitation.CHUNK_FOLDER).iterdir()) == []
    resumed = pseudo_excitation.run_pem(case, chunk_size=8, out_dir=out, resume=True)
    assert resumed.timings["computed"] == 2
    for name in PEM_FIELDS:
        assert np.array_equal(getattr(resumed, name), getattr(full, name)), name
    assert not chunk_dir.exists() and (out / "pem.nc").exists()  # pem.nc holds the chunks
    again = pseudo_excitation.plan_pem(case, chunk_size=8, out_dir=out, resume=True)
    assert again.todo == ()
    # a chunk is its slabs (its sums are the same bits in any plan): the plans share the keys
    # of the chunks they share, and only those
    same = {i: j for i, a in enumerate(again.chunks) for j, b in enumerate(twelve.chunks) if np.array_equal(a, b)}
    assert same == {2: 1}
    for i, key in enumerate(again.keys):
        assert (key in twelve.keys) == (i in same)
    for name in PEM_FIELDS:
        assert np.array_equal(getattr(again.result, name), getattr(full, name)), name


# --------------------------------------------------------------------------- mc


@pytest.fixture(scope="module")
def mc_reference(tmp_path_factory):
    """An uninterrupted ``pemvbi mc`` run (4 batches of 16 on 2 jobs)."""
    out = tmp_path_factory.mktemp("mc") / "ref"
    _finish(_start(MC, out))
    return out


def _same_mc(out: Path, ref: Path) -> None:
    _same_bytes(out, ref, ["mc_stats.csv"])
    _same_netcdf(out / "mc.nc", ref / "mc.nc")


@pytest.mark.slow
def test_mc_killed_then_resumed_equals_uninterrupted(mc_reference, tmp_path):
    """SIGKILL once a batch is finished; --resume takes over the dead run's lock, keeps the
    recorded batches and gives the uninterrupted run's files."""
    out = tmp_path / "mc"
    proc = _start(MC, out)
    recorded = _kill_when(proc, out, ["batch_*.npz.sha256"])
    kept = _mtimes(out, [r.removesuffix(runfolder.RECORD_SUFFIX) for r in recorded])
    r = _run([*MC, "--resume"], out)
    assert r.returncode == 0, r.stderr
    notices = _notices(r.stderr)
    assert f"pemvbi: {out}: taking over the lock of pid {proc.pid} on " in notices[0], notices
    assert not _record_names(notices, recorded), notices  # recorded batches are not recomputed
    assert _mtimes(out, kept) == kept
    _same_mc(out, mc_reference)


@pytest.mark.slow
def test_damaged_batches_and_stale_temporaries(mc_reference, tmp_path):
    """A truncated batch and a bit-flipped one are recomputed, one line each; a stale temporary file
    of an atomic write is removed; the results equal the uninterrupted run's."""
    out = tmp_path / "mc"
    shutil.copytree(mc_reference, out)
    b1, b2 = out / "batch_00001.npz", out / "batch_00002.npz"
    b1.write_bytes(b1.read_bytes()[:b1.stat().st_size // 2])
    data = bytearray(b2.read_bytes())
    data[len(data) // 3] ^= 0x01
    b2.write_bytes(bytes(data))
    stale = out / ".mc_stats.csv.k3x_9abc.tmp"
    stale.write_text("half a file")
    kept = _mtimes(out, ["batch_00000.npz", "batch_00003.npz"])
    r = _run([*MC, "--resume"], out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    size = (mc_reference / "batch_00001.npz").stat().st_size
    assert _notices(r.stderr) == [
        f"pemvbi: removed stale temporary file {stale}",
        f"pemvbi: batch 1 ({b1}): truncated ({size // 2} of {size} bytes), recomputing",
        f"pemvbi: batch 2 ({b2}): checksum mismatch, recomputing"]
    assert not stale.exists()
    assert _mtimes(out, kept) == kept
    _same_mc(out, mc_reference)


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (p.stat().st_mtime_ns, p.stat().st_size) for p in folder.rglob("*")}


@pytest.mark.parametrize("args", [MC, ["pem", *SETS, "--speed", "300"], REPORT, SWEEP],
                         ids=["mc", "pem", "report", "sweep"])
@pytest.mark.slow
def test_locked_folder_is_refused_and_left_untouched(tmp_path, args):
    """Every run command refuses a folder whose lock is held (here by this test process) with the
    one-line error and exit status 2, and writes nothing into it."""
    out = tmp_path / "busy"
    with runfolder.locked(out, "test"):
        (out / ".pem.nc.abcd1234.tmp").write_text("another run's temporary file")
        holder = json.loads((out / runfolder.LOCK_FILE).read_text())
        before = _tree(out)
        r = _run(args, out)
        assert r.returncode == 2, r.stderr
        assert r.stderr == (f"pemvbi: error: {out} is in use by pid {os.getpid()} on {holder['host']} "
                            f"(pemvbi test, started {holder['started']}); wait for that run to end or "
                            f"choose another --out\n")
        assert _tree(out) == before


@pytest.mark.parametrize("held, target", [("outer", "outer/inner"), ("outer/inner", "outer")],
                         ids=["inside", "around"])
@pytest.mark.slow
def test_folder_inside_or_around_a_locked_one_is_refused(tmp_path, held, target):
    """A run into a folder inside a locked run folder, or around one, is refused in one line
    naming the locked folder and its holder, exit status 2."""
    with runfolder.locked(tmp_path / held, "test"):
        r = _run(MC, tmp_path / target)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith(f"pemvbi: error: {tmp_path / target}: the run folder {tmp_path / held} is in use "
                               f"by pid {os.getpid()} on "), r.stderr
    assert not (tmp_path / target / runfolder.LOCK_FILE).exists()


# --------------------------------------------------------------------------- report and sweep


@pytest.mark.slow
def test_report_killed_then_resumed_equals_uninterrupted(tmp_path):
    """SIGKILL once a PEM chunk or Monte Carlo batch is finished; --resume computes only what was
    not recorded and writes the uninterrupted report's tables and data. A second run into the
    folder of the uninterrupted one while it runs gets the one-line error naming its pid, exit
    status 2, and the first run ends with the same files as the resumed one."""
    out = tmp_path / "killed"
    proc = _start(REPORT, out)
    # a second run into the folder of a running one is refused; on a loaded host the reference
    # may end before the second run reaches the lock, and then the check is made again with a
    # new reference (a refusal must be seen)
    for attempt in range(3):
        ref = tmp_path / f"ref{attempt}"
        reference = _start(REPORT, ref)
        lock, deadline = ref / runfolder.LOCK_FILE, time.monotonic() + TIMEOUT
        while not (lock.exists() and lock.read_text()):
            assert reference.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        second = _run(REPORT, ref)
        if second.returncode == 0 and reference.poll() is not None:
            _finish(reference)  # it ended first: the race, not a missing lock
            continue
        break
    assert second.returncode == 2, second.stderr
    assert second.stderr.count("\n") == 1
    assert second.stderr.startswith(f"pemvbi: error: {ref} is in use by pid {reference.pid} "), second.stderr
    recorded = _kill_when(proc, out, ["v300/pem_chunks/*.sha256", "v300/mc/*.sha256", "v300/pem.nc.sha256"])
    pem_done = "v300/pem.nc.sha256" in recorded
    chunks_done = sum(r.startswith("v300/pem_chunks/") for r in recorded)
    batches_done = sum(r.startswith("v300/mc/") for r in recorded)
    r = _run([*REPORT, "--resume"], out)
    assert r.returncode == 0, r.stderr
    assert not _record_names(_notices(r.stderr), recorded), r.stderr
    _finish(reference)
    timings = json.loads((out / "provenance.json").read_text())["timings_s"]["300 km/h"]
    assert timings["pem_loaded"] is pem_done
    assert timings["pem_chunks_computed"] == (0 if pem_done else 1 - chunks_done)
    assert timings["mc_batches_computed"] == 1 - batches_done
    _same_bytes(out, ref, [*REPORT_TABLES, "v300/pem_stats.csv", "v300/mc_stats.csv"])
    for name in ("pem.nc", "mc.nc"):
        _same_netcdf(out / "v300" / name, ref / "v300" / name)
    assert not (out / "v300" / "pem_chunks").exists()  # pem.nc holds the chunks


@pytest.mark.slow
def test_sweep_killed_then_resumed_equals_uninterrupted(tmp_path):
    """SIGKILL once the second speed's pem.nc is recorded (one speed at a time, in order), and
    truncate the first's; --resume recomputes the truncated speed (one line), keeps the second
    (its pem.nc untouched) and writes the uninterrupted sweep's tables and data."""
    ref, out = tmp_path / "ref", tmp_path / "killed"
    reference = _start(SWEEP, ref)
    proc = _start(SWEEP, out)
    _kill_when(proc, out, ["v300/pem.nc.sha256"])
    first = out / "v250" / "pem.nc"
    assert Path(str(first) + runfolder.RECORD_SUFFIX).exists()
    size = first.stat().st_size
    first.write_bytes(first.read_bytes()[:size // 4])
    kept = _mtimes(out, ["v300/pem.nc"])
    r = _run([*SWEEP, "--resume"], out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    notices = _notices(r.stderr)
    assert notices[-1] == f"pemvbi: PEM result ({first}): truncated ({size // 4} of {size} bytes), recomputing"
    assert all("taking over the lock" in ln for ln in notices[:-1]), notices
    assert _mtimes(out, kept) == kept
    _finish(reference)
    speeds = ("v250", "v300", "v350")
    _same_bytes(out, ref, ["sweep.csv", "sweep_all.csv", *(f"{v}/first_passage.csv" for v in speeds)])
    for v in speeds:
        _same_netcdf(out / v / "pem.nc", ref / v / "pem.nc")
