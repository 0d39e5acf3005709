"""`sportcap process` when things go wrong: results committed whole or not at all, inputs never
replaced, no exit 0 without results, interrupts and kills, and the one-line error model.

Most runs go through `sportcap.cli.main` in this process (tiny_session: 20 frames, about a second
a run); the signal tests start `python -m sportcap.cli` with a detector that signals its own
process at a chosen frame.
"""

import errno
import json
import os
import random
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import load_tool

from sportcap import atomic
from sportcap.cli import main
from sportcap.export.foxglove_mcap import FoxgloveWriter
from sportcap.export.rerun_log import RerunWriter
from sportcap.export.tables import MotWriter, TracksCsvWriter, read_mot, read_tracks_csv
from sportcap.formats.lidar_mcap import LidarMcapWriter, read_poses
from sportcap.records import SensorPose

fuzz = load_tool("fuzz_logs")
NO_SPACE = "No space left on device"


def run(capsys, *argv):
    """(exit status, stdout, stderr) of the command line run here."""
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def process(capsys, log, out, *extra):
    """process without pose and analytics (the tiny session has no kick-off formation to warn about)."""
    return run(capsys, "process", log, "--out", out, "--no-pose", "--no-analytics", "--quiet", *extra)


def snapshot(folder: Path) -> dict:
    """Every file under folder (hidden ones too) -> its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def complete(folder: Path) -> dict:
    """summary.json of a complete result: every output it lists is there, the rrd finished."""
    from rerun_bindings import check_for_rrd_footer

    s = json.loads((folder / "summary.json").read_text())
    assert all((folder / n).is_file() for n in s["outputs"]), s["outputs"]
    assert sorted(p.name for p in folder.iterdir()) == s["outputs"]  # nothing else: no staging, no lock
    if "session.rrd" in s["outputs"]:
        assert check_for_rrd_footer(str(folder / "session.rrd"))
    return s


@pytest.fixture(scope="module")
def log(tiny_session):
    return tiny_session / "session.mcap"


@pytest.fixture(scope="module")
def previous(log, tmp_path_factory):
    """A complete result of the tiny session, and its files' bytes."""
    out = tmp_path_factory.mktemp("previous") / "out"
    assert main(["process", str(log), "--out", str(out), "--no-pose", "--quiet"]) == 0
    return out, snapshot(out)


def copy_of(previous, tmp_path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(previous[0], out)
    return out


# --------------------------------------------------------------------------------------------
# The result set


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, NO_SPACE)


@pytest.mark.parametrize("writer", [TracksCsvWriter, MotWriter, RerunWriter, FoxgloveWriter])
def test_a_writer_failing_to_finish_leaves_the_previous_result(writer, log, previous, tmp_path, monkeypatch, capsys):
    """Regression: each writer renamed its own file, so one failing while finishing left a folder
    mixing two runs; now none of the new files lands and the message is one line."""
    out = copy_of(previous, tmp_path)
    monkeypatch.setattr(writer, "_finish", _enospc)
    rc, _, err = process(capsys, log, out, "--config", _config(tmp_path, "tracker: {min_hits: 2}"))
    assert rc == 1 and err.count("\n") == 1 and NO_SPACE in err
    name = {TracksCsvWriter: "tracks.csv", MotWriter: "tracks_mot.txt", RerunWriter: "session.rrd",
            FoxgloveWriter: "result.mcap"}
    assert f"{out / name[writer]}: {NO_SPACE}" in err  # the output's place, not the staging folder's
    assert snapshot(out) == previous[1]


def _config(tmp_path, text: str) -> str:
    p = tmp_path / "changed.yaml"
    p.write_text(text + "\n")
    return str(p)


def test_the_summary_failing_to_write_leaves_the_previous_result(log, previous, tmp_path, monkeypatch, capsys):
    out = copy_of(previous, tmp_path)
    monkeypatch.setattr(atomic, "_write_synced", _enospc)
    rc, _, err = process(capsys, log, out, "--config", _config(tmp_path, "tracker: {min_hits: 2}"))
    assert rc == 1 and err == f"sportcap: {out / 'summary.json'}: {NO_SPACE}\n"
    assert snapshot(out) == previous[1]


