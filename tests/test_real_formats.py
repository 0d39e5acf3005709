"""Readers of real recordings (sportcap.formats: ouster, velodyne, rosbag, pcd; open_log's
recognition by content), `sportcap convert`, and ingest's time slots, counts and clock jumps.

The real files are the public test fixtures in ../shared/data/real (or $SPORTCAP_REAL); their
tests are skipped without it. Every count is checked against the vendor decoder's own (ouster-sdk,
velodyne-decoder, pypcd4). ROS bags are written here with rosbags' writers in the drivers' layouts.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from sportcap.errors import InputError
from sportcap.formats import lidar_mcap, open_log, recognise
from sportcap.ingest import IngestCounts, group
from sportcap.records import Detections, SensorFrame, SensorPose

REAL = Path(os.environ.get("SPORTCAP_REAL", Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"no real recordings at {REAL}")


def _real(folder: str, pattern: str) -> list[Path]:
    return sorted((REAL / folder).glob(pattern)) if REAL.is_dir() else []


OUSTER = _real("ouster-sdk", "*.pcap")
VELODYNE = _real("velodyne", "*.pcap")
PCDS = _real("nebula", "*.pcd")
BAG = REAL / "nebula" / "vlp16_bag"
ALL = [*OUSTER, *VELODYNE, *PCDS, *([BAG] if BAG.is_dir() else [])]
_READ: dict[Path, tuple] = {}


def _read(path: Path) -> tuple:
    """(source, sweeps, reports) through the dispatcher, once per file."""
    if path not in _READ:
        if path.suffix == ".pcap" and path.parent.name == "ouster-sdk":
            pytest.importorskip("ouster.sdk")
        reports: list[str] = []
        src = open_log(path)
        _READ[path] = (src, list(src.read(on_error=lambda p: reports.append(str(p)))), reports)
    return _READ[path]


def _identity_calibration(tmp: Path, sensors) -> Path:
    p = tmp / "calibration.yaml"
    p.write_text(
        yaml.safe_dump(
            {"sensors": {s: {"translation": [0, 0, 0], "rotation": np.eye(3).tolist()} for s in sensors}}
        )
    )
    return p


# --------------------------------------------------------------------------------------------
# Real files against their vendors' decoders


@needs_real
@pytest.mark.parametrize("path", OUSTER, ids=lambda p: p.stem)
def test_ouster_pcaps_read_as_ouster_sdk_decodes_them(path):
    """Points, times and rings equal ouster-sdk's own XYZLut / destagger of the same scans, pixel
    for pixel, zero ranges dropped; the intensity is SIGNAL, or REFLECTIVITY without it."""
    sdk = pytest.importorskip("ouster.sdk")
    core = sdk.core
    src, frames, reports = _read(path)
    assert reports == [] and src.kind == "Ouster pcap"
    vendor = sdk.open_source(str(path), meta=[str(path.with_suffix(".json"))])
    info = vendor.sensor_info[0]
    assert src.sensors == (f"os_{info.sn}",) and src.period_ns == round(1e9 / info.format.fps)
    lut = core.XYZLut(info, use_extrinsics=False)
    scans = [s[0] for s in vendor if s[0] is not None]
    assert [len(f.points) for f in frames] == [int((s.field(core.ChanField.RANGE) > 0).sum()) for s in scans]
    for f, s in zip(frames, scans):
        rng = core.destagger(info, s.field(core.ChanField.RANGE))
        valid = rng.ravel() > 0
        np.testing.assert_allclose(
            f.points, core.destagger(info, lut(s.field(core.ChanField.RANGE))).reshape(-1, 3)[valid], atol=2e-4
        )
        ts = np.broadcast_to(np.asarray(s.timestamp, np.int64), rng.shape)
        times = core.destagger(info, np.ascontiguousarray(ts)).ravel()[valid]
        np.testing.assert_array_equal(f.stamp_ns + f.time_offset_ns.astype(np.int64), times)
        np.testing.assert_array_equal(f.ring, np.repeat(np.arange(rng.shape[0]), rng.shape[1])[valid])
        field = core.ChanField.SIGNAL if s.has_field(core.ChanField.SIGNAL) else core.ChanField.REFLECTIVITY
        np.testing.assert_array_equal(f.intensity, core.destagger(info, s.field(field)).ravel()[valid])


@needs_real
@pytest.mark.parametrize("path", VELODYNE, ids=lambda p: p.stem)
def test_velodyne_pcaps_read_as_velodyne_decoder_decodes_them(path):
    vd = pytest.importorskip("velodyne_decoder")
    _src, frames, reports = _read(path)
    vendor = list(vd.read_pcap(str(path), vd.Config(timestamp_first_packet=True), as_pcl_structs=True))
    assert [len(f.points) for f in frames] == [len(p) for _, p in vendor]
    fixed = any("decoded as the VLP-16" in r for r in reports)
    for f, (stamp, p) in zip(frames, vendor):
        assert f.stamp_ns == round(stamp.device * 1e9)
        if not fixed:  # the decoder's own model: identical points, times and rings
            np.testing.assert_array_equal(
                f.time_offset_ns, np.round(p["time"].astype(np.float64) * 1e9).astype(np.uint32)
            )
            np.testing.assert_array_equal(f.points, np.stack([p["x"], p["y"], p["z"]], 1))
            np.testing.assert_array_equal(f.ring, p["ring"])
            np.testing.assert_array_equal(f.intensity, p["intensity"])


@needs_real
@pytest.mark.parametrize("path", OUSTER + VELODYNE, ids=lambda p: p.stem)
def test_the_range_image_is_numbered_in_the_drivers_order(path):
    # ouster-ros images come ring by ring, Velodyne packets firing by firing: the background model
    # numbers its cells the same way (the scatter walks memory forward), and the other order of
    # the same returns gives the same moving returns and background.
    from sportcap.detect.background import RangeBackground

    _src, frames, _ = _read(path)
    bgs = {True: RangeBackground(), False: RangeBackground()}
    for f in frames[:3]:
        if path in VELODYNE:  # ring by ring, each in firing order
            flip = np.lexsort((np.arange(len(f.ring)), f.ring))
        else:  # column by column: each return's place along its ring's run, then the ring
            rings, first = np.unique(f.ring, return_index=True)
            place = np.arange(len(f.ring)) - first[np.searchsorted(rings, f.ring)]
            flip = np.lexsort((f.ring, place))
        own = bgs[True].apply("s", f.stamp_ns, f.points, f.ring)
        other = bgs[False].apply("s", f.stamp_ns, f.points[flip], f.ring[flip])
        assert np.array_equal(own[flip], other)
    assert bgs[True].layout("s").by_column == (path in VELODYNE) != bgs[False].layout("s").by_column
    assert np.array_equal(bgs[True].background("s"), bgs[False].background("s"))


def _floor_fraction(xyz: np.ndarray) -> float:
    """Fraction of the lowest 40 % of points within 5 cm of the best plane through them (RANSAC)."""
    low = xyz[xyz[:, 2] < np.percentile(xyz[:, 2], 40)].astype(np.float64)
    rng = np.random.default_rng(0)
    best = 0
    for _ in range(300):
        a, b, c = low[rng.choice(len(low), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) > 1e-9:
            best = max(best, int((np.abs((low - a) @ (n / np.linalg.norm(n))) < 0.05).sum()))
    return best / len(low)


@needs_real
def test_an_early_vlp16_that_calls_itself_hdl32e_is_decoded_as_a_vlp16():
    """velodyne_vlp16.pcap's packets carry HDL-32E's model byte but come every 1.33 ms (a VLP-16's
    24 firings; an HDL-32E's come every 0.55 ms). Decoded as a VLP-16: 16 rings within +-15
    degrees and a flat floor under half the low points; with HDL-32E's geometry the floor is gone."""
    vd = pytest.importorskip("velodyne_decoder")
    path = REAL / "velodyne" / "velodyne_vlp16.pcap"
    src, frames, reports = _read(path)
    assert src.sensors == ("vlp16",) and sum("decoded as the VLP-16" in r for r in reports) == 1
    f = frames[0]
    assert f.ring.max() == 15
    elevation = np.degrees(np.arctan2(f.points[:, 2], np.hypot(f.points[:, 0], f.points[:, 1])))
    assert -15.5 < elevation.min() and elevation.max() < 15.5
    as_hdl32 = next(iter(vd.read_pcap(str(path), vd.Config(), as_pcl_structs=True)))[1]
    assert _floor_fraction(f.points) > 0.4
    assert _floor_fraction(np.stack([as_hdl32[c] for c in "xyz"], 1)) < 0.1


@needs_real
def test_the_ros2_bag_of_velodyne_packets_reads_as_velodyne_decoder_decodes_it():
    vd = pytest.importorskip("velodyne_decoder")
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from sportcap.formats.rosbag import VELODYNE_MSGS, VELODYNE_SCAN

    src, frames, reports = _read(BAG)
    assert src.kind == "ROS 2 bag (sqlite3 storage)" and src.sensors == ("velodyne",) and src.sweep_count == 4
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(VELODYNE_MSGS, VELODYNE_SCAN))
    decoder, counts, rings = vd.ScanDecoder(vd.Config(timestamp_first_packet=True)), [], []
    with Reader(BAG) as r:
        for conn, _t, raw in r.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            packets = vd.PacketVector()
            for p in msg.packets:
                packets.append(vd.VelodynePacket(p.stamp.sec + p.stamp.nanosec * 1e-9, p.data.tobytes()))
            _stamp, pts = decoder.decode(packets, True)
            counts.append(len(pts))
            rings.append(pts["ring"])
    assert [len(f.points) for f in frames] == counts and reports == []
    for f, ring in zip(frames, rings):
        np.testing.assert_array_equal(f.ring, ring)
    assert all(0 < f.time_offset_ns.max() < 110_000_000 for f in frames)


