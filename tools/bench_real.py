"""Every real recording in ../shared/data/real through sportcap's readers: point counts against the
vendor decoders', dropped sweeps, tracks, read speed on one core and peak memory.

    python tools/bench_real.py                      # the table (markdown) on stdout
    python tools/bench_real.py --repeats 9 --real PATH

Per file:
- points / sweep: ours, and "=" when every sweep's count equals the vendor decoder's own
  (ouster-sdk's nonzero ranges, velodyne-decoder's points, pypcd4's points; the ROS 2 bag through
  rosbags and velodyne-decoder's ScanDecoder), else the vendor's counts;
- dropped: sweeps ingest drops (identity poses), and in brackets those the slot rule it replaced
  (slots counted from the first stamp, floor((t - t0) / median period)) would have dropped;
- tracks: confirmed tracks of `process` (tracking only, the football venue's zone) with each
  sensor levelled on its floor (sportcap.calibrate.ground) at x = y = 0: the files are streets and
  rooms, where every track is a pedestrian, a car or a false one;
- read: sweeps per second of `open_log(...).read()` on one core (the child process is pinned to one
  CPU), median of --repeats reads: "steady" times the sweeps after the first (what a long
  recording reads at; files of 3 sweeps or more), "file" the whole read from opening the file;
  "steady sweeps / CPU s" the same per second of the child's CPU time (what one core does, however
  busy the machine is with other work); x real time = that rate (else the file rate) / the
  sensor's rate (its metadata's, else 1 / its median sweep interval; unknown for one sweep
  without metadata);
- vendor / ours: the vendor decoder's own time over the file (decoding only, as vendor_counts
  runs it: no conversion to sweeps) over ours, the same file, process and core: the share of the
  read that is the decoder's;
- peak MB: the child's peak resident memory while reading (Linux's VmHWM, restarted before the
  reads), above what it held before them.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

REAL = Path(os.environ.get("SPORTCAP_REAL", Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))


def recordings(real: Path) -> list[Path]:
    files = [
        *sorted((real / "ouster-sdk").glob("*.pcap")),
        *sorted((real / "velodyne").glob("*.pcap")),
        *sorted((real / "nebula").glob("*.pcd")),
    ]
    return files + sorted(p for p in (real / "nebula").iterdir() if p.is_dir())


def _rss_kb(key: str) -> int:
    """This process's resident memory (VmRSS) or its peak (VmHWM), kB, from /proc."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise OSError(f"/proc/self/status has no {key}")


def _read_child(path: str, repeats: int, queue) -> None:
    """In a child pinned to one CPU: read the file `repeats` times; send timings, counts, memory."""
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    from sportcap.formats import open_log

    open_log(path)  # imports and first-use costs outside the timing
    base = _rss_kb("VmRSS")
    Path("/proc/self/clear_refs").write_text("5")  # restart the peak (VmHWM) from here
    whole, steady, steady_cpu, sweeps = [], [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        src = open_log(path)
        stamps = []
        for f in src.read(on_error=lambda p: None):
            stamps.append((time.perf_counter(), time.process_time()))
            sweeps.append((f.sensor, f.stamp_ns, len(f.points)))
        whole.append(time.perf_counter() - t0)
        if len(stamps) > 2:  # two sweeps are often a sweep and the fragment after it
            steady.append((stamps[-1][0] - stamps[0][0]) / (len(stamps) - 1))
            steady_cpu.append((stamps[-1][1] - stamps[0][1]) / (len(stamps) - 1))
    peak = _rss_kb("VmHWM")
    vendor = []
    for _ in range(repeats):  # the baseline: the vendor's decoder alone, same core
        t0 = time.perf_counter()
        counts = vendor_counts(Path(path))
        vendor.append(time.perf_counter() - t0)
    n = len(sweeps) // repeats
    queue.put(
        {
            "sweeps": sweeps[:n],
            "whole_s": float(np.median(whole)),
            "steady_s": float(np.median(steady)) if steady else None,
            "steady_cpu_s": float(np.median(steady_cpu)) if steady_cpu else None,
            "peak_mb": (peak - base) / 1024,
            "kind": src.kind,
            "period_ns": src.period_ns,
            "sensors": src.sensors,
            "vendor": counts,
            "vendor_s": float(np.median(vendor)),
        }
    )


def read_in_child(path: Path, repeats: int) -> dict:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_read_child, args=(str(path), repeats, q))
    p.start()
    out = q.get()
    p.join()
    return out


def vendor_counts(path: Path) -> list[int]:
    """Points per sweep as the vendor's own decoder counts them."""
    if path.is_dir():  # the ROS 2 bag of Velodyne packets
        import velodyne_decoder as vd
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        from sportcap.formats.rosbag import VELODYNE_MSGS, VELODYNE_SCAN

        store = get_typestore(Stores.ROS2_HUMBLE)
        store.register(get_types_from_msg(VELODYNE_MSGS, VELODYNE_SCAN))
        decoder, counts = vd.ScanDecoder(vd.Config()), []
        with Reader(path) as r:
            for conn, _t, raw in r.messages():
                packets = vd.PacketVector()
                for p in store.deserialize_cdr(raw, conn.msgtype).packets:
                    packets.append(vd.VelodynePacket(p.stamp.sec + p.stamp.nanosec * 1e-9, p.data.tobytes()))
                counts.append(len(decoder.decode(packets, True)[1]))
        return counts
    if path.suffix == ".pcd":
        from pypcd4 import PointCloud

        return [PointCloud.from_path(path).points]
    if path.with_suffix(".json").is_file():
        from ouster.sdk import core, open_source

        return [
            int((s[0].field(core.ChanField.RANGE) > 0).sum())
            for s in open_source(str(path), meta=[str(path.with_suffix(".json"))])
        ]
    import velodyne_decoder as vd

    return [len(p) for _, p in vd.read_pcap(str(path), vd.Config(), as_pcl_structs=True)]