@pytest.mark.parametrize("fail_at", [1, 2, 4, 7])
def test_a_rename_of_the_commit_failing_is_undone(fail_at, log, previous, tmp_path, monkeypatch, capsys):
    """The commit moves the old files aside (summary.json first) and the new ones in (summary.json
    last); whichever rename fails, the previous result is put back whole."""
    out = copy_of(previous, tmp_path)
    real, calls = os.rename, []

    def rename(a, b):
        calls.append(a)
        if len(calls) == fail_at:
            raise OSError(errno.ENOSPC, NO_SPACE, str(a))
        return real(a, b)

    monkeypatch.setattr(os, "rename", rename)
    rc, _, err = process(capsys, log, out, "--config", _config(tmp_path, "tracker: {min_hits: 2}"))
    assert rc == 1 and err.count("\n") == 1 and NO_SPACE in err
    assert snapshot(out) == previous[1]


def test_a_new_result_replaces_the_previous_one_whole(log, previous, tmp_path, capsys):
    """Outputs the previous result listed and this run does not write go with it."""
    out = copy_of(previous, tmp_path)
    rc, _, err = process(capsys, log, out, "--config", _config(tmp_path, "outputs: {result_mcap: false, rrd: false}"))
    assert rc == 0, err
    assert complete(out)["outputs"] == ["summary.json", "tracks.csv", "tracks_mot.txt"]


@pytest.fixture
def tmpfs(tmp_path):
    """A 6 MiB tmpfs (root only; skipped where mount is refused)."""
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(mnt)], capture_output=True,
                      check=False).returncode:
        pytest.skip("cannot mount a tmpfs here")
    yield mnt
    subprocess.run(["umount", str(mnt)], check=True)