@needs_real
@pytest.mark.parametrize("path", PCDS, ids=lambda p: p.stem)
def test_pcd_files_read_as_pypcd4_reads_them(path):
    from pypcd4 import PointCloud

    src, frames, _ = _read(path)
    pc = PointCloud.from_path(path).pc_data
    assert len(frames) == 1 and len(frames[0].points) == len(pc)
    assert frames[0].stamp_ns == int(path.stem.rsplit("_", 1)[1])  # nebula names its PCDs by their ns stamp
    assert src.sensors == (path.stem.rsplit("_", 1)[0],)
    np.testing.assert_array_equal(frames[0].points, np.stack([pc[c] for c in "xyz"], 1))
    if "channel" in pc.dtype.names:  # nebula's fields: channel as the ring, time_stamp (ns) as the time
        np.testing.assert_array_equal(frames[0].ring, pc["channel"])
        np.testing.assert_array_equal(frames[0].time_offset_ns, pc["time_stamp"])
        np.testing.assert_array_equal(frames[0].intensity, pc["intensity"])


@needs_real
@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_every_real_file_converts_and_reads_back(path, tmp_path):
    """sportcap convert writes the project's MCAP; lidar_mcap.read gives back every sweep with its
    stamp, points, times, rings and intensities."""
    from sportcap.convert import convert

    src, frames, _ = _read(path)
    out = tmp_path / "session.mcap"
    s = convert(path, out, calibration=_identity_calibration(tmp_path, src.sensors), progress=False)
    assert s["sweeps"] == len(frames) and s["points"] == sum(len(f.points) for f in frames)
    back = list(lidar_mcap.read(out))
    assert [(b.sensor, b.stamp_ns, len(b.points)) for b in back] == [
        (f.sensor, f.stamp_ns, len(f.points)) for f in frames
    ]
    for b, f in zip(back, frames):
        np.testing.assert_array_equal(b.points, f.points)
        np.testing.assert_array_equal(b.time_offset_ns, f.time_offset_ns)
        np.testing.assert_array_equal(b.ring, f.ring)
        np.testing.assert_array_equal(b.intensity, f.intensity)
    assert set(lidar_mcap.read_poses(out)) == set(src.sensors)