def old_rule_drops(stamps: list[int]) -> int:
    """Sweeps the replaced slot rule dropped: floor((t - t0) / P) with P the median interval."""
    if len(stamps) < 2:
        return 0
    period = np.median(np.diff(stamps))
    slots = (np.asarray(stamps) - stamps[0]) // period
    return int(len(slots) - len(np.unique(slots)))


def levelled_calibration(path: Path, folder: Path) -> tuple[Path, str]:
    """Each sensor levelled on its floor from its first sweep; (YAML, what was done)."""
    import yaml

    from sportcap.calibrate.ground import fit_ground, level
    from sportcap.errors import InputError
    from sportcap.formats import open_log

    first = {}
    for f in open_log(path).read(on_error=lambda p: None):
        first.setdefault(f.sensor, f)
    doc, notes = {}, []
    for s, f in first.items():
        r, t = np.eye(3), np.zeros(3)
        try:
            g = fit_ground(f.points.astype(np.float64), r, t, sensor=s)
            r, t = level(r, t, g)
            notes.append(f"{g.height:.2f} m up, {g.tilt_deg:.1f} deg tilt")
        except InputError as e:
            notes.append(f"not levelled ({e})")
        doc[s] = {"translation": [float(v) for v in t], "rotation": r.tolist()}
    out = folder / "calibration.yaml"
    out.write_text(yaml.safe_dump({"sensors": doc}))
    return out, "; ".join(notes)


def tracks(path: Path, calibration: Path, folder: Path) -> tuple[int, int, dict]:
    """(frames, confirmed tracks, per-sensor counts) of process, tracking only."""
    import dataclasses

    from sportcap.pipeline import OutputsConfig, PipelineConfig, process

    cfg = PipelineConfig.load(None)
    cfg = dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, enabled=False), outputs=OutputsConfig(rrd=False, result_mcap=False))
    s = process(path, folder / "out", cfg, calibration=str(calibration), progress=False)
    return s["frames"], s["tracks"], s["sensors"]


def sensor_rate(info: dict) -> float | None:
    """Sweeps per second of the sensor: its metadata's, else 1 / its median sweep interval; None
    for a single sweep without metadata (its span may be a part sweep)."""
    if info["period_ns"]:
        return 1e9 / info["period_ns"]
    stamps = [s[1] for s in info["sweeps"]]
    return 1e9 / float(np.median(np.diff(stamps))) if len(stamps) > 1 else None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, default=REAL, help=f"folder of real recordings (default {REAL})")
    ap.add_argument("--repeats", type=int, default=5, help="reads per file, the median reported (default 5)")
    args = ap.parse_args()
    if not args.real.is_dir():
        print(f"bench_real: no real recordings at {args.real}", file=sys.stderr)
        return 1
    import torch

    torch.set_num_threads(1)
    from sportcap.ingest import IngestCounts, group
    from sportcap.records import SensorPose

    rows = []
    for path in recordings(args.real):
        info = read_in_child(path, args.repeats)
        counts = [s[2] for s in info["sweeps"]]
        vendor = info["vendor"]
        from sportcap.formats import open_log

        frames = list(open_log(path).read(on_error=lambda p: None))
        ic = IngestCounts()
        list(
            group(
                frames,
                {s: SensorPose(s, np.zeros(3), np.eye(3)) for s in info["sensors"]},
                None,
                lambda m: None,
                ic,
            )
        )
        dropped = sum(c.to_json()["sweeps_dropped"] for c in ic.values())
        with tempfile.TemporaryDirectory() as tmp:
            cal, levelled = levelled_calibration(path, Path(tmp))
            n_frames, n_tracks, _ = tracks(path, cal, Path(tmp))
        steady = 1 / info["steady_s"] if info["steady_s"] else None
        steady_cpu = 1 / info["steady_cpu_s"] if info["steady_cpu_s"] else None
        whole = len(counts) / info["whole_s"]
        rate = sensor_rate(info)
        rows.append(
            [
                f"{path.parent.name}/{path.name}",
                info["kind"],
                ", ".join(info["sensors"]),
                str(len(counts)),
                " ".join(map(str, counts))
                + (" =" if counts == vendor else f" (vendor {' '.join(map(str, vendor))})"),
                f"{dropped} ({old_rule_drops([s[1] for s in info['sweeps']])})",
                f"{n_tracks} in {n_frames}",
                f"{steady:.0f}" if steady else "-",
                f"{steady_cpu:.0f}" if steady_cpu else "-",
                f"{whole:.0f}",
                f"{info['vendor_s'] / info['whole_s']:.2f}",
                f"{(steady_cpu or whole) / rate:.1f}" if rate else "-",
                f"{rate:.1f}" if rate else "-",
                f"{info['peak_mb']:.0f}",
                levelled,
            ]
        )
        print(f"{rows[-1][0]}: done", file=sys.stderr)
    head = [
        "file",
        "read as",
        "sensor",
        "sweeps",
        "points / sweep (= vendor's)",
        "dropped (old rule)",
        "tracks",
        "steady sweeps/s",
        "steady sweeps / CPU s",
        "file sweeps/s",
        "vendor / ours (time)",
        "x real time",
        "sensor Hz",
        "peak MB",
        "levelled",
    ]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
