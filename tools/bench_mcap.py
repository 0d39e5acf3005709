"""Throughput and damage tolerance of sportcap.formats.lidar_mcap, against the mcap libraries.

    python tools/bench_mcap.py                  # all three parts below, 4 sensors x 60k points
    python tools/bench_mcap.py --only files     # write and read a log: ours vs mcap.writer.Writer
    python tools/bench_mcap.py --only codec     # one PointCloud2 message: ours vs mcap_ros2's CDR
    python tools/bench_mcap.py --only damage    # a cut and a corrupted log: what each reader gets
    python tools/bench_mcap.py --frames 200 --points 130000 --sensors 2

files: writes --frames frames (one sweep of every sensor each) with LidarMcapWriter and, as the
baseline, with mcap's own Writer at the same chunk size and compression (the sweeps packed and
encoded as LidarMcapWriter does, one bytes object a message, as its add_message takes them; a
data-section CRC and an fsync at the end, as LidarMcapWriter writes); reads ours back with `read`
and, for scale, with mcap's make_reader (records only, nothing decoded). Medians of --repeats
interleaved runs; CPU time of all threads and of the calling thread alone, which bounds frames/s
where cores are free.

codec: encodes and decodes one --points-point PointCloud2 message with the module's CDR code and
with mcap_ros2's serializer and deserializer (the ones its Writer and DecoderFactory use), on one
thread; medians of --codec-repeats interleaved repeats; both give the same bytes and fields.

damage: a log cut at 55% and one with a byte of a middle chunk flipped, read by mcap's readers (with
and without CRC checks) and by `read`: messages each hands on before it stops, and how many of them
differ from what was written.

Sweeps are synthetic but LiDAR-like (a 64-beam spinning sensor over a ground plane with some
upright clutter, 1 cm range noise), because compression speed and ratio depend on the data: random
floats would flatter neither.
"""

from __future__ import annotations

import argparse
import io
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sportcap.formats.lidar_mcap import LidarMcapWriter, read  # noqa: E402
from sportcap.formats.lidar_mcap.pointcloud import _CloudEncoder, _decode_pointcloud2  # noqa: E402
from sportcap.formats.lidar_mcap.schema import (  # noqa: E402
    _POINT_DTYPE,
    _POINT_FIELDS,
    POINTCLOUD2_DEFINITION,
)
from sportcap.formats.lidar_mcap.writer import _CHUNK_SIZE  # noqa: E402
from sportcap.records import SensorFrame, SensorPose  # noqa: E402

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"


def sweep(sensor: str, stamp_ns: int, n_points: int, seed: int) -> SensorFrame:
    """One 64-beam sweep of about n_points points, 4 m above a ground plane, 100 ms long."""
    rng = np.random.default_rng(seed)
    beams = 64
    n_az = n_points // beams
    el = np.deg2rad(np.linspace(-22.5, 22.5, beams))[:, None]
    az = np.linspace(0, 2 * np.pi, n_az, endpoint=False)[None, :] + rng.uniform(0, 0.01)
    ground = 4.0 / np.maximum(np.sin(-el), 1e-3)
    clutter = 30.0 + 20.0 * np.abs(np.sin(5 * az)) + rng.normal(0, 2.0, (1, n_az))
    r = np.where(el < -0.05, np.minimum(ground, clutter), clutter) + rng.normal(0, 0.01, (beams, n_az))
    pts = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], -1)
    return SensorFrame(
        sensor=sensor,
        stamp_ns=stamp_ns,
        points=pts.reshape(-1, 3),
        intensity=rng.gamma(2.0, 20.0, beams * n_az),
        time_offset_ns=np.broadcast_to(az / (2 * np.pi) * 1e8, (beams, n_az)).reshape(-1).astype(np.uint32),
        ring=np.repeat(np.arange(beams, dtype=np.uint16)[:, None], n_az, 1).reshape(-1),
    )


def packed(frame: SensorFrame) -> np.ndarray:
    """A sweep's points in the log's 22-byte point layout (as LidarMcapWriter.write packs them)."""
    rec = np.empty(len(frame.points), _POINT_DTYPE)
    rec["x"], rec["y"], rec["z"] = frame.points.T
    rec["intensity"], rec["t"], rec["ring"] = frame.intensity, frame.time_offset_ns, frame.ring
    return rec


def median_ms(times: list[float]) -> float:
    return 1e3 * statistics.median(times)


class Bank:
    """A few distinct sweeps per sensor, reused with new stamps: generation stays out of the timing."""

    def __init__(self, sensors: int, points: int):
        self.names = [f"lidar{i}" for i in range(sensors)]
        self.poses = [SensorPose(s, [10.0 * i, 0.0, 4.0], np.eye(3)) for i, s in enumerate(self.names)]
        self.sweeps = {s: [sweep(s, 0, points, seed=10 * i + k) for k in range(4)] for i, s in enumerate(self.names)}
        self.points = len(self.sweeps[self.names[0]][0].points)

    def frames(self, count: int):
        for f in range(count):
            for s in self.names:
                src = self.sweeps[s][f % 4]
                yield SensorFrame(s, f * 100_000_000, src.points, src.intensity, src.time_offset_ns, src.ring)

    def write(self, path: str, count: int, compression: str, **kw) -> None:
        with LidarMcapWriter(path, self.poses, {"bench": "1"}, compression=compression, **kw) as w:
            for frame in self.frames(count):
                w.write(frame)