@needs_real
@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_every_real_file_is_processed_with_no_sweep_lost(path, tmp_path):
    """`sportcap process` (in process, tracking only) makes one frame per sweep of each real file
    and counts, per sensor, the sweeps and points read in summary.json."""
    from sportcap.pipeline import PipelineConfig, process

    src, frames, _ = _read(path)
    cfg = PipelineConfig.from_overrides({"pose": {"enabled": False}, "outputs": {"rrd": False, "result_mcap": False},
                                         "ingest": {"read_ahead": 0}})
    s = process(
        path, tmp_path / "out", cfg, calibration=_identity_calibration(tmp_path, src.sensors), progress=False
    )
    assert s["frames"] == len(frames) and s["input"] == src.kind
    counts = s["sensors"][src.sensors[0]]
    assert counts["sweeps_read"] == counts["sweeps_used"] == len(frames) and counts["sweeps_dropped"] == 0
    assert counts["points_read"] == sum(len(f.points) for f in frames)
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["sensors"] == s["sensors"]


@needs_real
@pytest.mark.parametrize(
    "path", [REAL / "ouster-sdk" / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap", BAG], ids=lambda p: p.stem
)
def test_irregular_real_sweep_periods_lose_no_sweep(path):
    """The OS1-128's second sweep comes 99.95 ms after the first against a 99.98 ms median, the
    bag's fourth 300.57 ms after its first against a 100.196 ms median: slots counted from the
    first stamp put two real sweeps in one slot and dropped one. Every sweep keeps its own frame."""
    src, frames, _ = _read(path)
    reports, counts = [], IngestCounts()
    poses = {s: SensorPose(s, np.zeros(3), np.eye(3)) for s in src.sensors}
    out = list(group(iter(frames), poses, None, reports.append, counts))
    assert [f.index for f in out] == list(range(len(frames))) and reports == []
    assert counts[src.sensors[0]].sweeps_used == len(frames) and counts[src.sensors[0]].dropped == {}


# --------------------------------------------------------------------------------------------
# Recognition by content


@needs_real
def test_files_are_recognised_by_content_not_name(tmp_path):
    vlp = tmp_path / "capture.bin"
    shutil.copy(REAL / "velodyne" / "hdl32_example.pcap", vlp)
    assert recognise(vlp) == "pcap"
    assert [len(f.points) for f in open_log(vlp).read()] == [
        len(f.points) for f in _read(REAL / "velodyne" / "hdl32_example.pcap")[1]
    ]
    pcd = tmp_path / "frame.txt"
    shutil.copy(PCDS[0], pcd)
    assert recognise(pcd) == "pcd" and len(next(iter(open_log(pcd).read())).points) == len(
        _read(PCDS[0])[1][0].points
    )
    bag = tmp_path / "bag"
    shutil.copytree(BAG, bag)
    assert (
        recognise(bag) == "rosbag2" and open_log(next(bag.glob("*.db3"))).sweep_count == 4
    )  # its storage file finds its folder
    if OUSTER:
        pytest.importorskip("ouster.sdk")
        os_pcap = tmp_path / "drive.dat"
        shutil.copy(OUSTER[0], os_pcap)
        with pytest.raises(InputError, match="needs its metadata JSON"):
            open_log(os_pcap)
        src = open_log(os_pcap, [str(OUSTER[0].with_suffix(".json"))])
        assert [len(f.points) for f in src.read()] == [len(f.points) for f in _read(OUSTER[0])[1]]


@needs_real
def test_osf_and_pcapng_hold_the_same_sweeps(tmp_path):
    """An OSF written by ouster-sdk from a pcap, and a Velodyne capture rewritten as pcapng, read
    the same sweeps as the pcaps they came from."""
    import dpkt

    vlp = REAL / "velodyne" / "hdl32_example.pcap"
    ng = tmp_path / "capture.pcapng"
    with open(vlp, "rb") as f, open(ng, "wb") as g:
        w = dpkt.pcapng.Writer(g)
        for stamp, buf in dpkt.pcap.Reader(f):
            w.writepkt(buf, ts=stamp)
    assert [len(f.points) for f in open_log(ng).read()] == [len(f.points) for f in _read(vlp)[1]]
    sdk = pytest.importorskip("ouster.sdk")
    pcap = REAL / "ouster-sdk" / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap"
    src = sdk.open_source(str(pcap))
    osf = tmp_path / "drive.osf"
    w = sdk.osf.Writer(str(osf), src.sensor_info[0])
    for scans in src:
        w.save(0, scans[0])
    w.close()
    s = open_log(osf)
    frames = list(s.read())
    assert s.kind == "Ouster OSF" and [len(f.points) for f in frames] == [len(f.points) for f in _read(pcap)[1]]
    np.testing.assert_array_equal(frames[1].time_offset_ns, _read(pcap)[1][1].time_offset_ns)


@needs_real
def test_a_cut_capture_gives_its_sweeps_and_says_where_it_is_cut(tmp_path):
    """The decoders stop quietly at a cut record; the readers hand on the sweeps before it and
    report the cut, and process marks the run damaged (exit status 1 from the command line)."""
    from sportcap.pipeline import PipelineConfig, process

    cut = tmp_path / "cut.pcap"
    cut.write_bytes((REAL / "velodyne" / "hdl32_example.pcap").read_bytes()[:700_000])
    reports = []
    frames = list(open_log(cut).read(on_error=reports.append))
    assert [(r.kind, r.damaged) for r in reports] == [("truncated", True)]
    reports = [str(r) for r in reports]
    full = _read(REAL / "velodyne" / "hdl32_example.pcap")[1]
    assert [len(f.points) for f in frames[:3]] == [len(f.points) for f in full[:3]] and len(frames) == 4
    assert reports == [
        f"{cut}: truncated after 586 packets (the record at byte 699782 needs 1264 bytes, 218 are left)"
    ]
    with pytest.raises(InputError, match="truncated after 586 packets"):
        list(open_log(cut).read())  # without on_error the problem raises
    cfg = PipelineConfig.from_overrides({"pose": {"enabled": False}, "outputs": {"rrd": False, "result_mcap": False}})
    s = process(
        cut, tmp_path / "out", cfg, calibration=_identity_calibration(tmp_path, ["hdl32e"]), progress=False
    )
    assert s["damaged"] and s["frames"] == 4


def test_a_file_that_is_no_recording_is_a_one_line_error(tmp_path):
    notes = tmp_path / "notes.pcap"
    notes.write_text("hello, these are my notes\n")
    with pytest.raises(InputError) as e:
        open_log(notes)
    assert str(e.value) == (
        f"{notes}: not a recording sportcap reads (text starting 'hello, these are my notes'); "
        "it reads pcap / pcapng (Ouster with its JSON, Velodyne), OSF, MCAP, ROS 1 and ROS 2 bags, PCD"
    )
    r = subprocess.run(
        [sys.executable, "-m", "sportcap.cli", "convert", str(notes), "--out", str(tmp_path / "x.mcap")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert (
        r.returncode == 1
        and r.stderr.count("\n") == 1
        and r.stderr.startswith(f"sportcap: {notes}: not a recording")
    )
    assert not (tmp_path / "x.mcap").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="neither a ROS 2 bag"):
        open_log(tmp_path / "empty")
    with pytest.raises(InputError, match="no such file"):
        open_log(tmp_path / "missing.bag")


@needs_real
def test_a_pcap_without_a_pose_is_an_error_naming_its_sensor(tmp_path):
    """A real capture has no venue pose: processing or converting it without --calibration is an
    error naming the sensor and what to pass, before any output is written."""
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "sportcap.cli",
            "convert",
            str(REAL / "velodyne" / "hdl32_example.pcap"),
            "--out",
            str(tmp_path / "x.mcap"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 1 and r.stderr.count("\n") == 1
    assert "no pose for sensor hdl32e" in r.stderr and "--calibration" in r.stderr
    assert not (tmp_path / "x.mcap").exists()


# --------------------------------------------------------------------------------------------
# ROS bags in the drivers' layouts, written with rosbags


_OUSTER_FIELDS = [
    ("x", 0, 7),
    ("y", 4, 7),
    ("z", 8, 7),
    ("intensity", 16, 7),
    ("t", 20, 6),
    ("reflectivity", 24, 4),
    ("ring", 26, 4),
    ("ambient", 28, 4),
    ("range", 32, 6),
]
_VELODYNE_FIELDS = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("ring", 16, 4), ("time", 18, 7)]
_NEBULA_FIELDS = [
    ("x", 0, 7),
    ("y", 4, 7),
    ("z", 8, 7),
    ("intensity", 12, 2),
    ("return_type", 13, 2),
    ("channel", 14, 4),
    ("azimuth", 16, 7),
    ("elevation", 20, 7),
    ("distance", 24, 7),
    ("time_stamp", 28, 6),
]
_NP = {2: "u1", 4: "u2", 6: "u4", 7: "f4"}
SENSOR_STAMP = 1_700_000_000_123_456_789


def _records(fields, step, n, rng, organised_invalid=0):
    dtype = np.dtype(
        {
            "names": [f[0] for f in fields],
            "formats": ["<" + _NP[f[2]] for f in fields],
            "offsets": [f[1] for f in fields],
            "itemsize": step,
        }
    )
    rec = np.zeros(n, dtype)
    rec["x"], rec["y"], rec["z"] = rng.uniform(-20, 20, (3, n)).astype(np.float32)
    rec["intensity"] = rng.integers(0, 200, n)
    ring = "ring" if "ring" in rec.dtype.names else "channel"
    rec[ring] = np.arange(n) % 16
    if "t" in rec.dtype.names:
        rec["t"] = np.arange(n) * 1000
    if "time" in rec.dtype.names:  # ros-drivers/velodyne: seconds, relative to the last packet
        rec["time"] = np.linspace(-0.1, 0.0, n).astype(np.float32)
    if "time_stamp" in rec.dtype.names:
        rec["time_stamp"] = np.arange(n) * 500
    for c in "xyz":  # the drivers' "no return": (0, 0, 0)
        rec[c][:organised_invalid] = 0
    return rec


CLOUDS = {  # topic -> (frame_id, fields, point_step, height, width, invalid)
    "/ouster/points": ("os_sensor", _OUSTER_FIELDS, 48, 4, 16, 9),
    "/velodyne_points": ("velodyne", _VELODYNE_FIELDS, 22, 1, 50, 0),
    "/nebula/points": ("hesai_top", _NEBULA_FIELDS, 32, 1, 40, 3),
}
TF_STATIC = [  # parent, child, translation, rotation (scipy euler xyz degrees)
    ("map", "base_link", (10.0, 5.0, 0.0), (0, 0, 30)),
    ("base_link", "os_sensor", (0.0, 0.0, 2.5), (0, 5, 0)),
    ("base_link", "velodyne", (1.0, 0.0, 1.8), (-3, 0, 180)),
    ("os_sensor", "hesai_top", (0.0, 0.2, 0.3), (0, 0, 90)),
]


def _expected_pose(frame: str) -> np.ndarray:
    m = np.eye(4)
    by_child = {c: (p, t, r) for p, c, t, r in TF_STATIC}
    while frame in by_child:
        parent, t, r = by_child[frame]
        step = np.eye(4)
        step[:3, :3], step[:3, 3] = Rotation.from_euler("xyz", r, degrees=True).as_matrix(), t
        m, frame = step @ m, parent
    return m


def _messages(store, ros1: bool, sweeps: int = 3):
    """(topic, msgtype, log time, message) of 3 sweeps of each driver's cloud and one /tf_static."""
    T = store.types
    time = lambda ns: T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    header = lambda ns, frame: T["std_msgs/msg/Header"](
        **({"seq": 0} if ros1 else {}), stamp=time(ns), frame_id=frame
    )
    tfs = []
    for parent, child, t, r in TF_STATIC:
        q = Rotation.from_euler("xyz", r, degrees=True).as_quat()
        tfs.append(
            T["geometry_msgs/msg/TransformStamped"](
                header=header(SENSOR_STAMP, parent),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            )
        )
    out = [("/tf_static", "tf2_msgs/msg/TFMessage", SENSOR_STAMP, T["tf2_msgs/msg/TFMessage"](transforms=tfs))]
    records = {}
    rng = np.random.default_rng(7)
    for k in range(sweeps):
        for topic, (frame, fields, step, h, w, invalid) in CLOUDS.items():
            rec = _records(fields, step, h * w, rng, invalid)
            records.setdefault(topic, []).append(rec)
            stamp = SENSOR_STAMP + k * 100_000_000 + 1_000_000
            pf = [T["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=d, count=1) for n, o, d in fields]
            msg = T["sensor_msgs/msg/PointCloud2"](
                header=header(stamp, frame),
                height=h,
                width=w,
                fields=pf,
                is_bigendian=False,
                point_step=step,
                row_step=step * w,
                data=rec.view(np.uint8).copy(),
                is_dense=False,
            )
            out.append((topic, "sensor_msgs/msg/PointCloud2", stamp, msg))
    return out, records


def _ros1_store():
    """ROS 1 Noetic's types, and tf2_msgs (which rosbags' Noetic store lacks)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return store


def _write_ros1_bag(path: Path):
    from rosbags.rosbag1 import Writer

    store = _ros1_store()
    msgs, records = _messages(store, ros1=True)
    with Writer(path) as w:
        conns = {}
        for topic, msgtype, stamp, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(
                    topic, msgtype, typestore=store, latching=1 if topic == "/tf_static" else None
                )
            w.write(conns[topic], stamp, store.serialize_ros1(msg, msgtype))
    return records


def _write_ros2_bag(path: Path, storage: str):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    msgs, records = _messages(store, ros1=False)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for topic, msgtype, stamp, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], stamp, store.serialize_cdr(msg, msgtype))
    return records


def _write_ros1_mcap(path: Path):
    """An MCAP as ROS 1 tooling writes it: profile ros1, ros1msg schemas, ros1 messages."""
    from mcap.writer import Writer

    store = _ros1_store()
    msgs, records = _messages(store, ros1=True)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros1", library="test")
        channels = {}
        for topic, msgtype, stamp, msg in msgs:
            if topic not in channels:
                ros1_name = msgtype.replace("/msg/", "/")
                schema = w.register_schema(ros1_name, "ros1msg", store.generate_msgdef(msgtype)[0].encode())
                channels[topic] = w.register_channel(topic, "ros1", schema)
            w.add_message(
                channels[topic], log_time=stamp, data=bytes(store.serialize_ros1(msg, msgtype)), publish_time=stamp
            )
        w.finish()
    return records


@pytest.mark.parametrize("kind", ["ros1", "ros2-mcap", "ros2-sqlite3", "ros1-mcap", "ros2-mcap-file"])
def test_driver_clouds_in_ros_bags(kind, tmp_path):
    """ouster-ros's padded 48-byte organised points (t in ns), ros-drivers/velodyne's 22-byte points
    (time in s, negative: before the stamp) and nebula's (time_stamp, channel), in ROS 1 and ROS 2
    bags and a ROS 1 MCAP: every valid point with its time and ring, (0, 0, 0) returns dropped, the
    sensors placed by their /tf_static chains."""
    path = tmp_path / ("drive.bag" if kind == "ros1" else "drive.mcap" if kind == "ros1-mcap" else "drive")
    records = (
        {"ros1": _write_ros1_bag, "ros1-mcap": _write_ros1_mcap}[kind](path)
        if kind.startswith("ros1")
        else _write_ros2_bag(path, kind.split("-")[1])
    )
    if kind == "ros2-mcap-file":  # the bag's MCAP storage file alone, without its metadata.yaml
        path = next(path.glob("*.mcap"))
    renamed = tmp_path / "recording.dat"  # recognised by content: no suffix needed
    if path.is_file():
        path = path.rename(renamed)
    src = open_log(path)
    assert sorted(src.sensors) == ["hesai_top", "os_sensor", "velodyne"] and src.sweep_count == 3
    for name, frame_id in (("os_sensor", "os_sensor"), ("velodyne", "velodyne"), ("hesai_top", "hesai_top")):
        m = _expected_pose(frame_id)
        np.testing.assert_allclose(src.poses[name].rotation, m[:3, :3], atol=1e-9)
        np.testing.assert_allclose(src.poses[name].translation, m[:3, 3], atol=1e-9)
    reports = []
    frames = list(src.read(on_error=reports.append))
    assert [str(r) for r in reports] == [] and len(frames) == 9
    by_sensor = {}
    for f in frames:
        by_sensor.setdefault(f.sensor, []).append(f)
    for topic, (frame_id, _fields, _step, h, w, invalid) in CLOUDS.items():
        for k, (f, rec) in enumerate(zip(by_sensor[frame_id], records[topic])):
            keep = rec[invalid:]
            assert len(f.points) == len(keep) == h * w - invalid
            np.testing.assert_array_equal(f.points, np.stack([keep[c] for c in "xyz"], 1))
            stamp = SENSOR_STAMP + k * 100_000_000 + 1_000_000
            if "t" in rec.dtype.names:
                assert f.stamp_ns == stamp
                np.testing.assert_array_equal(f.time_offset_ns, keep["t"])
                np.testing.assert_array_equal(f.ring, keep["ring"])
            elif "time" in rec.dtype.names:  # the stamp moves back to the earliest point
                t_ns = np.round(keep["time"].astype(np.float64) * 1e9).astype(np.int64)
                assert f.stamp_ns == stamp + t_ns.min()
                np.testing.assert_array_equal(f.time_offset_ns, t_ns - t_ns.min())
                np.testing.assert_array_equal(f.ring, keep["ring"])
            else:
                np.testing.assert_array_equal(f.time_offset_ns, keep["time_stamp"])
                np.testing.assert_array_equal(f.ring, keep["channel"])
            np.testing.assert_array_equal(f.intensity, keep["intensity"].astype(np.float32))


def test_a_bag_whose_sensor_has_no_tf_parent_needs_a_calibration(tmp_path):
    from sportcap.ingest import place

    path = tmp_path / "drive.bag"
    _write_ros1_bag(path)
    src = open_log(path)
    src.poses.pop("velodyne")
    with pytest.raises(
        InputError, match="no pose for sensor velodyne: none in the file's tf or metadata; pass --calibration"
    ):
        place(src)
    cal = _identity_calibration(tmp_path, ["velodyne"])
    poses = place(src, cal)
    assert set(poses) == {"os_sensor", "velodyne", "hesai_top"} and np.allclose(
        poses["velodyne"].rotation, np.eye(3)
    )


# --------------------------------------------------------------------------------------------
# Ingest: slots, clock jumps, counts


def _sweep(sensor, stamp, n=20, x=10.0):
    pts = np.zeros((n, 3), np.float32) + np.float32(x)
    return SensorFrame(
        sensor,
        stamp,
        pts,
        np.ones(n, np.float32),
        np.linspace(0, 90e6, n).astype(np.uint32),
        np.zeros(n, np.uint16),
    )


def _poses(*names):
    return {s: SensorPose(s, np.zeros(3), np.eye(3)) for s in names}


@pytest.mark.parametrize("ppm", [-300, 300])
def test_jittered_and_drifting_sweeps_all_keep_their_own_frame(ppm):
    """Free-running sensors for 3000 sweeps: periods jittered by +-40 us and one clock 300 ppm fast
    or slow (its phase slides 90 ms, most of a period). No sweep is dropped, and the sweeps a frame
    pairs stay within 1.25 periods of each other (without re-pairing they would drift apart by
    0.9 periods and more)."""
    P = 100_000_000
    rng = np.random.default_rng(3)
    a = np.cumsum(P + rng.integers(-40_000, 40_000, 3000))
    b = 37_000_000 + np.cumsum(np.round(P * (1 + ppm * 1e-6)) + rng.integers(-40_000, 40_000, 3000))
    sweeps = sorted(
        [_sweep("a", int(t), 2) for t in a] + [_sweep("b", int(t), 2) for t in b], key=lambda f: f.stamp_ns
    )
    reports, counts = [], IngestCounts()
    out = list(group(sweeps, _poses("a", "b"), P, reports.append, counts))
    assert reports == [] and counts["a"].sweeps_used == counts["b"].sweeps_used == 3000
    assert [f.index for f in out] == sorted({f.index for f in out})
    pairs = [(f.scans[0].stamp_ns, f.scans[1].stamp_ns) for f in out if len(f.scans) == 2]
    lag = np.array([tb - ta for ta, tb in pairs]) / P
    assert len(pairs) > 2990 and np.abs(lag).max() < 1.26


def test_a_clock_jumping_back_starts_a_new_segment_and_keeps_the_tracks():
    """Both sensors' clocks jump back 20 s at sweep 30 (a PTP source taking over): one warning per
    sensor, no sweep lost, observed times still increasing by about a period, the jump recorded
    in the counts, and a player walking through it keeps one track id."""
    from sportcap.track import Tracker, TrackerConfig

    P = 100_000_000
    sweeps = []
    for k in range(60):
        t = 5_000_000_000 + k * P - (20_000_000_000 if k >= 30 else 0)
        sweeps += [_sweep("a", t), _sweep("b", t + 40_000_000)]
    reports, counts = [], IngestCounts()
    out = list(group(sweeps, _poses("a", "b"), P, reports.append, counts))
    assert len(out) == 60 and all(len(f.scans) == 2 for f in out)
    assert sum("jumps back by 20.000 s" in r for r in reports) == 2 and len(reports) == 2
    steps = np.diff([f.observed_ns for f in out])
    assert np.all(steps > 0.9 * P) and np.all(steps < 1.1 * P)
    assert counts["a"].clock_jumps == [
        {"at_ns": 5_000_000_000 + 30 * P - 20_000_000_000, "shift_ns": 20_000_000_000}
    ]
    tracker, ids = Tracker(TrackerConfig()), set()
    for f in out:  # a player walking at 1.5 m/s, seen at the frame's (continuous) observed time
        x = 1.5 * (f.observed_ns - out[0].observed_ns) / 1e9
        tracker.predict(f.observed_ns)
        det = Detections(f.observed_ns, [[x, 0.0, 1.8]], [[0.5, 0.4, 1.8]], [120], [0.9])
        ids.update(t.track_id for t in tracker.update(det))
    assert len(ids) == 1


def test_counts_say_why_sweeps_were_dropped():
    P = 100_000_000
    sweeps = [
        _sweep("a", 0),
        _sweep("a", P),
        _sweep("a", P),
        _sweep("a", P + 10_000_000),
        _sweep("c", 2 * P),
        _sweep("a", 5 * P),
        _sweep("a", P + 20_000_000),
        _sweep("a", 6 * P, 0),
    ]
    counts = IngestCounts()
    out = list(group(sweeps, _poses("a"), P, lambda m: None, counts))
    assert [f.index for f in out] == [0, 1, 5, 6]
    assert counts.to_json() == {
        "a": {
            "sweeps_read": 7,
            "points_read": 120,
            "sweeps_used": 4,
            "sweeps_dropped": 3,
            "dropped_by_reason": {"duplicate": 2, "late": 1},
            "clock_jumps": [],
        },
        "c": {
            "sweeps_read": 1,
            "points_read": 20,
            "sweeps_used": 0,
            "sweeps_dropped": 1,
            "dropped_by_reason": {"no pose": 1},
            "clock_jumps": [],
        },
    }


def test_convert_writes_a_bag_as_the_projects_mcap_with_its_tf_poses(tmp_path):
    """A ROS 1 bag through `sportcap convert`: every sweep back through lidar_mcap.read, the
    /tf_static chains as the poses of the MCAP's /tf; the output may never be an input."""
    from sportcap.convert import convert
    from sportcap.errors import OutputError

    bag = tmp_path / "drive.bag"
    _write_ros1_bag(bag)
    src = open_log(bag)
    frames = list(src.read())
    out = tmp_path / "drive.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "sportcap.cli", "convert", str(bag), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("converted 9 sweeps") and r.stdout.rstrip().endswith(f"wrote {out}")
    back = list(lidar_mcap.read(out))
    key = lambda f: (f.sensor, f.stamp_ns, len(f.points))
    assert sorted(map(key, back)) == sorted(map(key, frames))  # the MCAP is read in log-time order
    poses = lidar_mcap.read_poses(out)
    for name in src.sensors:
        np.testing.assert_allclose(poses[name].rotation, src.poses[name].rotation, atol=1e-9)
        np.testing.assert_allclose(poses[name].translation, src.poses[name].translation, atol=1e-9)
    with pytest.raises(OutputError, match="is the input"):
        convert(out, out, progress=False)
    assert len(list(lidar_mcap.read(out))) == 9  # untouched


def test_the_period_is_set_by_ingest_period_ms(tmp_path):
    """ingest.period_ms sets the slot length process uses (checked on load, one line naming the key).
    The bag's velodyne sweeps start 100 ms before the other two sensors': in the learned 100 ms
    slots they share the others' frames (3 frames), in 50 ms slots they get frames of their own
    (4: slots 0, 2, 4, 6); either way no sweep is lost."""
    from sportcap.errors import ConfigError
    from sportcap.pipeline import PipelineConfig, process

    bag = tmp_path / "drive.bag"
    _write_ros1_bag(bag)
    cfg = tmp_path / "p.yaml"
    for period, frames in ((None, 3), (50, 4)):
        cfg.write_text(
            (f"ingest:\n  period_ms: {period}\n" if period else "")
            + "outputs:\n  rrd: false\n  result_mcap: false\n"
        )
        c = PipelineConfig.load(cfg)
        assert c.ingest.period_ms == period
        c = c.with_overrides(pose=False)
        s = process(bag, tmp_path / f"out{period}", c, progress=False)
        assert s["frames"] == frames and all(v["sweeps_used"] == 3 for v in s["sensors"].values())
    cfg.write_text("ingest:\n  period_ms: 0\n")
    with pytest.raises(ConfigError, match=r"p.yaml: ingest.period_ms: expected a number in \[1, 10000\]"):
        PipelineConfig.load(cfg)


def test_a_sloper4d_pcd_sequence_with_its_trajectory(tmp_path):
    """SLOPER4D's layout: lidar_frames_rot/ of WORLD-frame PCDs and lidar_trajectory.txt beside
    it (frame X Y Z qx qy qz qw timestamp). Each frame comes back in the sensor frame with its
    trajectory stamp, the first pose places the sensor, and the trajectory's motion is noted."""
    from pypcd4 import PointCloud

    frames_dir = tmp_path / "lidar_data" / "lidar_frames_rot"
    frames_dir.mkdir(parents=True)
    rng = np.random.default_rng(5)
    local = rng.uniform(-10, 10, (3, 200, 3)).astype(np.float32)
    lines = []
    for k in range(3):
        t = np.array([1.0 + 0.5 * k, -2.0, 1.6])
        rot = Rotation.from_euler("z", 10 * k, degrees=True)
        world = rot.apply(local[k]) + t
        cloud = PointCloud.from_xyzi_points(np.hstack([world, np.full((200, 1), 7.0)]).astype(np.float32))
        cloud.save(frames_dir / f"{k + 1:06d}.pcd")
        lines.append(" ".join(map(str, [k + 1, *t, *rot.as_quat(), 1_650_000_000.0 + 0.1 * k])))
    (tmp_path / "lidar_data" / "lidar_trajectory.txt").write_text("\n".join(lines) + "\n")
    src = open_log(frames_dir)
    assert src.kind == "PCD folder (3 frames)" and src.sensors == ("lidar_frames_rot",)
    np.testing.assert_allclose(src.poses["lidar_frames_rot"].translation, [1.0, -2.0, 1.6])
    reports = []
    got = list(src.read(on_error=reports.append))
    assert [r.kind for r in reports] == ["moving_poses"] and "1.00 m" in str(reports[0])
    assert [f.stamp_ns for f in got] == [1_650_000_000_000_000_000 + k * 100_000_000 for k in range(3)]
    for k, f in enumerate(got):
        np.testing.assert_allclose(f.points, local[k], atol=2e-5)
        np.testing.assert_array_equal(f.intensity, 7.0)
