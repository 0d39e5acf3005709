"""sportcap.formats.lidar_mcap: round trips, stock-reader compatibility, damaged and foreign logs."""

import base64
import json
import os
import shutil
import subprocess

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory

from sportcap.formats import lidar_mcap as lm
from sportcap.formats.lidar_mcap import (
    LidarLogError,
    LidarMcapWriter,
    read,
    read_poses,
    sweep_count,
)
from sportcap.formats.lidar_mcap.pointcloud import _CloudEncoder
from sportcap.formats.lidar_mcap.schema import _POINT_FIELDS
from sportcap.records import SensorFrame, SensorPose

S = 1_000_000_000


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


POSES = [
    SensorPose("north", [10.0, -3.5, 4.25], rot_z(0.3) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])),
    SensorPose("south", [-10.0, 3.5, 4.0], rot_z(np.pi)),
]


def make_frame(sensor, stamp, n, seed, labels=True):
    rng = np.random.default_rng(seed)
    return SensorFrame(
        sensor=sensor,
        stamp_ns=stamp,
        points=rng.normal(0, 20, (n, 3)).astype(np.float32),
        intensity=rng.random(n, dtype=np.float32) * 255,
        time_offset_ns=rng.integers(0, 100_000_000, n).astype(np.uint32),
        ring=rng.integers(0, 128, n).astype(np.uint16),
        labels=np.stack([rng.integers(-1, 22, n), rng.integers(-1, 24, n)], 1).astype(np.int16) if labels else None,
    )