def bench_files(bank: Bank, args, tmp: str) -> None:
    """Write and read frames/s of our writer and reader, and of mcap's Writer and reader."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    enc = {s: _CloudEncoder(s, _POINT_FIELDS, _POINT_DTYPE.itemsize) for s in bank.names}

    def stock_write(path: str, compression: str) -> None:
        """The same sweeps through mcap's Writer: packed and encoded as ours does, one bytes object
        a message (what its add_message takes)."""
        kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        with open(path, "wb") as f:
            w = Writer(f, chunk_size=_CHUNK_SIZE, compression=kind, enable_data_crcs=True)  # as ours
            w.start(profile="ros2", library="bench")
            schema = w.register_schema(POINTCLOUD2, "ros2msg", POINTCLOUD2_DEFINITION.encode())
            channels = {s: w.register_channel(f"/lidar/{s}/points", "cdr", schema) for s in bank.names}
            for frame in bank.frames(args.frames):
                data = b"".join(enc[frame.sensor].parts(frame.stamp_ns, len(frame.points), packed(frame)))
                w.add_message(channels[frame.sensor], log_time=frame.stamp_ns, data=data, publish_time=frame.stamp_ns)
            w.finish()
            f.flush()
            os.fsync(f.fileno())

    def read_ours(path: str) -> None:
        n = sum(1 for _ in read(path))
        assert n == args.frames * len(bank.names), n

    def stock_read(path: str) -> int:
        with open(path, "rb") as f:
            return sum(1 for _ in make_reader(f).iter_messages())

    def timed(fn) -> tuple[float, float, float]:
        """Seconds of wall clock, of CPU (all threads) and of CPU on this thread that fn() takes."""
        t0, c0, h0 = time.perf_counter(), time.process_time(), time.thread_time()
        fn()
        return time.perf_counter() - t0, time.process_time() - c0, time.thread_time() - h0

    raw = args.frames * len(bank.names) * bank.points * _POINT_DTYPE.itemsize
    for comp in args.compression:
        ours, stock = os.path.join(tmp, f"ours_{comp}.mcap"), os.path.join(tmp, f"stock_{comp}.mcap")
        runs = {
            "write ours": lambda c=comp, p=ours: bank.write(p, args.frames, c),
            "write mcap.writer.Writer": lambda c=comp, p=stock: stock_write(p, c),
            "read ours (to SensorFrames)": lambda p=ours: read_ours(p),
            "read make_reader (records only)": lambda p=ours: stock_read(p),
        }
        t: dict[str, list[tuple]] = {k: [] for k in runs}
        for _ in range(args.repeats):
            for k, fn in runs.items():
                t[k].append(timed(fn))
        print(f"{comp}: file {os.path.getsize(ours) / raw:.2f} of raw ({raw / args.frames / 1e6:.1f} MB/frame)")
        rates = {}
        for k, v in t.items():
            wall, cpu, thread = (statistics.median(x) for x in zip(*v))
            rates[k] = args.frames / wall
            # CPU ms a frame on the calling thread bounds frames/s where cores are free; all threads
            # together say what a busy machine would do.
            print(f"  {k:32s} {rates[k]:6.1f} frames/s, CPU {1e3 * cpu / args.frames:5.1f} ms/frame "
                  f"({1e3 * thread / args.frames:5.1f} on the calling thread)")
        print(f"  write: ours / mcap.writer.Writer = x{rates['write ours'] / rates['write mcap.writer.Writer']:.2f}")


def bench_codec(args) -> None:
    """Encode and decode of one PointCloud2 message: ours against mcap_ros2's, medians in µs."""
    from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

    rec = packed(sweep("lidar0", 0, args.points, seed=1))
    n, stamp = len(rec), 1_234_567_890_123
    ours = _CloudEncoder("lidar0", _POINT_FIELDS, _POINT_DTYPE.itemsize)
    lib_encode = serialize_dynamic(POINTCLOUD2, POINTCLOUD2_DEFINITION)[POINTCLOUD2]
    lib_decode = generate_dynamic(POINTCLOUD2, POINTCLOUD2_DEFINITION)[POINTCLOUD2]
    fields = [{"name": f, "offset": o, "datatype": d, "count": 1} for f, o, d in _POINT_FIELDS]

    def encode_lib() -> bytes:  # its writer takes uint8[] as bytes only: tobytes() is part of the cost
        sec, nsec = divmod(stamp, 1_000_000_000)
        return lib_encode({"header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": "lidar0"},
                           "height": 1, "width": n, "fields": fields, "is_bigendian": False, "point_step": 22,
                           "row_step": 22 * n, "data": rec.tobytes(), "is_dense": True})

    message = encode_lib()
    view = memoryview(message)  # read() hands decoders a view into the decompressed chunk
    cases = {
        "encode ours (parts)": lambda: ours.parts(stamp, n, rec),  # what LidarMcapWriter appends to a chunk
        "encode ours (joined)": lambda: b"".join(ours.parts(stamp, n, rec)),
        "encode mcap_ros2": encode_lib,
        "decode ours": lambda: _decode_pointcloud2(view),
        "decode mcap_ros2": lambda: lib_decode(bytes(view)),  # its reader needs bytes, not a view
    }
    assert cases["encode ours (joined)"]() == message
    a, b = cases["decode ours"](), cases["decode mcap_ros2"]()
    b_stamp = b.header.stamp.sec * 1_000_000_000 + b.header.stamp.nanosec
    assert (a.width, a.step, a.stamp_ns, bytes(a.data)) == (b.width, b.point_step, b_stamp, b.data)
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.codec_repeats):
        for k, fn in cases.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    us = {k: 1e6 * statistics.median(v) for k, v in times.items()}
    print(f"one {n}-point PointCloud2 ({len(message) / 1e6:.2f} MB), one thread, median of {args.codec_repeats}:")
    for k, v in us.items():
        print(f"  {k:22s} {v:9.1f} us")
    print(f"  encode: mcap_ros2 / ours = {us['encode mcap_ros2'] / us['encode ours (parts)']:.0f}x "
          f"({us['encode mcap_ros2'] / us['encode ours (joined)']:.1f}x against ours joined into one bytes); "
          f"decode: mcap_ros2 / ours = {us['decode mcap_ros2'] / us['decode ours']:.1f}x")


