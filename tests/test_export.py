"""Export writers: tracks.csv / MOT round trips, session.rrd and result.mcap read back with the
stock readers, nothing left behind on an exception, flat memory over a long run."""

import contextlib
import dataclasses
import os
import resource
import shutil
import subprocess
import sys

import numpy as np
import pytest

from sportcap.export import MotWriter, TracksCsvWriter, read_mot, read_tracks_csv, track_colors
from sportcap.export import bodies as bodies_module
from sportcap.export.bodies import BodiesFormatError, BodiesWriter, read_bodies
from sportcap.records import Bodies, FrameResult

rr = pytest.importorskip("rerun")
pytest.importorskip("foxglove")
from mcap.reader import make_reader  # noqa: E402

from sportcap.export.foxglove_mcap import FoxgloveWriter  # noqa: E402
from sportcap.export.rerun_log import RerunWriter  # noqa: E402

T0_NS = 1_700_000_000_123_456_789  # epoch stamps: a float64 would lose the last digits
PERIOD_NS = 100_000_000
SENSORS = {
    "lidar_a": (np.array([-5.0, -5.0, 8.0]), np.eye(3)),
    "lidar_b": (np.array([110.0, 73.0, 8.0]), np.array([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]])),
}
OUTLINE = np.array([[0, 0], [105, 0], [105, 68], [0, 68], [0, 0]], dtype=np.float32)