def make_frames(count=4, n=3000):
    """count frames of both sensors 100 ms apart; south unlabelled; one empty sweep."""
    frames = []
    for k in range(count):
        frames.append(make_frame("north", 5 * S + k * S // 10, n + k, seed=k))
        frames.append(make_frame("south", 5 * S + k * S // 10 + 3_000_000, 0 if k == 1 else n - k, seed=100 + k, labels=False))
    return frames


def write_log(path, frames, **kw):
    with LidarMcapWriter(path, POSES, {"venue": "test pitch", "sport": "football"}, **kw) as w:
        for f in frames:
            w.write(f)
    return path


def assert_same(a: SensorFrame, b: SensorFrame):
    assert (a.sensor, a.stamp_ns) == (b.sensor, b.stamp_ns)
    for k in ("points", "intensity", "time_offset_ns", "ring"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y), k
    if a.labels is None:
        assert b.labels is None
    else:
        assert b.labels.dtype == np.int16 and np.array_equal(a.labels, b.labels)


def collect(path):
    """The sweeps and the problems' lines; read() hands on_error Problem records."""
    errors = []
    return list(read(path, on_error=lambda p: errors.append(str(p)))), errors


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    frames = make_frames()
    return write_log(str(tmp_path_factory.mktemp("log") / "match.mcap"), frames), frames


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_is_exact(tmp_path, compression):
    frames = make_frames()
    path = write_log(str(tmp_path / "a.mcap"), frames, compression=compression)
    got, errors = collect(path)
    assert errors == []
    assert len(got) == len(frames)
    for a, b in zip(frames, got):
        assert_same(a, b)
    poses = read_poses(path)
    assert set(poses) == {"north", "south"}
    for p in POSES:
        assert np.allclose(poses[p.sensor].translation, p.translation, atol=1e-12)
        assert np.allclose(poses[p.sensor].rotation, p.rotation, atol=1e-12)
    assert os.listdir(tmp_path) == ["a.mcap"]  # no temporary left behind


def test_stock_mcap_readers_decode_it(log):
    path, frames = log
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/tf", "/lidar/north/points", "/lidar/south/points", "/lidar/north/labels"}
        decoded = list(reader.iter_decoded_messages(topics=["/lidar/north/points", "/lidar/north/labels"]))
    assert len(decoded) == 8
    north = [f for f in frames if f.sensor == "north"]
    for (schema, channel, message, msg), frame in zip(decoded[::2], north):
        assert schema.name == "sensor_msgs/msg/PointCloud2" and schema.encoding == "ros2msg"
        assert channel.message_encoding == "cdr"
        assert msg.header.frame_id == "north"
        assert msg.header.stamp.sec * S + msg.header.stamp.nanosec == frame.stamp_ns
        assert message.log_time == message.publish_time == frame.stamp_ns
        assert [(fl.name, fl.offset, fl.datatype, fl.count) for fl in msg.fields] == [
            ("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("intensity", 12, 7, 1), ("t", 16, 6, 1), ("ring", 20, 4, 1)
        ]
        assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, len(frame.points), 22, 22 * len(frame.points))
        assert msg.is_dense and not msg.is_bigendian and len(msg.data) == msg.row_step
    for (_s, _c, _m, msg), frame in zip(decoded[1::2], north):
        assert [(fl.name, fl.offset, fl.datatype) for fl in msg.fields] == [("player", 0, 3), ("part", 2, 3)]
        assert msg.width == len(frame.points) and msg.point_step == 4 and msg.header.frame_id == "north"

    with open(path, "rb") as f:
        tf = [json.loads(m.data) for _s, _c, m in make_reader(f).iter_messages(topics=["/tf"])]
    assert [t["child_frame_id"] for t in tf] == ["north", "south"]
    assert all(t["parent_frame_id"] == "venue" for t in tf)
    assert tf[0]["timestamp"] == {"sec": 5, "nsec": 0}
    q = tf[1]["rotation"]
    assert np.allclose([q["x"], q["y"], q["z"], abs(q["w"])], [0, 0, 1, 0], atol=1e-12)  # 180 deg about z

    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["sportcap.session"] == {"venue": "test pitch", "sport": "football"}
    north_meta = json.loads(meta["sportcap.sensors"]["north"])
    assert north_meta["translation"] == POSES[0].translation.tolist()
    assert north_meta["rotation"] == POSES[0].rotation.tolist()

    with open(path, "rb") as f:  # data-section and chunk CRCs hold
        n = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False))
    assert n == 2 + len(frames) + 4


def test_cdr_matches_mcap_ros2_serializer():
    from mcap_ros2._dynamic import serialize_dynamic

    encode = serialize_dynamic("sensor_msgs/msg/PointCloud2", lm.POINTCLOUD2_DEFINITION)["sensor_msgs/msg/PointCloud2"]
    data = bytes(range(22)) * 3
    for frame_id in ("a", "north", "abcd"):  # every string padding case
        enc = _CloudEncoder(frame_id, _POINT_FIELDS, 22)
        ours = b"".join(bytes(p) for p in enc.parts(12 * S + 345, 3, data))
        theirs = encode(
            {
                "header": {"stamp": {"sec": 12, "nanosec": 345}, "frame_id": frame_id},
                "height": 1, "width": 3,
                "fields": [{"name": n, "offset": o, "datatype": d, "count": 1} for n, o, d in _POINT_FIELDS],
                "is_bigendian": False, "point_step": 22, "row_step": 66, "data": data, "is_dense": True,
            }
        )
        assert ours == theirs


def test_tf_repeats_every_10_s_of_log_time(tmp_path):
    frames = [make_frame("north", 5 * S + k * S, 10, k) for k in range(25)]
    path = write_log(str(tmp_path / "long.mcap"), frames)
    with open(path, "rb") as f:
        times = [m.log_time for _s, _c, m in make_reader(f).iter_messages(topics=["/tf"])]
    assert times == [5 * S] * 2 + [15 * S] * 2 + [25 * S] * 2


@pytest.fixture(scope="module")
def big_log(tmp_path_factory):
    """16 sweeps of 30k points: 660 kB a message, so several 4 MiB chunks."""
    frames = [make_frame("north", 5 * S + k * S // 10, 30_000, k, labels=False) for k in range(16)]
    return write_log(str(tmp_path_factory.mktemp("big") / "big.mcap"), frames), frames


def test_sweep_count_reads_the_summary_and_gives_none_without_one(tmp_path):
    """The progress bar's total: the busiest points topic's messages (labels topics not counted);
    None for a log cut before its summary."""
    path = write_log(tmp_path / "a.mcap", make_frames(count=5))
    assert sweep_count(path) == 5
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert sweep_count(cut) is None
    assert sweep_count(tmp_path / "missing.mcap") is None


@pytest.mark.parametrize("keep", [0.55, 0.9, -10])
def test_truncated_file_yields_the_good_prefix_then_reports(tmp_path, big_log, keep):
    path, frames = big_log
    data = open(path, "rb").read()
    cut = str(tmp_path / "cut.mcap")
    with open(cut, "wb") as f:
        f.write(data[: int(len(data) * keep) if keep > 0 else len(data) + keep])
    got, errors = collect(cut)
    if keep > 0:
        assert 0 < len(got) < len(frames) and "Chunk record" in errors[0]
    else:  # cut in the footer: every message was read
        assert len(got) == len(frames)
    for a, b in zip(frames, got):
        assert_same(a, b)
    assert len(errors) == 1 and errors[0].startswith(f"{cut}: truncated after ")
    with pytest.raises(LidarLogError, match="truncated after"):
        n = 0
        for _ in read(cut):
            n += 1
    assert n == len(got)


def test_corrupted_chunk_byte_is_reported_and_the_rest_read(tmp_path, big_log):
    path, frames = big_log
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    victim = chunks[1]
    data = bytearray(open(path, "rb").read())
    data[victim.chunk_start_offset + victim.chunk_length // 2] ^= 0x55
    bad = str(tmp_path / "bad.mcap")
    open(bad, "wb").write(data)
    got, errors = collect(bad)
    assert len(errors) == 1, errors
    assert errors[0].startswith(f"{bad}: chunk at byte {victim.chunk_start_offset} ")
    assert "CRC" in errors[0] or "decompress" in errors[0]
    assert "/lidar/north/points" in errors[0]
    stamps = {f.stamp_ns for f in got}
    lost = [f for f in frames if f.stamp_ns not in stamps]
    assert 1 <= len(lost) <= 8 and len(got) + len(lost) == len(frames)
    by_stamp = {f.stamp_ns: f for f in frames}
    for f in got:
        assert_same(by_stamp[f.stamp_ns], f)

    # A byte of a chunk's header (its start time) is outside the chunk CRC: the data-section CRC
    # catches it, and the messages themselves are intact.
    data = bytearray(open(path, "rb").read())
    data[victim.chunk_start_offset + 9] ^= 0x01
    open(bad, "wb").write(data)
    got, errors = collect(bad)
    assert len(got) == len(frames)
    assert len(errors) == 1 and "data section CRC mismatch" in errors[0]


def test_nan_points_dropped_and_counted_once_per_sensor(tmp_path):
    frames = make_frames(count=3)
    bad = []
    for f in frames:
        if f.sensor == "north":
            pts = f.points.copy()
            pts[[1, 5]] = np.nan
            pts[7, 2] = np.inf
            f = SensorFrame(f.sensor, f.stamp_ns, pts, f.intensity, f.time_offset_ns, f.ring, f.labels)
        bad.append(f)
    path = write_log(str(tmp_path / "nan.mcap"), bad)
    got, errors = collect(path)
    assert errors == [f"{path}: /lidar/north/points: dropped 9 non-finite points in 3 messages"]
    keep = np.ones(len(bad[0].points), bool)
    keep[[1, 5, 7]] = False
    g = got[0]
    assert np.array_equal(g.points, bad[0].points[keep]) and np.array_equal(g.labels, bad[0].labels[keep])
    assert np.array_equal(g.ring, bad[0].ring[keep])
    assert_same(bad[1], got[1])
    with pytest.raises(LidarLogError, match="dropped 9 non-finite"):  # raised after every frame
        seen = []
        for f in read(path):
            seen.append(f)
    assert len(seen) == len(bad)


POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"


def cloud_msg(frame_id, stamp, fields, step, data, height=1, width=None, row_step=None, big=False):
    width = len(data) // step // height if width is None else width
    return {
        "header": {"stamp": {"sec": stamp // S, "nanosec": stamp % S}, "frame_id": frame_id},
        "height": height, "width": width,
        "fields": [{"name": n, "offset": o, "datatype": d, "count": 1} for n, o, d in fields],
        "is_bigendian": big, "point_step": step, "row_step": row_step or width * step, "data": data, "is_dense": False,
    }


def test_foreign_pointcloud2_layouts(tmp_path):
    from mcap_ros2.writer import Writer as Ros2Writer

    rng = np.random.default_rng(3)
    n = 50
    xyz = rng.normal(size=(n, 3))
    # FLOAT64 xyz after an extra field, reflectivity ignored, no intensity/t, ring as UINT8, padding.
    odt = np.dtype({"names": ["refl", "x", "y", "z", "ring"], "formats": ["<u2", "<f8", "<f8", "<f8", "u1"],
                    "offsets": [0, 8, 16, 24, 33], "itemsize": 40})
    a = np.zeros(n, odt)
    a["x"], a["y"], a["z"], a["ring"], a["refl"] = *xyz.T, np.arange(n) % 16, 7
    fields_a = [("refl", 0, 4), ("x", 8, 8), ("y", 16, 8), ("z", 24, 8), ("ring", 33, 2)]
    # An organised 2 x 25 cloud in big-endian with 8 bytes of padding at the end of each row.
    bdt = np.dtype({"names": ["t", "x", "y", "z", "intensity"], "formats": [">u4", ">f4", ">f4", ">f4", ">f4"],
                    "offsets": [0, 4, 8, 12, 16], "itemsize": 20})
    b = np.zeros(n, bdt)
    b["x"], b["y"], b["z"], b["t"], b["intensity"] = *xyz.T, np.arange(n) * 1000, np.arange(n) / 2
    rows = b.reshape(2, 25)
    data_b = b"".join(r.tobytes() + b"\xee" * 8 for r in rows)
    fields_b = [("t", 0, 6), ("x", 4, 7), ("y", 8, 7), ("z", 12, 7), ("intensity", 16, 7)]
    path = str(tmp_path / "ros.mcap")
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef(POINTCLOUD2, lm.POINTCLOUD2_DEFINITION)
        w.write_message("/ouster/points", schema, cloud_msg("os_lidar", 7 * S, fields_a, 40, a.tobytes()), 7 * S)
        w.write_message("/velo/points", schema, cloud_msg("", 8 * S, fields_b, 20, data_b, height=2, width=25,
                                                          row_step=25 * 20 + 8, big=True), 8 * S)
        w.finish()
    got, errors = collect(path)
    assert errors == []
    f0, f1 = got
    assert (f0.sensor, f0.stamp_ns) == ("os_lidar", 7 * S)
    assert np.array_equal(f0.points, xyz.astype(np.float32))
    assert np.array_equal(f0.ring, np.arange(n) % 16) and not f0.intensity.any() and not f0.time_offset_ns.any()
    assert (f1.sensor, f1.stamp_ns) == ("/velo/points", 8 * S)  # no frame_id: the topic
    assert np.array_equal(f1.points, xyz.astype(np.float32))
    assert np.array_equal(f1.time_offset_ns, np.arange(n) * 1000) and np.array_equal(f1.intensity, np.arange(n) / 2)
    assert not f1.ring.any()


def raw_log(path, channels):
    """A log written with the plain mcap Writer: channels = [(topic, schema name, schema encoding,
    schema data, message encoding, [(log_time, bytes), ...])]."""
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start()
        for topic, name, senc, sdata, menc, messages in channels:
            sid = w.register_schema(name, senc, sdata) if name else 0
            cid = w.register_channel(topic, menc, sid)
            for t, data in messages:
                w.add_message(cid, t, data, t)
        w.finish()
    return path


def foxglove_cloud(stamp, frame_id, xyz, pose=None):
    pts = np.zeros(len(xyz), np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("pad", "<f4"), ("intensity", "<f8")]))
    pts["x"], pts["y"], pts["z"] = xyz.T
    pts["intensity"] = 3.5
    msg = {
        "timestamp": {"sec": stamp // S, "nsec": stamp % S},
        "frame_id": frame_id,
        "point_stride": 24,
        "fields": [{"name": "x", "offset": 0, "type": 7}, {"name": "y", "offset": 4, "type": 7},
                   {"name": "z", "offset": 8, "type": 7}, {"name": "intensity", "offset": 16, "type": 8}],
        "data": base64.b64encode(pts.tobytes()).decode(),
    }
    if pose is not None:
        msg["pose"] = pose
    return msg


def test_foxglove_pointcloud_json(tmp_path):
    xyz = np.random.default_rng(4).normal(size=(40, 3)).astype(np.float32)
    pose = {"position": {"x": 1.0, "y": 2.0, "z": 3.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 1.0, "w": 0.0}}
    path = raw_log(
        str(tmp_path / "fox.mcap"),
        [("/cloud", "foxglove.PointCloud", "jsonschema", b"{}", "json",
          [(1 * S, json.dumps(foxglove_cloud(1 * S, "lidar_a", xyz)).encode()),
           (2 * S, json.dumps(foxglove_cloud(2 * S, "lidar_a", xyz, pose)).encode())])],
    )
    got, errors = collect(path)
    assert errors == []
    assert [(f.sensor, f.stamp_ns) for f in got] == [("lidar_a", 1 * S), ("lidar_a", 2 * S)]
    assert np.array_equal(got[0].points, xyz) and np.all(got[0].intensity == 3.5)
    rotated = xyz * np.array([-1, -1, 1], np.float32) + np.array([1, 2, 3], np.float32)  # 180 deg about z
    assert np.allclose(got[1].points, rotated, atol=1e-5)


def test_foxglove_pointcloud_protobuf(tmp_path, monkeypatch):
    pb = pytest.importorskip("foxglove_schemas_protobuf.PointCloud_pb2")
    from google.protobuf import descriptor_pb2

    def descriptor_set(file):
        out, seen = descriptor_pb2.FileDescriptorSet(), set()

        def add(fd):
            if fd.name not in seen:
                seen.add(fd.name)
                for dep in fd.dependencies:
                    add(dep)
                fd.CopyToProto(out.file.add())

        add(file)
        return out.SerializeToString()

    xyz = np.arange(30, dtype=np.float32).reshape(10, 3)
    m = pb.PointCloud(frame_id="lidar_p", point_stride=12, data=xyz.tobytes())
    m.timestamp.seconds, m.timestamp.nanos = 3, 500
    for i, c in enumerate("xyz"):
        m.fields.add(name=c, offset=4 * i, type=7)
    m.pose.position.z = 1.0
    m.pose.orientation.w = 1.0
    path = raw_log(
        str(tmp_path / "pb.mcap"),
        [("/lidar/p/points", "foxglove.PointCloud", "protobuf", descriptor_set(pb.DESCRIPTOR), "protobuf",
          [(3 * S, m.SerializeToString())])],
    )
    got, errors = collect(path)
    assert errors == []
    assert (got[0].sensor, got[0].stamp_ns) == ("lidar_p", 3 * S + 500)
    assert np.array_equal(got[0].points, xyz + np.array([0, 0, 1], np.float32))

    monkeypatch.setattr("sportcap.formats.lidar_mcap.reader._protobuf_decoder", lambda: None)
    got, errors = collect(path)
    assert got == [] and len(errors) == 1 and "foxglove-schemas-protobuf" in errors[0] and "/lidar/p/points" in errors[0]


def test_bad_messages_unknown_schemas_and_disorder_are_reported(tmp_path):
    from mcap_ros2._dynamic import serialize_dynamic

    encode = serialize_dynamic(POINTCLOUD2, lm.POINTCLOUD2_DEFINITION)[POINTCLOUD2]
    fields = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)]
    # logged in time order, their header stamps not: read in log-time order, the stamps reported
    good = [(k * S, encode(cloud_msg("a", t * S, fields, 12, np.full((5, 3), t, np.float32).tobytes())))
            for k, t in zip((1, 2, 3), (1, 3, 2))]
    short = encode(cloud_msg("a", 4 * S, fields, 12, bytes(12 * 4), width=5))  # 5 points, data for 4
    path = raw_log(
        str(tmp_path / "mixed.mcap"),
        [
            ("/lidar/a/points", POINTCLOUD2, "ros2msg", lm.POINTCLOUD2_DEFINITION.encode(), "cdr",
             good + [(4 * S, short), (5 * S, short), (6 * S, b"\0\1\0\0junk")]),
            ("/lidar/b/points", "std_msgs/msg/String", "ros2msg", b"string data", "cdr", [(1 * S, b"\0\1\0\0")]),
            ("/camera/image", "sensor_msgs/msg/Image", "ros2msg", b"", "cdr", [(1 * S, b"x")]),
        ],
    )
    got, errors = collect(path)
    assert [f.stamp_ns for f in got] == [1 * S, 3 * S, 2 * S]  # passed through as logged
    assert all(e.startswith(f"{path}: ") for e in errors)
    text = "\n".join(errors)
    assert len(errors) == 4, text
    assert "/lidar/b/points: unknown schema 'std_msgs/msg/String'" in text
    assert "sensor a: stamps go back" in text
    assert "/lidar/a/points: undecodable message skipped (1x5 points of 12 bytes" in text
    assert "/lidar/a/points: 2 more undecodable messages skipped" in text
    assert "camera" not in text  # not a LiDAR topic: ignored quietly


def test_labels_of_the_wrong_length_are_reported_and_the_sweep_kept(tmp_path):
    """A labels message whose rows do not match its points message: one damage problem naming the
    labels topic, the sweep read without labels, nothing raised out of read() (a regression test)."""
    from mcap_ros2._dynamic import serialize_dynamic

    encode = serialize_dynamic(POINTCLOUD2, lm.POINTCLOUD2_DEFINITION)[POINTCLOUD2]
    xyz = np.arange(15, dtype=np.float32).reshape(5, 3)
    points = encode(cloud_msg("a", 2 * S, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], 12, xyz.tobytes()))
    labels = encode(cloud_msg("a", 2 * S, [("player", 0, 3), ("part", 2, 3)], 4, bytes(4 * 4)))  # 4 rows
    schema = lm.POINTCLOUD2_DEFINITION.encode()
    path = raw_log(str(tmp_path / "labels.mcap"), [
        ("/lidar/a/labels", POINTCLOUD2, "ros2msg", schema, "cdr", [(2 * S, labels)]),
        ("/lidar/a/points", POINTCLOUD2, "ros2msg", schema, "cdr", [(2 * S, points)]),
    ])
    problems = []
    got = list(read(path, on_error=problems.append))
    assert [(f.sensor, f.stamp_ns, f.labels) for f in got] == [("a", 2 * S, None)]
    assert np.array_equal(got[0].points, xyz)
    assert [(p.kind, p.damaged, p.message) for p in problems] == [
        ("undecodable", True, "/lidar/a/labels: undecodable message skipped (4 label rows for 5 points)")]


def test_bench_codec_part_agrees_with_mcap_ros2(capsys):
    """tools/bench_mcap.py's codec comparison runs, and checks ours against mcap_ros2 as it goes."""
    from conftest import load_tool

    load_tool("bench_mcap").main(["--only", "codec", "--points", "640", "--codec-repeats", "3"])
    out = capsys.readouterr().out
    assert "one 640-point PointCloud2" in out and "decode: mcap_ros2 / ours" in out


def test_labels_wait_for_their_points_and_frames_without_labels_pass(tmp_path):
    frames = [make_frame("north", 5 * S + k * S // 10, 100, k, labels=k != 1) for k in range(3)]
    path = write_log(str(tmp_path / "l.mcap"), frames)
    got, errors = collect(path)
    assert errors == []
    for a, b in zip(frames, got):
        assert_same(a, b)


def test_exception_inside_with_leaves_no_file(tmp_path):
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError, match="boom"):
        with LidarMcapWriter(path, POSES) as w:
            w.write(make_frame("north", S, 1000, 0))
            raise RuntimeError("boom")
    assert os.listdir(tmp_path) == []


def test_writer_refuses_bad_input_without_breaking_the_log(tmp_path):
    path = str(tmp_path / "w.mcap")
    with pytest.raises(ValueError, match="not a rotation"):
        LidarMcapWriter(path, [SensorPose("a", [0, 0, 0], np.diag([1.0, 1.0, 2.0]))])
    with pytest.raises(ValueError, match="sensor name"):
        LidarMcapWriter(path, [SensorPose("north-1", [0, 0, 0], np.eye(3))])
    assert os.listdir(tmp_path) == []
    with LidarMcapWriter(path, POSES) as w:
        w.write(make_frame("north", 2 * S, 10, 0))
        with pytest.raises(ValueError, match="before the previous"):
            w.write(make_frame("north", 1 * S, 10, 1))
        with pytest.raises(ValueError, match="unknown sensor"):
            w.write(make_frame("east", 3 * S, 10, 1))
        w.write(make_frame("north", 3 * S, 10, 2))
    got, errors = collect(path)
    assert [f.stamp_ns for f in got] == [2 * S, 3 * S] and errors == []
    with pytest.raises(ValueError, match="labels must have shape"):
        SensorFrame("a", 0, np.zeros((3, 3)), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="does not fit uint16"):
        SensorFrame("a", 0, np.zeros((1, 3)), np.zeros(1), np.zeros(1), [70000])


def test_not_an_mcap_file(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_bytes(b"this is not a log\n" * 10)
    with pytest.raises(LidarLogError, match=f"{path}: not an MCAP file"):
        list(read(path))
    errors = []
    assert list(read(path, errors.append)) == [] and len(errors) == 1 and str(path) in str(errors[0])
    with pytest.raises(LidarLogError, match=str(path)):
        read_poses(path)


def test_read_poses_falls_back_to_metadata(tmp_path, log):
    path, _ = log
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    bare = str(tmp_path / "bare.mcap")
    with open(bare, "wb") as f:
        w = McapWriter(f)
        w.start()
        w.add_metadata("sportcap.sensors", meta["sportcap.sensors"])
        w.finish()
    poses = read_poses(bare)
    for p in POSES:  # the metadata copy is exact
        assert np.array_equal(poses[p.sensor].rotation, p.rotation)
        assert np.array_equal(poses[p.sensor].translation, p.translation)


@pytest.mark.skipif(shutil.which("rerun") is None, reason="rerun-sdk not installed")
def test_rerun_converts_the_log(tmp_path, log):
    path, _ = log
    rrd = tmp_path / "log.rrd"
    # A private config home: rerun's first run writes analytics settings there.
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path), XDG_DATA_HOME=str(tmp_path), XDG_CACHE_HOME=str(tmp_path))
    run = subprocess.run(["rerun", "mcap", "convert", path, "-o", str(rrd)], env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    stats = subprocess.run(["rerun", "rrd", "print", str(rrd)], env=env, capture_output=True, text=True, timeout=120)
    assert stats.returncode == 0, stats.stderr
    lines = [ln for ln in stats.stdout.splitlines() if "/lidar/north/points" in ln]
    assert any("Points3D:positions" in ln for ln in lines)