def bench_damage(bank: Bank, args, tmp: str) -> None:
    """Messages mcap's readers and ours recover from a cut log and from one with a flipped byte."""
    from mcap.reader import NonSeekingReader, SeekingReader

    path = os.path.join(tmp, "damage.mcap")
    bank.write(path, args.frames, "zstd")
    data = open(path, "rb").read()
    with open(path, "rb") as f:
        chunks = SeekingReader(f).get_summary().chunk_indexes
        truth = {(m.channel_id, m.sequence): m.data for _s, _c, m in SeekingReader(f).iter_messages()}
    v = chunks[len(chunks) // 2]
    flipped = bytearray(data)
    flipped[v.chunk_start_offset + v.chunk_length // 2] ^= 0x55
    readers = {
        "SeekingReader(validate_crcs=True)": lambda f: SeekingReader(f, validate_crcs=True).iter_messages(),
        "SeekingReader()": lambda f: SeekingReader(f).iter_messages(),
        "NonSeekingReader(validate_crcs=True)": lambda f: NonSeekingReader(f, validate_crcs=True).iter_messages(),
        "NonSeekingReader(), file order": lambda f: NonSeekingReader(f).iter_messages(log_time_order=False),
    }
    print(f"a log of {len(truth)} messages in {len(chunks)} chunks ({len(bank.names)} sensors x {args.frames} frames):")
    for case, blob in (("cut at 55%", data[: int(len(data) * 0.55)]), ("one chunk byte flipped", bytes(flipped))):
        for name, messages in readers.items():
            n = wrong = 0
            try:
                for _s, _c, m in messages(io.BytesIO(blob)):
                    n += 1
                    wrong += truth.get((m.channel_id, m.sequence)) != m.data
                end = "ends without an error"
            except Exception as e:  # what each stops with is the measurement
                end = f"stops: {type(e).__name__}"
            print(f"  {case:22s} {name:38s} {n:4d} messages ({wrong} corrupt), {end}")
        cut = os.path.join(tmp, "damaged.mcap")
        with open(cut, "wb") as f:
            f.write(blob)
        problems = []
        n = sum(1 for _ in read(cut, on_error=problems.append))
        print(f"  {case:22s} {'sportcap read':38s} {n:4d} sweeps of {len(bank.names) * args.frames}, problems: "
              f"{', '.join(p.kind for p in problems)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("files", "codec", "damage"), help="run one part (default: all)")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--sensors", type=int, default=4)
    ap.add_argument("--points", type=int, default=60_000, help="points per sweep")
    ap.add_argument("--compression", nargs="+", default=["zstd", "lz4"], choices=("zstd", "lz4", "none"))
    ap.add_argument("--repeats", type=int, default=3, help="interleaved runs of the files part")
    ap.add_argument("--codec-repeats", type=int, default=200, help="interleaved repeats of the codec part")
    ap.add_argument("--dir", default=None, help="where to write (default: a temporary folder)")
    args = ap.parse_args(argv)

    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"{cpus} CPUs")
    if args.only in (None, "codec"):
        bench_codec(args)
    if args.only == "codec":
        return 0
    bank = Bank(args.sensors, args.points)
    print(f"{args.sensors} sensors x {bank.points} points, {args.frames} frames")
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        if args.only in (None, "files"):
            bench_files(bank, args, tmp)
        if args.only in (None, "damage"):
            bench_damage(bank, args, tmp)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
