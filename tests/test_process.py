"""`sportcap process` end to end on a small simulated session, and ingest's handling of bad logs."""

import json
import subprocess
import sys

import numpy as np
import pytest

from sportcap.export.bodies import read_bodies
from sportcap.export.tables import read_tracks_csv
from sportcap.formats.lidar_mcap import LidarMcapWriter
from sportcap.ingest import group
from sportcap.records import SensorFrame, SensorPose
from sportcap.sim.session import SimConfig, simulate


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("session")
    # the drill: play from the first sweep in a 30 x 30 m square on the centre spot (an open-play
    # session starts with its kick-off formation standing still for 1-2 s)
    simulate(SimConfig(players=6, duration_s=3.0, seed=21, scenario="fifa-drill"), out, progress=False)
    return out


def _process(log, out, *extra):
    return subprocess.run([sys.executable, "-m", "sportcap.cli", "process", str(log), "--out", str(out), "--quiet", *extra], capture_output=True, text=True)


def test_process_writes_every_output_and_tracks_the_players(session, tiny_checkpoint, tmp_path):
    r = _process(session / "session.mcap", tmp_path, "--checkpoint", str(tiny_checkpoint))
    assert r.returncode == 0, r.stderr
    for name in ("tracks.csv", "tracks_mot.txt", "session.rrd", "result.mcap", "summary.json", "bodies.npz",
                 "players.csv", "team.csv", "report.html", "analytics.rrd"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert not list(tmp_path.glob(".*"))
    header = (tmp_path / "tracks.csv").read_text().splitlines()[0].split(",")
    assert header[:13] == ["frame", "timestamp_ns", "track_id", "x", "y", "z", "vx", "vy", "length", "width", "height", "n_points", "confidence"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 30 and 5 <= summary["tracks"] <= 9 and not summary["damaged"]
    assert set(summary["per_stage_ms"]) == {"ingest", "detect", "track", "pose", "export", "analytics", "read_ahead"}
    assert summary["analytics"]["players"] == len(set(read_tracks_csv(tmp_path / "tracks.csv")["track_id"].tolist()))
    assert summary["per_stage_ms"]["read_ahead"] > 0  # read in its thread by default
    assert summary["pose"]["checkpoint"] == str(tiny_checkpoint) and summary["pose"]["meta"] == {"window": 8}
    assert summary["pose"]["stride"] == 8 and summary["pose"]["seam_frames"] == 3  # the default: one window a frame, seams smoothed
    # bodies.npz: a row per track of tracks.csv, a column per frame, NaN where the track was not reported
    bodies, rows = read_bodies(tmp_path / "bodies.npz"), read_tracks_csv(tmp_path / "tracks.csv")
    assert bodies["track_ids"].tolist() == sorted(set(rows["track_id"].tolist()))
    assert len(bodies["timestamps_ns"]) == 30 and bodies["joints"].shape == (len(bodies["track_ids"]), 30, 24, 3)
    present = np.isfinite(bodies["joints"]).all(axis=(2, 3))
    k = np.searchsorted(bodies["track_ids"], rows["track_id"])
    assert present[k, rows["frame"]].all() and present.sum() == len(rows["frame"])
    # the pelvis near the tracked position (a random network: within a couple of metres)
    pelvis = bodies["joints"][k, rows["frame"], 0, :2]
    assert np.median(np.linalg.norm(pelvis - np.column_stack([rows["x"], rows["y"]]), axis=1)) < 2.0
    ev = subprocess.run([sys.executable, "-m", "sportcap.cli", "eval", "--gt", str(session / "gt.npz"), "--pred", str(tmp_path / "tracks.csv"), "--json"], capture_output=True, text=True)
    scores = json.loads(ev.stdout)
    assert scores["mota"] > 0.8 and scores["idf1"] > 0.8, scores  # 3 s, including the tracks' confirmation


def test_without_pose_and_without_a_checkpoint(session, tmp_path):
    missing = tmp_path / "nothere.pt"
    r = _process(session / "session.mcap", tmp_path / "a", "--checkpoint", str(missing))
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "nothere.pt" in r.stderr and "--no-pose" in r.stderr
    assert not (tmp_path / "a").exists()
    r = _process(session / "session.mcap", tmp_path / "b", "--no-pose")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["pose"] is None and "bodies.npz" not in summary["outputs"] and not (tmp_path / "b" / "bodies.npz").exists()
    # regression: the summary listed the folder, so an earlier run's file passed for this run's output
    (tmp_path / "b" / "bodies.npz").write_bytes(b"an earlier pose run's")
    r = _process(session / "session.mcap", tmp_path / "b", "--no-pose")
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert r.returncode == 0 and "bodies.npz" not in summary["outputs"] and "summary.json" in summary["outputs"]
    assert "bodies.npz: left from an earlier run" in r.stderr and "wrote bodies.npz" not in r.stdout


def test_truncated_log_is_processed_up_to_the_damage(session, tmp_path):
    data = (session / "session.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    r = _process(cut, tmp_path / "out", "--no-pose")
    assert r.returncode == 1
    assert "cut.mcap" in r.stderr and "truncated" in r.stderr
    rows = (tmp_path / "out" / "tracks.csv").read_text().splitlines()
    assert len(rows) > 20  # the good part was tracked and written


def test_not_a_log_and_bad_config(session, tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello")
    r = _process(junk, tmp_path / "o", "--no-pose")
    assert r.returncode == 1 and "junk.mcap" in r.stderr
    cfg = tmp_path / "p.yaml"
    cfg.write_text("tracker:\n  min_hitz: 3\n")
    r = _process(session / "session.mcap", tmp_path / "o2", "--config", str(cfg), "--no-pose")
    assert r.returncode == 1 and "min_hitz" in r.stderr and "p.yaml" in r.stderr


def test_reading_ahead_gives_the_outputs_of_reading_in_the_main_thread(session, tiny_checkpoint, tmp_path):
    cfg = tmp_path / "ra0.yaml"
    cfg.write_text("ingest: {read_ahead: 0}\n")
    for name, extra in (("ahead", ()), ("main", ("--config", str(cfg)))):
        r = _process(session / "session.mcap", tmp_path / name, "--checkpoint", str(tiny_checkpoint), *extra)
        assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "main" / "summary.json").read_text())["per_stage_ms"]["read_ahead"] == 0
    for name in ("tracks.csv", "bodies.npz"):
        assert (tmp_path / "ahead" / name).read_bytes() == (tmp_path / "main" / name).read_bytes(), name


def test_ingest_read_ahead_is_a_validated_config_key(tmp_path):
    from sportcap.pipeline import PipelineConfig

    cfg = tmp_path / "p.yaml"
    cfg.write_text("ingest:\n  read_ahead: 2\n")
    assert PipelineConfig.load(cfg).ingest.read_ahead == 2 and PipelineConfig.load(None).ingest.read_ahead == 4
    for bad, key in (("read_ahead: -1", "ingest.read_ahead"), ("read_ahed: 2", "read_ahed")):
        cfg.write_text(f"ingest:\n  {bad}\n")
        with pytest.raises(ValueError) as e:
            PipelineConfig.load(cfg)
        assert str(e.value).startswith(f"{cfg}: ") and key in str(e.value) and "\n" not in str(e.value)


def test_pose_blend_is_a_validated_config_key(tmp_path):
    from sportcap.pipeline import PipelineConfig

    cfg = tmp_path / "p.yaml"
    cfg.write_text("pose:\n  blend: false\n")
    assert PipelineConfig.load(cfg).pose.blend is False and PipelineConfig.load(None).pose.blend is True
    cfg.write_text("pose:\n  blend: 2\n")
    with pytest.raises(ValueError) as e:
        PipelineConfig.load(cfg)
    assert str(e.value).startswith(f"{cfg}: pose.blend: expected true or false") and "\n" not in str(e.value)


def test_process_with_the_fit_preset(session, tiny_checkpoint, tmp_path):
    r = _process(session / "session.mcap", tmp_path, "--checkpoint", str(tiny_checkpoint), "--config", "fit")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["pose"]["fit"]["iterations"] == 5 and summary["pose"]["fit"]["points"] == 64 and summary["pose"]["stride"] == 4
    assert summary["pose"]["seam_frames"] == 3  # blended, and smoothed as the default is
    bodies = read_bodies(tmp_path / "bodies.npz")
    present = np.isfinite(bodies["joints"]).all(axis=(2, 3))
    assert present.any() and np.isfinite(bodies["body_pose"][present]).all() and np.isfinite(bodies["transl"][present]).all()


def test_pose_fit_is_a_validated_config_section(tmp_path):
    from sportcap.pipeline import PipelineConfig

    cfg = tmp_path / "p.yaml"
    default = PipelineConfig.load(None)
    assert default.pose.fit.iterations == 5 and default.pose.stride == 8  # on by default, each frame in one window
    cfg.write_text("pose:\n  fit:\n    sigma_m: 0.05\n")
    fit = PipelineConfig.load(cfg).pose.fit
    assert (fit.iterations, fit.sigma_m, fit.points) == (5, 0.05, 64)  # the keys not given keep the default's
    cfg.write_text("pose:\n  fit:\n    iterations: 0\n")
    assert PipelineConfig.load(cfg).pose.fit.iterations == 0
    preset = PipelineConfig.load("fit")
    assert preset.pose.stride == 0 and preset.pose.fit == default.pose.fit  # the preset: two windows a frame, fitted
    assert not PipelineConfig.load(None).pose.bf16
    cfg.write_text("pose:\n  bf16: yes please\n")
    with pytest.raises(ValueError, match="pose.bf16"):
        PipelineConfig.load(cfg)
    assert default.pose.seam_weight == 0.25
    cfg.write_text("pose:\n  seam_weight: -1\n")
    with pytest.raises(ValueError, match="pose.seam_weight"):
        PipelineConfig.load(cfg)
    cfg.write_text("pose:\n  fit:\n    iteration: 2\n")
    with pytest.raises(ValueError) as e:
        PipelineConfig.load(cfg)
    assert str(e.value).startswith(f"{cfg}: pose.fit: unknown key 'iteration'") and "iterations" in str(e.value)


def test_outputs_section_is_validated(tmp_path):
    from sportcap.pipeline import PipelineConfig

    cfg = tmp_path / "p.yaml"
    assert PipelineConfig.load(None).outputs.rrd_footer  # random access in rerun's readers by default
    cfg.write_text("outputs:\n  rrd_footer: false\n")
    assert not PipelineConfig.load(cfg).outputs.rrd_footer and PipelineConfig.load(cfg).outputs.rrd
    for bad, message in (("rrd_footer: 0", "outputs.rrd_footer: expected true or false, got 0"),
                         ("footer: false", "outputs: unknown key 'footer' (did you mean 'rrd_footer'?)")):
        cfg.write_text(f"outputs:\n  {bad}\n")
        with pytest.raises(ValueError) as e:
            PipelineConfig.load(cfg)
        assert str(e.value) == f"{cfg}: {message}"


def _sweep(sensor, stamp, n=50, nan=0):
    pts = np.random.default_rng(stamp).normal(0, 1, (n, 3)).astype(np.float32) + np.float32(10)
    pts[:nan] = np.nan
    return SensorFrame(sensor, stamp, pts, np.ones(n, np.float32), np.zeros(n, np.uint32), np.zeros(n, np.uint16))


def _pose(name):
    return SensorPose(name, np.zeros(3), np.eye(3))


def test_grouping_handles_gaps_duplicates_late_and_empty_sweeps():
    P = 100_000_000
    sweeps = [_sweep("a", 0), _sweep("b", 30_000_000), _sweep("a", P), _sweep("b", P + 30_000_000),
              _sweep("a", P + 5), _sweep("a", 3 * P), _sweep("b", 3 * P + 1, n=0), _sweep("a", 0), _sweep("c", 4 * P)]
    msgs = []
    out = list(group(sweeps, {"a": _pose("a"), "b": _pose("b")}, period_ns=P, report=msgs.append))
    assert [f.index for f in out] == [0, 1, 3]  # frame 2 had no sweep: a gap, not an empty frame
    assert [len(f.scans) for f in out] == [2, 2, 2]
    assert out[2].scans[1].points.shape == (0, 3)  # an empty sweep is a valid scan
    assert any("two sweeps in frame 1" in m for m in msgs)
    assert any("after its frame was processed" in m for m in msgs)
    assert any("'c' has no pose" in m for m in msgs)


def test_nan_points_are_dropped_and_reported(tmp_path):
    log = tmp_path / "nan.mcap"
    with LidarMcapWriter(log, [_pose("a")]) as w:
        for k in range(5):
            w.write(_sweep("a", k * 100_000_000, nan=3 if k == 2 else 0))
    r = _process(log, tmp_path / "out", "--no-pose")
    assert r.returncode == 0, r.stderr
    assert "non-finite" in r.stderr


def test_frames_carry_when_they_were_observed():
    """Positions come from points taken up to a period after the slot start (unsynchronised
    sweeps); tracks are stamped with the frames' observation times, which must increase."""
    P = 100_000_000
    sweeps = []
    for k in range(4):
        for s, phase in (("a", 0), ("b", 60_000_000)):
            f = _sweep(s, k * P + phase)
            sweeps.append(SensorFrame(f.sensor, f.stamp_ns, f.points, f.intensity, np.linspace(0, P - 1, len(f.points)).astype(np.uint32), f.ring))
    out = list(group(sweeps, {"a": _pose("a"), "b": _pose("b")}, period_ns=P))
    obs = np.array([f.observed_ns for f in out])
    assert np.all(np.diff(obs) > 0)
    np.testing.assert_allclose(obs - np.array([f.stamp_ns for f in out]), (P / 2 + (60_000_000 + P / 2)) / 2, atol=2e6)


def test_venue_sets_the_activity_zone(session, tmp_path):
    """--venue picks the venue whose activity zone is cropped to (a basketball log needs no config
    of its own): the football session through the basketball court keeps only the players on it."""
    r = _process(session / "session.mcap", tmp_path / "court", "--no-pose", "--venue", "basketball")
    assert r.returncode == 0, r.stderr
    assert _process(session / "session.mcap", tmp_path / "pitch", "--no-pose").returncode == 0
    pitch, court = (read_tracks_csv(tmp_path / d / "tracks.csv") for d in ("pitch", "court"))
    on = lambda rows: (np.abs(rows["x"]) <= 16.5) & (np.abs(rows["y"]) <= 10.0)  # noqa: E731
    assert on(pitch).any() and not on(pitch).all() and len(court["x"]) and on(court).all()
    assert json.loads((tmp_path / "court" / "summary.json").read_text())["venue"] == "basketball"
    r = _process(session / "session.mcap", tmp_path / "o", "--no-pose", "--venue", "nowhere")
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "nowhere" in r.stderr


def test_a_tracks_fragments_are_its_points():
    """The frame's point_track (what body capture and both viewers read) gives a track the points
    of its detection and of the fragments cut off its player, and a coasting track none."""
    from types import SimpleNamespace

    from sportcap.stages import frame_result

    det = SimpleNamespace(point_cluster=np.array([0, 1, -1, 2, 1], np.int32), moving_points=np.zeros((5, 3), np.float32))
    mine = SimpleNamespace(track_id=4, clusters=(1, 2), position=np.zeros(3), velocity=np.zeros(2), size=np.ones(3),
                           n_points=3, confidence=0.9)
    coasting = SimpleNamespace(track_id=5, clusters=(), position=np.zeros(3), velocity=np.zeros(2), size=np.ones(3),
                               n_points=0, confidence=0.5)
    assert frame_result(0, 0, det, [mine, coasting]).point_track.tolist() == [-1, 4, -1, 4, 4]


def test_bf16_on_a_cpu_without_bfloat16_instructions_is_warned_about(session, tiny_checkpoint, tmp_path, monkeypatch):
    # on an AVX2-only CPU the network took 3.8 times as long in bfloat16 (sportcap bench pose --bf16)
    import dataclasses

    import sportcap.pipeline as P

    monkeypatch.setattr(P, "cpu_has_bf16", lambda: False)
    cfg = P.PipelineConfig.load(None)
    cfg = dataclasses.replace(cfg, outputs=P.OutputsConfig(rrd=False, result_mcap=False), analytics=P.AnalyticsStageConfig(enabled=False),
                              pose=dataclasses.replace(cfg.pose, bf16=True, checkpoint=str(tiny_checkpoint)))
    s = P.process(session / "session.mcap", tmp_path, cfg, progress=False)
    assert [w for w in s["warnings"] if w.startswith("pose.bf16: this CPU has no bfloat16")] and not s["damaged"]
    monkeypatch.setattr(P, "cpu_has_bf16", lambda: True)
    assert not P.process(session / "session.mcap", tmp_path, cfg, progress=False)["warnings"]