def test_a_full_disk_at_any_point_leaves_the_previous_or_the_new_result(log, tmpfs, capsys):
    """Real ENOSPC from every writer (rerun's and foxglove's included) at whatever point the
    space runs out: the folder holds the previous complete result or the new one, and the exit
    status says which."""
    out = tmpfs / "out"
    rc, _, err = process(capsys, log, out)
    assert rc == 0, err
    old = snapshot(out)
    size = sum(len(b) for b in old.values())
    seen = set()
    for left in (8 << 10, 40 << 10, size // 2, size - (20 << 10), size + (300 << 10)):
        free = os.statvfs(tmpfs).f_bavail * os.statvfs(tmpfs).f_frsize
        filler = tmpfs / "filler"
        with open(filler, "wb") as f:
            f.truncate(0)
            f.write(b"\0" * max(0, free - left))
        changed = _config(tmpfs, f"tracker: {{min_hits: {2 + len(seen) % 2}}}")
        rc, _, err = process(capsys, log, out, "--config", changed)
        filler.unlink()
        (tmpfs / "changed.yaml").unlink()
        if rc == 0:
            s = complete(out)
            seen.add("new")
            old = snapshot(out)
            assert s["frames"] == 20
        else:
            assert rc == 1 and err.count("\n") == 1 and NO_SPACE in err and str(out) in err, err
            assert snapshot(out) == old
            seen.add("previous")
    assert seen == {"new", "previous"}


def test_a_second_run_into_the_same_folder_is_refused_and_a_stale_lock_taken_over(log, previous, tmp_path, capsys):
    out = copy_of(previous, tmp_path)
    lock = atomic.OutputLock(out).acquire()
    try:
        rc, _, err = process(capsys, log, out)
    finally:
        lock.release()
    assert rc == 1 and err == (f"sportcap: {out}: another sportcap run (pid {os.getpid()}) is writing here; "
                               "wait for it to finish or choose another --out\n")
    assert snapshot(out) == previous[1]
    (out / atomic.LOCK_NAME).write_text("999999999\n")  # left by a process that is gone
    rc, _, err = process(capsys, log, out)
    assert rc == 0 and "took over the lock of an earlier run (pid 999999999)" in err
    complete(out)


def test_what_a_killed_run_left_is_removed_by_the_next_run(log, previous, tmp_path, capsys):
    out = copy_of(previous, tmp_path)
    (out / ".sportcap-staging-999999999-0a0b0c0d").mkdir()
    (out / ".sportcap-staging-999999999-0a0b0c0d" / "tracks.csv").write_text("frame\n")
    (out / ".summary.999999999.tmp.json").write_text("{")
    rc, _, err = process(capsys, log, out)
    assert rc == 0, err
    assert "removed .sportcap-staging-999999999-0a0b0c0d, the 1 unfinished file(s) of a run that was stopped" in err
    assert "a temporary file of a run that was stopped (pid 999999999)" in err
    complete(out)


def test_a_commit_cut_off_is_rolled_back_to_the_previous_result(previous, tmp_path):
    """A kill between the commit's first and last rename: the next run restores the old files."""
    out = copy_of(previous, tmp_path)
    backup = out / ".sportcap-backup-999999999-00000000"
    backup.mkdir()
    for name in ("summary.json", "tracks.csv"):
        os.rename(out / name, backup / name)
    (out / "tracks.csv").write_text("the new run's, whose summary.json never came\n")
    notes = atomic.recover(out)
    assert snapshot(out) == previous[1] and len(notes) == 1 and "restored the previous result" in notes[0]


def test_no_output_folder_when_nothing_could_be_written(log, tmp_path, capsys):
    rc, _, err = run(capsys, "process", log, "--out", tmp_path / "a", "--checkpoint", tmp_path / "none.pt")
    assert rc == 1 and not (tmp_path / "a").exists()
    only_tf = tmp_path / "tf.mcap"
    with LidarMcapWriter(only_tf, [SensorPose("a", np.zeros(3), np.eye(3))]):
        pass
    rc, _, err = process(capsys, only_tf, tmp_path / "b")
    assert rc == 1 and not (tmp_path / "b").exists()
    # regression: both exited 0, "processed 0 frames"
    assert err == f"sportcap: {only_tf}: no frame to process: the recording holds no LiDAR sweeps\n"
    no_lidar = tmp_path / "no_lidar.mcap"
    fuzz.only_tf(log, no_lidar, None)
    rc, _, err = process(capsys, no_lidar, tmp_path / "c")
    assert rc == 1 and not (tmp_path / "c").exists()
    assert err == (f"sportcap: {no_lidar}: no frame to process: no LiDAR topic (ROS 2 PointCloud2 or "
                   "foxglove.PointCloud); topics: /tf\n")


# --------------------------------------------------------------------------------------------
# Kills and interrupts, in a child process

SIGNAL_AT = """
import os, sys
from sportcap.detect.detector import Detector
at, sig, detect = int(os.environ["AT_FRAME"]), int(os.environ["SEND_SIGNAL"]), Detector.detect
def signalling(self, frame, *a, **kw):
    if frame.index == at:
        os.kill(os.getpid(), sig)
    return detect(self, frame, *a, **kw)
Detector.detect = signalling
from sportcap.cli import main
sys.exit(main(sys.argv[1:]))
"""


def child(log, out, sig, at):
    env = {**os.environ, "AT_FRAME": str(at), "SEND_SIGNAL": str(int(sig))}
    argv = ["process", str(log), "--out", str(out), "--no-pose", "--quiet"]
    return subprocess.run([sys.executable, "-c", SIGNAL_AT, *argv], capture_output=True, text=True, env=env,
                          check=False)


def test_sigkill_at_a_random_frame_then_a_rerun(log, previous, tmp_path, capsys):
    at = random.Random(33).randrange(2, 18)
    out = tmp_path / "out"
    r = child(log, out, signal.SIGKILL, at)
    assert r.returncode == -signal.SIGKILL
    assert not (out / "summary.json").exists()  # no result: a staging folder and the lock file
    assert [p.name for p in out.glob(".sportcap-staging-*/*")] and (out / atomic.LOCK_NAME).exists()
    rc, _, err = process(capsys, log, out)
    assert rc == 0 and "unfinished file(s) of a run that was stopped" in err and "took over the lock" in err
    complete(out)
    assert snapshot(out)["tracks.csv"] == previous[1]["tracks.csv"]


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_writes_the_frames_done_as_a_result_marked_interrupted(sig, status, log, previous, tmp_path):
    out = tmp_path / "out"
    r = child(log, out, sig, 7)  # during frame 7, which is finished: 8 frames done
    assert r.returncode == status, r.stderr
    assert "Traceback" not in r.stderr and f"interrupted ({sig.name}) after 8 frames" in r.stderr
    s = complete(out)
    assert s["interrupted"] == sig.name and s["frames"] == 8
    rows = read_tracks_csv(out / "tracks.csv")
    clean = read_tracks_csv(previous[0] / "tracks.csv")
    assert rows["frame"].max(initial=-1) < 8 and np.array_equal(rows["x"], clean["x"][clean["frame"] < 8])


# --------------------------------------------------------------------------------------------
# Inputs are never touched


def test_an_output_that_is_the_input_is_refused(log, tmp_path, capsys):
    """Regression: `process o/result.mcap --out o` replaced the input log with its own output."""
    out = tmp_path / "o"
    out.mkdir()
    shutil.copyfile(log, out / "result.mcap")
    before = (out / "result.mcap").read_bytes()
    rc, _, err = process(capsys, out / "result.mcap", out)
    assert rc == 1 and err.count("\n") == 1 and "is the input" in err
    assert (out / "result.mcap").read_bytes() == before and sorted(os.listdir(out)) == ["result.mcap"]
    linked = tmp_path / "l"
    linked.mkdir()
    os.symlink(log, linked / "tracks.csv")  # the same file by another path
    rc, _, err = process(capsys, linked / "tracks.csv", linked)
    assert rc == 1 and "is the input" in err
    os.link(out / "result.mcap", tmp_path / "hard.mcap")  # the same inode
    rc, _, err = process(capsys, tmp_path / "hard.mcap", out)
    assert rc == 1 and "is the input" in err and (out / "result.mcap").read_bytes() == before


def test_eval_refuses_a_report_over_its_inputs_and_swapped_files(tiny_session, previous, tmp_path, capsys):
    gt, pred = tiny_session / "gt.npz", previous[0] / "tracks.csv"
    report = tmp_path / "pred.csv"
    shutil.copyfile(pred, report)
    rc, _, err = run(capsys, "eval", "--gt", gt, "--pred", report, "--out", report)
    assert rc == 1 and "is the input" in err and report.read_bytes() == pred.read_bytes()
    rc, out, err = run(capsys, "eval", "--gt", pred, "--pred", gt)  # regression: scored MOTA 1.000
    assert rc == 1 and not out and err.count("\n") == 1 and "are --gt and --pred swapped?" in err


# --------------------------------------------------------------------------------------------
# No exit 0 without results, no silent guesses


def test_a_cloud_without_z_is_refused_naming_its_topic(log, tmp_path, capsys):
    """Regression: a PointCloud2 without z was read with z = 0 (every point on the ground)."""
    bad = tmp_path / "flat.mcap"
    fuzz.drop_z(log, bad, None)
    rc, _, err = process(capsys, bad, tmp_path / "o")
    assert rc == 1 and err.count("\n") == 1 and not (tmp_path / "o").exists()
    assert "/lidar/vlp_north/points: a point cloud without z (fields: x, y, intensity, t, ring)" in err


def test_messages_stored_out_of_time_order_give_the_ordered_result(log, previous, tmp_path, capsys):
    """Regression: a valid MCAP with its messages out of time order gave 1 frame of 20."""
    shuffled = tmp_path / "shuffled.mcap"
    fuzz.reorder(log, shuffled, np.random.default_rng(1))
    rc, _, err = process(capsys, shuffled, tmp_path / "o")
    assert rc == 0 and not err, err
    for name in ("tracks.csv", "tracks_mot.txt"):
        assert (tmp_path / "o" / name).read_bytes() == previous[1][name]

    class LateTf:  # each block of 12 with its 2nd and 3rd message swapped: a sweep before the 2nd /tf
        def permutation(self, n):
            return np.array([0, 2, 1, *range(3, n)][:n])

    late = tmp_path / "late_tf.mcap"
    fuzz.reorder(log, late, LateTf())
    assert set(read_poses(late)) == {"vlp_north", "vlp_south"}  # the metadata places the sensor /tf did not yet
    rc, _, err = process(capsys, late, tmp_path / "late")
    assert rc == 0 and not err, err
    assert (tmp_path / "late" / "tracks.csv").read_bytes() == previous[1]["tracks.csv"]


def test_mot_frames_are_numbered_by_time_slot_after_a_lost_chunk(log, previous, tmp_path, capsys):
    """Regression: after a skipped chunk tracks_mot.txt counted processed frames, so MOT-text
    evaluation compared frames off by one; now frame n is the n-th period of the log."""
    bad = tmp_path / "crc.mcap"
    fuzz.break_crc(log, bad, None)
    rc, _, err = process(capsys, bad, tmp_path / "o")
    assert rc == 1 and "failed its CRC check" in err
    got, clean = read_mot(tmp_path / "o" / "tracks_mot.txt"), read_mot(previous[0] / "tracks_mot.txt")
    rows = read_tracks_csv(tmp_path / "o" / "tracks.csv")
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["frames"] < 20
    assert set(got["frame"].tolist()) < set(clean["frame"].tolist())  # a gap, not a shift
    np.testing.assert_array_equal(got["frame"], rows["frame"] + 1)
    stamp = dict(zip(read_tracks_csv(previous[0] / "tracks.csv")["frame"].tolist(),
                     read_tracks_csv(previous[0] / "tracks.csv")["timestamp_ns"].tolist()))
    assert all(abs(stamp[f] - t) < 50_000_000 for f, t in zip(rows["frame"].tolist(), rows["timestamp_ns"].tolist()))


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_non_finite_config_numbers_are_refused_naming_the_key(value, tmp_path):
    """Regression: .nan and .inf passed validation (and gave 0 tracks)."""
    from sportcap.errors import ConfigError
    from sportcap.pipeline import PipelineConfig

    keys = (("tracker", "gate_m"), ("detector", "max_top_m"), ("pose", "seam_weight"), ("ingest", "period_ms"))
    for section, key in keys:
        cfg = tmp_path / "p.yaml"
        cfg.write_text(f"{section}:\n  {key}: {value}\n")
        with pytest.raises(ConfigError) as e:
            PipelineConfig.load(cfg)
        assert f"{section}.{key}" in str(e.value) and "\n" not in str(e.value)


def test_a_broken_calibration_file_is_one_line(log, tmp_path, capsys):
    for text in ("sensors: [unclosed\n", "- just\n- a list\n", "sensors: {a: {translation: [1, 2]}}\n"):
        cal = tmp_path / "cal.yaml"
        cal.write_text(text)
        rc, _, err = process(capsys, log, tmp_path / "o", "--calibration", cal)
        assert rc == 1 and err.count("\n") == 1 and err.startswith(f"sportcap: {cal}: "), err
        assert not (tmp_path / "o").exists()


def test_checkpoints_asking_absurd_sizes_or_holding_non_finite_weights_are_refused(body, tmp_path):
    import torch

    from sportcap.sparkle import checkpoint
    from sportcap.sparkle.model import ModelConfig, Sparkle

    cfg = ModelConfig(point_width=16, gru_width=16, local_width=8, anchor_width=16, heads=2, solver_width=16)
    model = Sparkle(cfg, body.data)
    cases = {"window.pt": ({"window": 100_000}, None,
                           "meta.window: expected a whole number of frames in [1, 256], got 100000"),
             "wide.pt": ({"window": 8}, {"point_width": 10**9}, "config.point_width"),
             "nan.pt": ({"window": 8}, None, "holds NaN or infinite weights")}
    for name, (meta, config, expected) in cases.items():
        path = checkpoint.write(tmp_path / name, model, meta)
        if config or name == "nan.pt":
            obj = torch.load(path, weights_only=True)
            obj["config"].update(config or {})
            if name == "nan.pt":
                next(v for v in obj["state_dict"].values() if v.is_floating_point()).view(-1)[0] = float("nan")
            torch.save(obj, path)
        with pytest.raises(checkpoint.CheckpointError) as e:
            checkpoint.load(path)
        assert expected in str(e.value) and "\n" not in str(e.value)

    class Evil:
        def __reduce__(self):
            return (os.system, ("true",))

    torch.save({"format": checkpoint.FORMAT, "x": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(checkpoint.CheckpointError) as e:
        checkpoint.read(tmp_path / "evil.pt")
    text = str(e.value)
    assert "pickled Python objects, which are never loaded" in text and "posix.system" in text
    assert "weights_only" not in text and "\n" not in text  # no advice to load it unsafely


def test_repeated_warnings_are_counted_and_said_once(log, previous, tmp_path, monkeypatch, capsys):
    """Regression: every duplicated sweep and every numpy RuntimeWarning was a line on stderr."""
    twice = tmp_path / "twice.mcap"
    fuzz.duplicate(log, twice, None)
    from sportcap.detect.detector import Detector

    detect = Detector.detect

    def overflowing(self, frame, *a, **kw):
        np.float32(3e38) * np.float32(10)  # numpy's overflow RuntimeWarning, once a frame
        return detect(self, frame, *a, **kw)

    monkeypatch.setattr(Detector, "detect", overflowing)
    rc, _, err = process(capsys, twice, tmp_path / "o")
    assert rc == 0, err
    lines = err.splitlines()  # a line per sensor and kind of problem, one for the 20 RuntimeWarnings
    assert len(lines) == 5 and sum("has two sweeps in frame 0" in ln for ln in lines) == 2, err
    assert sum("labels messages had no points message" in ln for ln in lines) == 2, err
    assert lines[4] == ("warning: RuntimeWarning: overflow encountered in scalar multiply "
                        f"(test_reliability.py:{overflowing.__code__.co_firstlineno + 1}), 20 time(s)")
    s = complete(tmp_path / "o")
    assert s["python_warnings"][0]["count"] == 20 and not s["damaged"]
    assert s["problems"] == {"note": 2, "orphan_labels": 2}
    assert all(c["dropped_by_reason"] == {"duplicate": c["sweeps_used"]} for c in s["sensors"].values()), s["sensors"]
    assert (tmp_path / "o" / "tracks.csv").read_bytes() == previous[1]["tracks.csv"]


# --------------------------------------------------------------------------------------------
# The error model


def test_damage_is_reported_as_problems_and_marks_the_result(log, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    fuzz.truncate(0.6)(log, cut, None)
    rc, _, err = process(capsys, cut, tmp_path / "o")
    s = complete(tmp_path / "o")
    assert rc == 1 and s["damaged"] and s["problems"] == {"truncated": 1} and 0 < s["frames"] < 20
    assert err.splitlines()[-1] == (f"sportcap: {cut}: the log is damaged; processed what could be read "
                                    "(see the warnings)")


def test_the_command_line_gives_one_line_for_refusals_and_a_traceback_for_bugs(log, tmp_path, monkeypatch, capsys):
    import sportcap.stages as P

    rc, _, err = process(capsys, tmp_path / "missing.mcap", tmp_path / "o")
    assert rc == 1 and err == f"sportcap: {tmp_path / 'missing.mcap'}: no such file or folder\n"

    def bug(*a, **kw):
        raise ValueError("a programming error, not bad input")

    monkeypatch.setattr(P, "frame_result", bug)
    with pytest.raises(ValueError, match="a programming error"):
        main(["process", str(log), "--out", str(tmp_path / "o"), "--no-pose", "--quiet"])
    assert not (tmp_path / "o").exists()  # the staging folder went, and the folder it was in

    def full(*a, **kw):
        raise OSError(errno.ENOSPC, NO_SPACE, str(tmp_path / "x"))

    monkeypatch.setattr(P, "frame_result", full)
    rc, _, err = process(capsys, log, tmp_path / "o")
    assert rc == 1 and err == f"sportcap: {tmp_path / 'x'}: {NO_SPACE}\n"
