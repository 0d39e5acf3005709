"""Fault injection for `sportcap process`: corrupted copies of a small simulated session's log,
each processed, and a table of what became of them.

    python tools/fuzz_logs.py [--session DIR] [--work DIR] [--seed 0] [--cases NAME ...] [--subprocess]

The session (default: simulated into WORK/session: 2 s of basketball, 4 players, two VLP-16) is
corrupted in the ways a log breaks: cut short, bits flipped, a chunk's CRC broken, messages
stored out of order or twice, a cloud without z, NaN and huge coordinates, no sensor poses, no
LiDAR topic, not a log at all. Each copy goes through `sportcap process --no-pose` (in this
process through `sportcap.cli.main`, or with --subprocess as a new `python -m sportcap.cli`),
and the table gives per case: the exit status, what became of it, the frames kept against the
clean log's, whether the outputs are complete (every file summary.json lists is there) or
absent, and the message. What became of it is one of

- "processed": exit 0, a complete result (nothing of the log was lost, or what was lost is handled);
- "processed, marked": exit 1, a complete result with `damaged` in summary.json;
- "refused, one line": exit 1, no output folder, one line on stderr;

and anything else is a defect: "exit 0, no results", "traceback", "refused, several lines",
"other". The exit status of the script is 1 if any row is a defect.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
import traceback
from collections.abc import Callable
from pathlib import Path

import numpy as np

ACCEPTED = ("processed", "processed, marked", "refused, one line")
RIG = """sensors:
  - {name: vlp_north, preset: vlp-16, phase_ns: 0,
     pose: {x: -7.0, y: 9.0, z: 4.0, yaw_deg: -90.0, pitch_deg: 12.0}}
  - {name: vlp_south, preset: vlp-16, phase_ns: 48700000,
     pose: {x: 7.0, y: -9.0, z: 4.0, yaw_deg: 90.0, pitch_deg: 12.0}}
