"""A batch's progress: one bar (logs done, frames per second, time left), a line per finished log,
and the run's table, DIR/batch.json and DIR/batch.csv, rewritten as each log finishes."""

from __future__ import annotations

import csv
import io
import json
import sys
import time
from pathlib import Path

from sportcap.atomic import atomic_path

CSV_COLUMNS = ("name", "status", "reused", "attempts", "frames", "tracks", "seconds", "frames_per_s", "peak_rss_mb",
               "warnings", "error", "log")


class Progress:
    """Tracks every log's record (manifest order) and shows and writes them as they come."""

    def __init__(self, out: Path, names: list[str], header: dict, show_bar: bool = True):
        from tqdm import tqdm

        self.out, self.header = out, header
        self.records: dict[str, dict] = {n: {"name": n, "status": "pending"} for n in names}
        self.started = time.time()
        self._frames = 0
        self._bar = tqdm(total=len(names), unit="log", desc="batch", disable=not show_bar, file=sys.stderr)

    def done(self, record: dict) -> None:
        """A log finished (or was found finished by an earlier run: record["reused"])."""
        self.records[record["name"]] = record
        if not record.get("reused"):
            self._frames += record.get("frames") or 0
        elapsed = max(time.time() - self.started, 1e-9)
        self._bar.set_postfix_str(f"{self._frames / elapsed:.1f} frames/s", refresh=False)
        self._bar.update(1)
        self._bar.write(line(record), file=sys.stdout)
        self.write()

    def close(self) -> dict:
        self._bar.close()
        return self.write()

    def report(self) -> dict:
        recs = list(self.records.values())
        counts = {s: sum(r["status"] == s for r in recs) for s in ("done", "damaged", "failed", "pending")}
        counts["reused"] = sum(bool(r.get("reused")) for r in recs)
        return {**self.header, "seconds": round(time.time() - self.started, 3), "counts": counts,
                "frames": sum(r.get("frames") or 0 for r in recs if not r.get("reused")), "logs": recs}

    def write(self) -> dict:
        report = self.report()
        with atomic_path(self.out / "batch.json") as tmp:
            tmp.write_text(json.dumps(report, indent=1))
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for r in report["logs"]:
            w.writerow([len(r.get("warnings") or []) if c == "warnings" else _cell(r.get(c)) for c in CSV_COLUMNS])
        with atomic_path(self.out / "batch.csv") as tmp:
            tmp.write_text(buf.getvalue())
        return report


def _cell(v):
    return "" if v is None else v


def line(r: dict) -> str:
    """One log's line: `s1: done, 30 frames, 4 tracks in 2.1 s (14.3 frames/s)`."""
    if r["status"] == "failed":
        return f"{r['name']}: FAILED: {r['error']}"
    what = f"{r['frames']} frames, {r['tracks']} tracks"
    if r.get("reused"):
        return f"{r['name']}: {r['status']} by an earlier run with the same log and config ({what}); skipped"
    text = f"{r['name']}: {r['status']}, {what} in {r['seconds']:.1f} s ({r['frames_per_s']} frames/s)"
    if r.get("attempts", 1) > 1:
        text += f" after {r['attempts'] - 1} lost worker(s)"
    if r["status"] == "damaged":
        text += "; the log is damaged: " + "; ".join(r["warnings"][:2])
    return text