def synthetic(n_frames, n_tracks=10, n_points=2000, skeleton_every=2, id_period=None, seed=0):
    """FrameResults of n_tracks players running in circles, each with its share of n_points
    moving points (a tenth unassigned); skeletons every skeleton_every-th frame (0: never);
    id_period: frames after which every track gets a new id (to exercise per-id state)."""
    rng = np.random.default_rng(seed)
    centre = rng.uniform([10, 10], [95, 58], (n_tracks, 2))
    phase = rng.uniform(0, 2 * np.pi, n_tracks)
    height = rng.uniform(1.6, 2.0, n_tracks)
    rest = rng.normal(0, 0.3, (24, 3)) + [0, 0, 1.0]
    for f in range(n_frames):
        a = phase + 0.05 * f
        xy = centre + 5 * np.column_stack([np.cos(a), np.sin(a)])
        vel = 5 * 0.05 / 0.1 * np.column_stack([-np.sin(a), np.cos(a)])
        base = 1 + (f // id_period) * n_tracks if id_period else 1
        ids = np.arange(base, base + n_tracks, dtype=np.int64)
        owner = rng.integers(0, n_tracks, n_points)
        pts = np.column_stack([xy[owner] + rng.normal(0, 0.25, (n_points, 2)),
                               rng.uniform(0, height[owner])]).astype(np.float32)
        point_track = ids[owner].astype(np.int32)
        point_track[: n_points // 10] = -1
        skel = None
        if skeleton_every and f % skeleton_every == 0:
            skel = rest[None] + np.column_stack([xy, np.zeros(n_tracks)])[:, None, :]
        yield FrameResult(
            frame=f, stamp_ns=T0_NS + f * PERIOD_NS, moving_points=pts, point_track=point_track,
            track_ids=ids, position=np.column_stack([xy, height]), velocity=vel,
            size=np.column_stack([np.full(n_tracks, 0.6), np.full(n_tracks, 0.5), height]),
            n_points=np.bincount(owner, minlength=n_tracks), confidence=rng.uniform(0.5, 1, n_tracks),
            skeletons=skel,
        )


@pytest.fixture(scope="module")
def frames():
    return list(synthetic(50))


@pytest.fixture(scope="module")
def outputs(frames, tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    background = np.random.default_rng(1).uniform([0, 0, 0], [105, 68, 0.1], (5000, 3))
    writers = [TracksCsvWriter(out / "tracks.csv"), MotWriter(out / "tracks.mot.txt"),
               RerunWriter(out / "session.rrd", background, OUTLINE),
               FoxgloveWriter(out / "result.mcap", SENSORS)]
    for r in frames:
        for w in writers:
            w.write(r)
    for w in writers:
        w.close()
    return out


def test_tracks_csv_round_trip(frames, outputs):
    cols = read_tracks_csv(outputs / "tracks.csv")
    assert list(cols) == ["frame", "timestamp_ns", "track_id", "x", "y", "z", "vx", "vy",
                          "length", "width", "height", "n_points", "confidence"]
    np.testing.assert_array_equal(cols["frame"], np.repeat([r.frame for r in frames], 10))
    np.testing.assert_array_equal(cols["timestamp_ns"], np.repeat([r.stamp_ns for r in frames], 10))
    np.testing.assert_array_equal(cols["track_id"], np.concatenate([r.track_ids for r in frames]))
    np.testing.assert_array_equal(cols["n_points"], np.concatenate([r.n_points for r in frames]))
    for names, field in ((("x", "y", "z"), "position"), (("vx", "vy"), "velocity"),
                         (("length", "width", "height"), "size")):
        got = np.column_stack([cols[n] for n in names])
        np.testing.assert_allclose(got, np.concatenate([getattr(r, field) for r in frames]), rtol=0, atol=5.1e-5)
    np.testing.assert_allclose(cols["confidence"], np.concatenate([r.confidence for r in frames]), atol=5.1e-5)

    from sportcap.evaluate.tracks_io import read

    ts = read(outputs / "tracks.csv")
    np.testing.assert_array_equal(ts.timestamps_ns, [r.stamp_ns for r in frames])


def test_mot_one_based(frames, outputs):
    cols = read_mot(outputs / "tracks.mot.txt")
    np.testing.assert_array_equal(cols["frame"], np.repeat([r.frame + 1 for r in frames], 10))
    np.testing.assert_array_equal(cols["id"], np.concatenate([r.track_ids for r in frames]))
    assert np.all(np.column_stack([cols[c] for c in ("bb_left", "bb_top", "bb_width", "bb_height")]) == -1)
    got = np.column_stack([cols["x"], cols["y"], cols["z"]])
    np.testing.assert_allclose(got, np.concatenate([r.position for r in frames]), atol=5.1e-5)

    from sportcap.evaluate.tracks_io import read

    assert read(outputs / "tracks.mot.txt", kind="points").num_frames == len(frames)


def test_rrd_reads_back(frames, outputs):
    reader = rr.chunk.RrdReader(outputs / "session.rrd")
    (recording,) = reader.recordings()
    assert recording.application_id == "sportcap"
    assert reader.blueprints(), "the layout was not saved"
    rows: dict[tuple[str, bool], int] = {}  # (entity, static) -> rows
    columns: dict[str, set] = {}
    timelines = set()
    for chunk in reader.store().stream():
        key = (chunk.entity_path, chunk.is_static)
        rows[key] = rows.get(key, 0) + chunk.num_rows
        columns.setdefault(chunk.entity_path, set()).update(chunk.to_record_batch().schema.names)
        timelines.update(chunk.timeline_names)
    n = len(frames)
    for path in ("/venue/background", "/venue/outline", "/players", "/stats/num_tracks"):
        assert rows.get((path, True)) == 1, path  # once
    for path in ("/moving_points", "/tracks/boxes", "/tracks/trails", "/stats/num_tracks"):
        assert rows.get((path, False)) == n, path
    assert "AnnotationContext:context" in columns["/players"]
    assert {"Boxes3D:centers", "Boxes3D:colors"} <= columns["/tracks/boxes"]
    assert "Points3D:labels" in columns["/tracks/labels"]  # the player's one label, above his head
    for tid in frames[0].track_ids.tolist():
        path = f"/players/{tid}/skeleton"
        assert rows.get((path, False)) == n, tid  # a pose, then a clear, in turn
        assert rows.get((path, True)) == 1 and "Points3D:keypoint_ids" in columns[path]
    assert {"frame", "time"} <= timelines and "log_time" not in timelines

    cli = shutil.which("rerun")
    if cli:
        done = subprocess.run([cli, "rrd", "verify", str(outputs / "session.rrd")], check=False, capture_output=True,
                              text=True, timeout=60)
        assert done.returncode == 0, done.stderr


def _rows(path):
    """(entity, static) -> rows, read front to back (as a file without a footer must be)."""
    rows: dict[tuple[str, bool], int] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        rows[(chunk.entity_path, chunk.is_static)] = rows.get((chunk.entity_path, chunk.is_static), 0) + chunk.num_rows
    return rows


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # rerun's note that it reads such a file front to back
def test_rrd_without_footer_holds_the_same_rows(frames, outputs, tmp_path):
    # The footer's manifest is the rerun writer's only memory that grows with the log, so a long
    # batch run may leave it out (outputs.rrd_footer: false); the data must not change.
    from rerun_bindings import check_for_rrd_footer

    background = np.random.default_rng(1).uniform([0, 0, 0], [105, 68, 0.1], (5000, 3))
    with RerunWriter(tmp_path / "s.rrd", background, OUTLINE, write_footer=False) as w:
        for r in frames:
            w.write(r)
    assert check_for_rrd_footer(str(outputs / "session.rrd")) and not check_for_rrd_footer(str(tmp_path / "s.rrd"))
    assert _rows(tmp_path / "s.rrd") == _rows(outputs / "session.rrd")


def test_mcap_reads_back(frames, outputs):
    with open(outputs / "result.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        topics = {c.topic: (summary.schemas[c.schema_id].name, summary.statistics.channel_message_counts[cid])
                  for cid, c in summary.channels.items()}
        assert topics == {"/moving_points": ("foxglove.PointCloud", len(frames)),
                          "/tracks": ("foxglove.SceneUpdate", len(frames)),
                          "/tf": ("foxglove.FrameTransform", len(SENSORS)),
                          "/analytics/players": ("sportcap.PlayerMotion", len(frames))}  # tests/test_views.py reads it
        messages = list(reader.iter_messages())
    assert [m.log_time for _, c, m in messages if c.topic == "/tracks"] == [r.stamp_ns for r in frames]
    assert {m.log_time for _, c, m in messages if c.topic == "/tf"} == {frames[0].stamp_ns}

    pytest.importorskip("foxglove_schemas_protobuf")  # the protobuf classes, to decode
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    clouds = [m.data for _, c, m in messages if c.topic == "/moving_points"]
    scenes = [m.data for _, c, m in messages if c.topic == "/tracks"]
    cloud = PointCloud.FromString(clouds[3])
    assert cloud.frame_id == "venue" and [fl.name for fl in cloud.fields] == ["x", "y", "z", "track_id"]
    packed = np.frombuffer(cloud.data, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<i4")])
    np.testing.assert_array_equal(packed["x"], frames[3].moving_points[:, 0])
    np.testing.assert_array_equal(packed["t"], frames[3].point_track)
    for i in (0, 1):
        scene = SceneUpdate.FromString(scenes[i])
        assert [e.id for e in scene.entities] == [str(t) for t in frames[i].track_ids]
        e = scene.entities[0]
        assert e.texts[0].text == f"#{frames[i].track_ids[0]}" and len(e.cubes) == 1
        assert e.cubes[0].pose.position.z == pytest.approx(frames[i].size[0, 2] / 2)
        assert 0 < e.lifetime.nanos <= 500_000_000
        assert len(e.lines) == (1 if frames[i].skeletons is not None else 0)
    assert len(SceneUpdate.FromString(scenes[0]).entities[0].lines[0].indices) == 46

    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

    tf = {t.child_frame_id: t for t in (FrameTransform.FromString(m.data) for _, c, m in messages if c.topic == "/tf")}
    assert {t.parent_frame_id for t in tf.values()} == {"venue"} and set(tf) == set(SENSORS)
    b = tf["lidar_b"]
    assert (b.translation.x, b.translation.y, b.translation.z) == (110.0, 73.0, 8.0)
    assert abs(b.rotation.z) == pytest.approx(1.0)  # half a turn about z


@pytest.mark.parametrize("make", [
    lambda p: TracksCsvWriter(p / "tracks.csv"), lambda p: MotWriter(p / "mot.txt"),
    lambda p: RerunWriter(p / "session.rrd", None, OUTLINE), lambda p: FoxgloveWriter(p / "result.mcap", SENSORS),
    lambda p: BodiesWriter(p / "bodies.npz"),
], ids=["csv", "mot", "rrd", "mcap", "bodies"])
def test_exception_leaves_no_file(make, tmp_path):
    with pytest.raises(RuntimeError), make(tmp_path) as w:
        for r in synthetic(3, n_points=100):
            w.write(r)
        raise RuntimeError("pipeline failed")
    assert os.listdir(tmp_path) == []
    with pytest.raises(ValueError):
        w.write(next(synthetic(1)))  # closed


def test_failure_keeps_previous_file(tmp_path):
    target = tmp_path / "tracks.csv"
    target.write_text("previous run\n")
    with pytest.raises(RuntimeError), TracksCsvWriter(target) as w:
        w.write(next(synthetic(1)))
        raise RuntimeError
    assert target.read_text() == "previous run\n" and os.listdir(tmp_path) == ["tracks.csv"]


def test_bad_input():
    r = next(synthetic(1, n_tracks=3, n_points=10))
    with pytest.raises(ValueError, match="velocity"):
        FrameResult(r.frame, r.stamp_ns, r.moving_points, r.point_track, r.track_ids, r.position,
                    r.velocity[:2], r.size, r.n_points, r.confidence)
    with pytest.raises(ValueError, match="skeletons"):
        FrameResult(r.frame, r.stamp_ns, r.moving_points, r.point_track, r.track_ids, r.position,
                    r.velocity, r.size, r.n_points, r.confidence, np.zeros((3, 17, 3)))
    empty = FrameResult(0, 0, np.zeros((0, 3), np.float32), np.zeros(0, np.int32), np.zeros(0, np.int64),
                        np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    assert len(empty.track_ids) == 0


def test_frames_must_go_forward(tmp_path):
    a, b = synthetic(2, n_points=10)
    with TracksCsvWriter(tmp_path / "tracks.csv") as w:
        w.write(b)
        with pytest.raises(ValueError, match="does not follow"):
            w.write(a)
    assert len(read_tracks_csv(tmp_path / "tracks.csv")["frame"]) == 10


def test_empty_frames_and_no_frames(tmp_path):
    empty = FrameResult(0, T0_NS, np.zeros((0, 3), np.float32), np.zeros(0, np.int32), np.zeros(0, np.int64),
                        np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    with TracksCsvWriter(tmp_path / "t.csv") as c, RerunWriter(tmp_path / "s.rrd") as r, \
            FoxgloveWriter(tmp_path / "r.mcap", SENSORS) as m:
        for w in (c, r, m):
            w.write(empty)
    assert len(read_tracks_csv(tmp_path / "t.csv")["frame"]) == 0
    with FoxgloveWriter(tmp_path / "none.mcap", SENSORS):
        pass
    with open(tmp_path / "none.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts.get(cid, 0) for cid, c in summary.channels.items()}
    assert counts == {"/tf": 2}  # the poses, even without frames (foxglove adds a channel with its first message)


def test_track_colors_stable():
    ids = np.arange(1, 41)
    c = track_colors(ids)
    assert c.shape == (40, 3) and c.dtype == np.uint8
    np.testing.assert_array_equal(c, track_colors(ids))
    assert len({tuple(x) for x in c[:10].tolist()}) == 10  # consecutive ids look different
    np.testing.assert_array_equal(track_colors([-1])[0], (150, 150, 150))


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize()


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="RSS from /proc")
def test_memory_flat_over_long_run(tmp_path):
    # Keeping every frame in any one writer would add about 55 MB over the measured 1,700 frames.
    writers = [TracksCsvWriter(tmp_path / "t.csv"), MotWriter(tmp_path / "m.txt"),
               RerunWriter(tmp_path / "s.rrd", None, OUTLINE), FoxgloveWriter(tmp_path / "r.mcap", SENSORS)]
    early, late = [], []
    with contextlib.ExitStack() as stack:
        for w in writers:
            stack.enter_context(w)
        for r in synthetic(2000, n_points=2000, skeleton_every=10):
            for w in writers:
                w.write(r)
            if 250 <= r.frame < 300 or r.frame >= 1950:
                (early if r.frame < 300 else late).append(_rss_bytes())
    # Least memory late against most early: batches in flight in the writers come and go.
    growth = min(late) - max(early)
    assert growth < 24 * 2**20, f"RSS grew {growth / 2**20:.0f} MiB"


def test_rerun_forgets_gone_tracks(tmp_path):
    # Per-track state must follow the players on the pitch, not every id of the match.
    with RerunWriter(tmp_path / "s.rrd", trail_s=2.0) as w:
        for r in synthetic(300, n_points=50, skeleton_every=1, id_period=5):
            w.write(r)
        live = 10 * (2 * 10 // 5 + 1)  # ids seen in the last 2 s (20 frames)
        assert len(w._trails) <= live and len(w._styled) <= live and len(w._skeletons) == 10


def with_bodies(results, nan_track=None):
    """The frames with bodies standing at each track's position (seeded by frame and id); the
    track `nan_track` has NaN rows (the network had no points of it)."""
    for r in results:
        k = len(r.track_ids)
        rng = np.random.default_rng(r.frame)
        skel = np.asarray(r.skeletons if r.skeletons is not None else np.zeros((k, 24, 3)) + r.position[:, None], np.float32)
        rows = {n: rng.normal(0, 0.1, (k, *shape)).astype(np.float32) for n, shape in Bodies.SHAPES.items()}
        rows["betas"] = (r.track_ids[:, None] * np.ones((1, 10))).astype(np.float32) + r.frame / 100
        rows["transl"] = (r.position - [0, 0, 0.8]).astype(np.float32)
        bad = r.track_ids == nan_track
        skel[bad] = np.nan
        for a in rows.values():
            a[bad] = np.nan
        yield dataclasses.replace(r, skeletons=skel, bodies=Bodies(**rows))


@pytest.mark.parametrize("block_bytes, open_files", [(32 << 20, 128), (1, 2)], ids=["one-block", "block-per-track"])
def test_bodies_round_trip(tmp_path, monkeypatch, block_bytes, open_files):
    # The small setting transposes one track per block, two bucket files open at a time (5 passes).
    monkeypatch.setattr(bodies_module, "_BLOCK_BYTES", block_bytes)
    monkeypatch.setattr(bodies_module, "_OPEN_FILES", open_files)
    frames = list(with_bodies(synthetic(12, n_tracks=3, n_points=30, id_period=5), nan_track=5))
    frames[7] = dataclasses.replace(frames[7], skeletons=None, bodies=None)  # a frame without pose
    with BodiesWriter(tmp_path / "bodies.npz") as w:
        for r in frames:
            w.write(r)
    assert os.listdir(tmp_path) == ["bodies.npz"]  # spool and scratch files gone
    d = read_bodies(tmp_path / "bodies.npz")
    assert d["track_ids"].tolist() == list(range(1, 10)) and d["timestamps_ns"].tolist() == [r.stamp_ns for r in frames]
    K, T = 9, 12
    assert d["joints"].shape == (K, T, 24, 3) and d["anchors"].shape == (K, T, 32, 3) and d["betas"].shape == (K, 10)
    assert d["body_pose"].shape == (K, T, 69) and d["joint_confidence"].shape == (K, T, 24)
    for r in frames:
        for row, tid in enumerate(r.track_ids.tolist()):
            got = d["joints"][tid - 1, r.frame]
            if r.bodies is None:
                assert np.isnan(got).all()
            else:
                np.testing.assert_array_equal(got, r.skeletons[row])
                np.testing.assert_array_equal(d["sparkle_joints"][tid - 1, r.frame], r.bodies.sparkle_joints[row])
                np.testing.assert_array_equal(d["body_pose"][tid - 1, r.frame], r.bodies.body_pose[row])
    assert np.isnan(d["transl"][0, 5:]).all() and np.isfinite(d["transl"][0, :5]).all()  # id 1: frames 0-4 only
    np.testing.assert_allclose(d["betas"][0], 1 + 4 / 100)  # the track's last row
    assert np.isnan(d["betas"][4]).all()  # id 5: never estimated
    # a file from before sparkle_joints existed (the network's skeleton was `joints`) still reads
    old = {k: v for k, v in d.items() if k != "sparkle_joints"}
    np.savez(tmp_path / "old.npz", **old)
    assert set(read_bodies(tmp_path / "old.npz")) == set(old)


def test_bodies_transl_follows_the_tracks_final_betas(tmp_path):
    # The capture's shape is a running mean, so a frame's transl was solved against the betas of
    # its time; in the file every frame must use the track's final betas (pelvis unchanged).
    frames = list(with_bodies(synthetic(12, n_tracks=3, n_points=30, id_period=5), nan_track=5))
    last = frames[4]
    nan_row = last.track_ids == 1
    frames[4] = dataclasses.replace(last, bodies=dataclasses.replace(
        last.bodies, **{n: np.where(nan_row.reshape(-1, *[1] * (getattr(last.bodies, n).ndim - 1)), np.nan, getattr(last.bodies, n))
                        for n in Bodies.SHAPES}))  # id 1's last frame has no estimate
    dirs = np.random.default_rng(3).normal(0, 0.05, (3, 10))
    with BodiesWriter(tmp_path / "a.npz") as a, BodiesWriter(tmp_path / "b.npz", pelvis_dirs=dirs) as b:
        for r in frames:
            a.write(r)
            b.write(r)
    plain, moved = read_bodies(tmp_path / "a.npz"), read_bodies(tmp_path / "b.npz")
    np.testing.assert_allclose(plain["betas"][0], 1 + 3 / 100)  # id 1's last finite row (frame 3)
    np.testing.assert_array_equal(plain["betas"], moved["betas"])
    for r in frames:
        for row, tid in enumerate(r.track_ids.tolist()):
            if tid == 5 or not np.isfinite(r.bodies.betas[row]).all():
                continue
            pelvis_then = dirs @ r.bodies.betas[row] + r.bodies.transl[row]
            np.testing.assert_allclose(dirs @ moved["betas"][tid - 1] + moved["transl"][tid - 1, r.frame], pelvis_then, atol=1e-5)
            np.testing.assert_array_equal(plain["transl"][tid - 1, r.frame], r.bodies.transl[row])


_WRITER_RSS = """
import resource, sys, numpy as np
from sportcap.records import Bodies, FrameResult
from sportcap.export.bodies import BodiesWriter
def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
w = BodiesWriter(sys.argv[1])
for f in range(2000):
    ids = np.arange(22, dtype=np.int64) + (f // 50) * 5  # 22 players, ids turning over: 217 in all
    z = np.zeros((22, 3), np.float32)
    b = Bodies(**{n: np.ones((22, *s), np.float32) for n, s in Bodies.SHAPES.items()})
    w.write(FrameResult(f, f * 100_000_000, np.zeros((0, 3), np.float32), np.zeros(0, np.int32), ids, z, z[:, :2], z,
                        np.zeros(22, int), np.ones(22), skeletons=np.ones((22, 24, 3), np.float32), bodies=b))
before = peak_mb()
w.close()
print(before, peak_mb())
"""


def test_bodies_close_does_not_hold_the_dense_arrays(tmp_path):
    # Regression: close() assembled the (K, T, ...) arrays in memory maps whose pages all became
    # resident (peak RSS grew with tracks x frames: 1.6 GB for 236 ids x 6,000 frames). The dense
    # arrays here are 217 x 2,000 x 267 float32 = 463 MB.
    out = subprocess.run([sys.executable, "-c", _WRITER_RSS, str(tmp_path / "bodies.npz")], capture_output=True,
                         text=True, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"}).stdout
    before, after = map(float, out.split())
    assert after - before < 150, (before, after)
    with np.load(tmp_path / "bodies.npz") as z:
        assert z["joints"].shape == (217, 2000, 24, 3) and np.isnan(z["joints"][0, 50:]).all()
        assert (z["transl"][216, 1950:] == 1).all() and np.isnan(z["transl"][216, :1950]).all()


def test_bodies_bad_files(tmp_path):
    junk = tmp_path / "bodies.npz"
    junk.write_text("no zip")
    with pytest.raises(BodiesFormatError, match="bodies.npz"):
        read_bodies(junk)
    with open(junk, "wb") as f:
        np.savez(f, track_ids=np.arange(2), timestamps_ns=np.arange(3))
    with pytest.raises(BodiesFormatError, match="missing"):
        read_bodies(junk)
    with BodiesWriter(tmp_path / "b.npz") as w:
        a, b = with_bodies(synthetic(2, n_points=10))
        w.write(b)
        with pytest.raises(ValueError, match="not after"):
            w.write(a)


def test_rrd_meshes_and_nan_skeletons(body, tmp_path):
    frames = list(with_bodies(synthetic(4, n_tracks=3, n_points=30, skeleton_every=1), nan_track=2))
    with RerunWriter(tmp_path / "s.rrd", body_model=body) as w, FoxgloveWriter(tmp_path / "r.mcap") as m:
        for r in frames:
            w.write(r)
            m.write(r)
    rows: dict[tuple[str, bool], int] = {}
    for chunk in rr.chunk.RrdReader(tmp_path / "s.rrd").store().stream():
        key = (chunk.entity_path, chunk.is_static)
        rows[key] = rows.get(key, 0) + chunk.num_rows
    for tid in (1, 3):
        assert rows.get((f"/players/{tid}/mesh", False)) == 4 and rows.get((f"/players/{tid}/mesh", True)) == 1
    assert ("/players/2/skeleton", False) not in rows and ("/players/2/mesh", False) not in rows  # NaN: not drawn