"""


def simulate_session(folder: Path, seed: int = 5, duration_s: float = 2.0, players: int = 4) -> Path:
    """A small basketball session (session.mcap, gt.npz) in folder, simulated once."""
    log = folder / "session.mcap"
    if log.is_file():
        return log
    from sportcap.sim.session import SimConfig, simulate

    folder.mkdir(parents=True, exist_ok=True)
    rig = folder / "rig.yaml"
    rig.write_text(RIG)
    simulate(SimConfig(venue="basketball", scenario="basketball", players=players, duration_s=duration_s, seed=seed,
                       sensors=str(rig)), folder, progress=False)
    return log


# --------------------------------------------------------------------------------------------
# Corruptions: each writes a damaged copy of `src` at `dst` (rng: numpy Generator).


def _chunks(src: Path) -> list:
    from mcap.reader import make_reader

    with open(src, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def truncate(keep: float) -> Callable:
    """The first `keep` of the file: a fraction of it (< 1), or a number of bytes."""
    def make(src: Path, dst: Path, rng) -> None:
        data = src.read_bytes()
        dst.write_bytes(data[: int(len(data) * keep) if keep < 1 else int(keep)])
    return make


def flip_bits(src: Path, dst: Path, rng) -> None:
    """A few bits flipped inside one chunk's compressed records (its CRC then fails)."""
    data = bytearray(src.read_bytes())
    c = _chunks(src)[len(_chunks(src)) // 2]
    for pos in rng.integers(c.chunk_start_offset + 64, c.chunk_start_offset + c.chunk_length, 8):
        data[int(pos)] ^= 1 << int(rng.integers(8))
    dst.write_bytes(bytes(data))


def break_crc(src: Path, dst: Path, rng) -> None:
    """One chunk's uncompressed_crc field changed: the data is intact, its check fails."""
    data = bytearray(src.read_bytes())
    c = _chunks(src)[1]
    at = c.chunk_start_offset + 9 + 24  # opcode, length, then start, end, size, crc
    data[at:at + 4] = bytes(b ^ 0xFF for b in data[at:at + 4])
    dst.write_bytes(bytes(data))


def zero_block(src: Path, dst: Path, rng) -> None:
    """64 KiB of zeros in the middle of the file (a bad disk block)."""
    data = bytearray(src.read_bytes())
    at = len(data) // 2
    data[at:at + 65536] = bytes(min(65536, len(data) - at))
    dst.write_bytes(bytes(data))


def _rewrite(src: Path, dst: Path, edit: Callable, metadata: bool = True, log_time_order: bool = False,
             arrange: Callable[[list], list] = lambda rows: rows) -> None:
    """Copy src message by message with the stock mcap writer; edit(topic, schema name, log_time,
    data) returns the [(log_time, data)] to write in its place (none: dropped); arrange(rows)
    gives the (channel, log_time, data) rows in the order they are stored."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        w = Writer(out)
        header = reader.get_header()  # the same writer's name: the same reader picks the copy up
        w.start(profile=header.profile, library=header.library)
        for m in reader.iter_metadata() if metadata else ():  # first, as the log had them
            w.add_metadata(m.name, m.metadata)
        schemas, channels, pending = {}, {}, []
        for schema, channel, message in reader.iter_messages(log_time_order=log_time_order):
            kept = edit(channel.topic, schema.name if schema else "", message.log_time, message.data)
            if kept and channel.id not in channels:  # a topic whose messages all go is not declared
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas.get(schema.id, 0) if schema else 0)
            pending += [(channels[channel.id], t, data) for t, data in kept]
        for cid, t, data in arrange(pending):
            w.add_message(cid, t, data, t)
        w.finish()


def reorder(src: Path, dst: Path, rng, metadata: bool = True) -> None:
    """Every message kept, stored in shuffled windows of 12 (a valid MCAP; log times unchanged)."""

    def shuffled(rows: list) -> list:
        return [rows[a + i] for a in range(0, len(rows), 12) for i in rng.permutation(len(rows[a:a + 12]))]

    _rewrite(src, dst, lambda topic, schema, t, data: [(t, data)], metadata, log_time_order=True, arrange=shuffled)


def duplicate(src: Path, dst: Path, rng) -> None:
    """Every message stored twice (a recorder that logged each sweep two times)."""
    _rewrite(src, dst, lambda topic, schema, t, data: [(t, data), (t, data)])


def _clouds(src: Path, dst: Path, change: Callable) -> None:
    """Rewrite each PointCloud2 as change(message dict, xyz view) -> message dict."""
    from mcap_ros2._dynamic import serialize_dynamic
    from mcap_ros2.decoder import DecoderFactory

    from sportcap.formats.lidar_mcap import POINTCLOUD2_DEFINITION

    name = "sensor_msgs/msg/PointCloud2"
    encode = serialize_dynamic(name, POINTCLOUD2_DEFINITION)[name]
    decode = DecoderFactory().decoder_for("cdr", _Schema(name, "ros2msg", POINTCLOUD2_DEFINITION.encode()))

    def edit(topic, schema, t, data):
        if schema != name or not topic.endswith("/points"):
            return [(t, data)]
        m = decode(data)
        msg = {"header": {"stamp": {"sec": m.header.stamp.sec, "nanosec": m.header.stamp.nanosec},
                          "frame_id": m.header.frame_id},
               "height": m.height, "width": m.width,
               "fields": [{"name": f.name, "offset": f.offset, "datatype": f.datatype, "count": f.count}
                          for f in m.fields],
               "is_bigendian": m.is_bigendian, "point_step": m.point_step, "row_step": m.row_step,
               "data": bytearray(m.data), "is_dense": m.is_dense}
        xyz = np.ndarray((m.width * m.height, 3), "<f4", msg["data"], 0, (m.point_step, 4))
        msg = change(msg, xyz)
        msg["data"] = bytes(msg["data"])
        return [(t, bytes(encode(msg)))]

    _rewrite(src, dst, edit)


class _Schema:
    def __init__(self, name, encoding, data):
        self.name, self.encoding, self.data, self.id = name, encoding, data, 1


def drop_z(src: Path, dst: Path, rng) -> None:
    """PointCloud2s without their z field (the data as before)."""
    def change(msg, xyz):
        msg["fields"] = [f for f in msg["fields"] if f["name"] != "z"]
        return msg
    _clouds(src, dst, change)


def nan_points(src: Path, dst: Path, rng) -> None:
    """A tenth of each sweep's points NaN."""
    def change(msg, xyz):
        xyz[rng.random(len(xyz)) < 0.1] = np.nan
        return msg
    _clouds(src, dst, change)


def huge_points(src: Path, dst: Path, rng) -> None:
    """A few points per sweep 1e30 m away (finite, but they overflow float32 products)."""
    def change(msg, xyz):
        xyz[rng.random(len(xyz)) < 0.01] = np.float32(1e30)
        return msg
    _clouds(src, dst, change)


def no_poses(src: Path, dst: Path, rng) -> None:
    """The /tf topic and the sensors' metadata removed: no sensor has a pose."""
    _rewrite(src, dst, lambda topic, schema, t, data: [] if topic == "/tf" else [(t, data)], metadata=False)


def only_tf(src: Path, dst: Path, rng) -> None:
    """Every LiDAR topic removed: only /tf left."""
    _rewrite(src, dst, lambda topic, schema, t, data: [(t, data)] if topic == "/tf" else [])


def garbage(src: Path, dst: Path, rng) -> None:
    dst.write_bytes(rng.integers(0, 256, 100_000, dtype=np.uint8).tobytes())


def empty(src: Path, dst: Path, rng) -> None:
    dst.write_bytes(b"")


CASES: dict[str, Callable] = {
    "clean": lambda src, dst, rng: shutil.copyfile(src, dst),
    "truncated at 50%": truncate(0.5),
    "truncated at 95%": truncate(0.95),
    "truncated to 1 KiB": truncate(1024),
    "truncated to 16 bytes": truncate(16),
    "bit flips in a chunk": flip_bits,
    "a chunk's CRC broken": break_crc,
    "64 KiB zeroed": zero_block,
    "stored out of order": reorder,
    "every message twice": duplicate,
    "no z field": drop_z,
    "NaN points": nan_points,
    "huge coordinates": huge_points,
    "no sensor poses": no_poses,
    "only /tf": only_tf,
    "random bytes": garbage,
    "empty file": empty,
}


# --------------------------------------------------------------------------------------------
# Running and judging


def run_process(log: Path, out: Path, in_subprocess: bool) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of `sportcap process LOG --out OUT --no-pose --quiet`; a
    traceback in this process is returned as stderr, status -1."""
    argv = ["process", str(log), "--out", str(out), "--no-pose", "--quiet"]
    if in_subprocess:
        r = subprocess.run([sys.executable, "-m", "sportcap.cli", *argv], capture_output=True, text=True, check=False)
        return r.returncode, r.stdout, r.stderr
    from sportcap.cli import main

    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            rc = main(argv)
        except BaseException:  # noqa: BLE001 - a traceback is what this row reports
            stderr.write(traceback.format_exc())
            rc = -1
    return rc, stdout.getvalue(), stderr.getvalue()


def judge(rc: int, stderr: str, out: Path, clean_frames: int | None) -> dict:
    """The row of one case (module docstring)."""
    summary = None
    if (out / "summary.json").is_file():
        summary = json.loads((out / "summary.json").read_text())
    complete = summary is not None and all((out / n).is_file() for n in summary["outputs"])
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("sportcap: ")]
    if "Traceback (most recent call last)" in stderr:
        outcome = "traceback"
    elif rc == 0:
        outcome = "processed" if complete else "exit 0, no results"
    elif complete and summary["damaged"]:
        outcome = "processed, marked"
    elif not out.exists():
        outcome = "refused, one line" if len(lines) == 1 and errors else "refused, several lines"
    else:
        outcome = "other"
    frames = summary["frames"] if summary else 0
    warnings = [ln for ln in lines if ln.startswith("warning: ")]
    # what was lost (the first warning) for a marked result, else the refusal, else the first note
    if outcome == "processed, marked" and warnings:
        message = warnings[0]
    else:
        message = errors[-1] if errors else (warnings or [""])[0]
    return {"exit": rc, "outcome": outcome, "frames": frames, "clean_frames": clean_frames,
            "outputs": "complete" if complete else ("absent" if not out.exists() else "partial"),
            "message": message.removeprefix("sportcap: ").removeprefix("warning: ")}


def fuzz(log: Path, work: Path, seed: int = 0, cases: list[str] | None = None,
         in_subprocess: bool = False) -> list[dict]:
    """Run each case (default all) on corrupted copies of `log` under `work`; the rows, in order."""
    work.mkdir(parents=True, exist_ok=True)
    rows, clean_frames = [], None
    names = ["clean", *[c for c in (cases or CASES) if c != "clean"]]
    for i, name in enumerate(names):
        rng = np.random.default_rng([seed, i])
        slug = "".join(ch if ch.isalnum() else "-" for ch in name).strip("-")
        bad, out = work / f"{slug}.mcap", work / f"{slug}-out"
        shutil.rmtree(out, ignore_errors=True)
        CASES[name](log, bad, rng)
        rc, _stdout, stderr = run_process(bad, out, in_subprocess)
        row = {"case": name, **judge(rc, stderr.replace(f"{work}{os.sep}", ""), out, clean_frames)}
        if name == "clean":
            clean_frames = row["clean_frames"] = row["frames"]
        rows.append(row)
        bad.unlink()
    return rows


def table(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    head = "| case | exit | outcome | frames kept | outputs | message |\n|---|---|---|---|---|---|\n"
    body = "".join(
        f"| {r['case']} | {r['exit']} | {r['outcome']} | {r['frames']} / {r['clean_frames']} | {r['outputs']} | "
        f"{r['message'][:110].replace('|', '/')} |\n" for r in rows)
    return head + body


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--session", type=Path, default=None,
                   help="folder with a clean session.mcap (default: simulate one in WORK/session)")
    p.add_argument("--work", type=Path, default=Path("out/fuzz"), help="scratch folder (default out/fuzz)")
    p.add_argument("--seed", type=int, default=0, help="seed of the corruptions (default 0)")
    p.add_argument("--cases", nargs="+", default=None, choices=list(CASES), metavar="NAME", help="only these cases")
    p.add_argument("--subprocess", action="store_true", help="run each case as a new `python -m sportcap.cli` process")
    p.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    a = p.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    log = (a.session / "session.mcap") if a.session else simulate_session(a.work / "session")
    rows = fuzz(log, a.work, a.seed, a.cases, a.subprocess)
    print(table(rows), end="")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    bad = [r["case"] for r in rows if r["outcome"] not in ACCEPTED]
    print(f"{len(rows) - len(bad)} of {len(rows)} cases processed or refused as they should be"
          + (f"; defects: {', '.join(bad)}" if bad else ""))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
