"""A result folder of `sportcap process` to players.csv, team.csv and report.html.

`compute` reads tracks.csv (and bodies.npz, summary.json when there) and returns every table;
`run` also writes them, each under a temporary name, all renamed only once all are written.
"""

from __future__ import annotations

import json
import os
import time
import zipfile
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from sportcap.analytics.body import BODY_COLUMNS, body_metrics
from sportcap.analytics.config import AnalyticsConfig
from sportcap.analytics.kinematics import Motion, TrackTable, kinematics
from sportcap.analytics.physical import physical_metrics
from sportcap.analytics.shape import team_shape
from sportcap.analytics.teams import (
    TEAMS,
    RosterEntry,
    Teams,
    assign_teams,
    chains,
    formations,
    read_roster,
)
from sportcap.atomic import atomic_path
from sportcap.errors import InputError, OutputError

OUTPUTS = ("players.csv", "team.csv", "report.html")
_TRACK_COLUMNS = ("frame", "timestamp_ns", "track_id", "x", "y", "vx", "vy")
ROSTER_SLACK_S = 1.0  # a roster entry's track must be on the pitch within this of its `at`


@dataclass
class Analysis:
    """What `compute` found: players (one row per track), team (per frame and team), the inputs
    the report draws (table, motion, row frame indices, frame stamps), pitch (length, width) m,
    t0_ns (the session clock's zero), the teams, the warnings, facts for the report and the config."""

    players: pd.DataFrame
    team: pd.DataFrame
    table: TrackTable
    motion: Motion
    row_frame: np.ndarray
    stamps_ns: np.ndarray
    pitch: tuple[float, float]
    t0_ns: int
    teams: Teams
    warnings: list[str]
    info: dict
    config: AnalyticsConfig


def read_tracks(path: Path) -> tuple[pd.DataFrame, list[str]]:
    """tracks.csv's columns the analytics use, rows with NaN positions left out (a warning names
    their tracks); a missing, unreadable or empty file is an InputError naming it."""
    if not path.is_file():
        raise InputError(f"{path}: no such file (not a result folder of `sportcap process`?)")
    try:
        df = pd.read_csv(
            path,
            usecols=lambda c: c in _TRACK_COLUMNS,
            dtype={"frame": np.int64, "timestamp_ns": np.int64, "track_id": np.int64},
        )
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not a tracks table ({str(e).splitlines()[0]})") from None
    missing = [c for c in _TRACK_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"{path}: not a tracks table (no column {', '.join(missing)})")
    if df.empty:
        raise InputError(f"{path}: no tracks (an empty session): nothing to analyse")
    warnings = []
    bad = ~np.isfinite(df[["x", "y"]].to_numpy()).all(1)
    if bad.any():
        ids = sorted(set(df["track_id"][bad].tolist()))
        warnings.append(f"{path}: {int(bad.sum())} rows with NaN or infinite positions left out (tracks {_ids(ids)})")
        df = df[~bad]
        if df.empty:
            raise InputError(f"{path}: no row has a finite position: nothing to analyse")
    return df, warnings


def _ids(ids: list[int], most: int = 10) -> str:
    return ", ".join(map(str, ids[:most])) + (f" and {len(ids) - most} more" if len(ids) > most else "")


def body_stamps(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """bodies.npz's (K,) track ids and (T,) stamps ns; None without the file."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return z["track_ids"].astype(np.int64), z["timestamps_ns"].astype(np.int64)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(f"{path}: not a readable bodies file ({e})") from None


def iter_joints(path: Path, ids: np.ndarray):
    """(track id, (T, 24, 3) float32 joints) of bodies.npz for the tracks in ids, read one track at
    a time from the file's `joints` member (K, T, 24, 3), so memory holds one track's; the file's
    other arrays are not read."""
    track_ids, stamps = body_stamps(path)
    wanted = set(np.asarray(ids).tolist())
    try:
        with zipfile.ZipFile(path) as zf, zf.open("joints.npy") as f:
            version = np.lib.format.read_magic(f)
            header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = header(f)
            if fortran or tuple(shape) != (len(track_ids), len(stamps), 24, 3):
                raise InputError(f"{path}: joints has shape {shape}, expected ({len(track_ids)}, {len(stamps)}, 24, 3)")
            block = int(np.prod(shape[1:])) * dtype.itemsize
            for tid in track_ids.tolist():
                data = f.read(block)
                if len(data) != block:
                    raise InputError(f"{path}: joints ends early")
                if tid in wanted:
                    yield tid, np.frombuffer(data, dtype).reshape(shape[1:])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        if isinstance(e, InputError):
            raise
        raise InputError(f"{path}: not a readable bodies file ({e})") from None


def _venue_pitch(summary: dict) -> tuple[float, float]:
    from sportcap.venue import load_venue

    v = load_venue(summary.get("venue") or "football")
    return float(v.field_length_m), float(v.field_width_m)


def _resolve_roster(roster: list[RosterEntry], table: TrackTable, warnings: list[str]) -> dict[int, int]:
    """{entry index: track index} of the entries whose track exists (at its time, when given);
    the others are named in one warning."""
    index = {int(t): k for k, t in enumerate(table.ids)}
    rows, unknown = {}, []
    for i, e in enumerate(roster):
        k = index.get(e.track)
        if k is not None and e.at_s is not None:
            t = table.t[table.start[k] : table.start[k + 1]]
            if not (t[0] - ROSTER_SLACK_S <= e.at_s <= t[-1] + ROSTER_SLACK_S):
                k = None
        if k is None:
            unknown.append(f"{e.track}" + (f" at {e.at_s:g} s" if e.at_s is not None else ""))
        else:
            rows[i] = k
    if unknown:
        warnings.append(f"roster: {len(unknown)} entries name tracks not in tracks.csv (at that time): {_ids(unknown)}")
    return rows


def _interp_track(motion: Motion, k: int, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(n, C) values of track k's samples at times t (T,) -> (T, C), NaN where the track has no
    sample within half a grid step (outside its segments)."""
    s = slice(motion.start[k], motion.start[k + 1])
    ts, vs = motion.t[s], values[s]
    out = np.full((len(t), vs.shape[1]), np.nan)
    if not len(ts):
        return out
    i = np.clip(np.searchsorted(ts, t), 1, max(len(ts) - 1, 1))
    near = np.minimum(np.abs(t - ts[i - 1]), np.abs(t - ts[np.minimum(i, len(ts) - 1)]))
    seg = motion.segment[s]
    same = seg[i - 1] == seg[np.minimum(i, len(ts) - 1)]
    ok = (near <= motion.dt / 2 + 1e-9) | (same & (t >= ts[0]) & (t <= ts[-1]))
    for c in range(vs.shape[1]):
        out[ok, c] = np.interp(t[ok], ts, vs[:, c])
    return out


def track_speed_at(motion: Motion, table: TrackTable) -> np.ndarray:
    """(R,) each table row's speed from the motion, m/s (0 where the track has no sample)."""
    out = np.zeros(len(table.t))
    for k in range(len(table.ids)):
        r = slice(table.start[k], table.start[k + 1])
        out[r] = np.nan_to_num(_interp_track(motion, k, table.t[r], motion.speed[:, None])[:, 0])
    return out


def compute(
    result_dir: str | os.PathLike,
    config: AnalyticsConfig | str | os.PathLike | None = None,
    roster: list[RosterEntry] | str | os.PathLike | None = None,
    summary: dict | None = None,
) -> Analysis:
    """Every table of the analytics for a result folder, nothing written (module docstring).
    summary: the run's summary (venue, first_stamp_ns) when the folder has no summary.json yet."""
    folder = Path(result_dir)
    cfg = config if isinstance(config, AnalyticsConfig) else AnalyticsConfig.load(config)
    entries = roster if roster is None or isinstance(roster, list) else read_roster(roster)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such result folder")
    df, warnings = read_tracks(folder / "tracks.csv")
    summary = dict(summary or {})
    if not summary and (folder / "summary.json").is_file():
        try:
            summary = json.loads((folder / "summary.json").read_text())
        except (OSError, ValueError) as e:
            warnings.append(f"{folder / 'summary.json'}: unreadable ({e}); the venue is taken as football")
    pitch = _venue_pitch(summary)
    stamps_col = df["timestamp_ns"].to_numpy()
    t0 = int(summary.get("first_stamp_ns") or stamps_col.min())
    t0 = min(t0, int(stamps_col.min()))
    stamps, frame = np.unique(stamps_col, return_inverse=True)
    table = TrackTable.from_rows(
        df["track_id"].to_numpy(),
        (stamps_col - t0) * 1e-9,
        df[["x", "y"]].to_numpy(),
        df[["vx", "vy"]].to_numpy(),
        frame,
    )
    row_frame = table.frame
    motion = kinematics(table, cfg.kinematics)
    phys = physical_metrics(motion, cfg.physical)
    K = len(table.ids)
    first, last = table.start[:-1], table.start[1:] - 1
    pred = chains(table.t[first], table.t[last], table.xy[first], table.xy[last], cfg.teams)
    row_speed = track_speed_at(motion, table)
    forms = formations(row_frame, table.t, table.xy, row_speed, pitch, cfg.teams)
    roster_rows = _resolve_roster(entries, table, warnings) if entries else {}
    teams = assign_teams(
        table.row_track,
        forms,
        pred,
        table.t[first],
        table.t[last],
        table.xy[first],
        table.xy[last],
        pitch,
        cfg.teams,
        entries,
        roster_rows,
    )
    warnings += teams.warnings
    players = pd.DataFrame(
        {
            "track_id": table.ids,
            "team": teams.labels,
            "team_source": teams.source,
            "jersey": pd.array([j if j >= 0 else None for j in teams.jersey.tolist()], dtype="Int64"),
            "name": teams.name,
            "first_s": table.t[first],
            "last_s": table.t[last],
            **phys,
        }
    )
    bodies = body_stamps(folder / "bodies.npz")
    if bodies is not None:
        bt = (bodies[1] - t0) * 1e-9
        cols = {c: np.full(K, np.nan) for c in BODY_COLUMNS}
        row = {int(t): k for k, t in enumerate(table.ids)}
        for tid, joints in iter_joints(folder / "bodies.npz", table.ids):
            k = row[tid]
            vel = _interp_track(motion, k, bt, motion.velocity)
            m = body_metrics(joints[None].astype(np.float64), bt, vel[None], cfg.body, cfg.kinematics.max_gap_s)
            for c in BODY_COLUMNS:
                cols[c][k] = m[c][0]
        for c in BODY_COLUMNS:
            players[c] = cols[c]
        players["steps"] = players["steps"].astype("Int64")
        players["jumps"] = players["jumps"].astype("Int64")
    home_half = -1 if cfg.teams.home_side == "left" else 1
    row_team = teams.team[table.row_track]
    shape = team_shape(
        row_frame,
        table.xy,
        np.where(row_team <= 1, row_team, -1),
        len(stamps),
        pitch[0],
        (float(home_half), float(-home_half)),
        cfg.shape,
    )
    frame_no = np.zeros(len(stamps), np.int64)
    frame_no[frame] = df["frame"].to_numpy()  # tracks.csv's frame numbers, for joining the tables
    team = _team_table(shape, frame_no, stamps, t0)
    info = {
        "venue": summary.get("venue") or "football",
        "log": summary.get("log"),
        "frames": len(stamps),
        "tracks": K,
        "duration_s": float((stamps[-1] - stamps[0]) * 1e-9),
        "kickoffs_s": [round(f.t_s, 2) for f in teams.formations],
        "bodies": bodies is not None,
    }
    return Analysis(players, team, table, motion, row_frame, stamps, pitch, t0, teams, warnings, info, cfg)


def _team_table(shape: dict[str, np.ndarray], frame_no: np.ndarray, stamps: np.ndarray, t0: int) -> pd.DataFrame:
    """Shape arrays (F, 2) of the frames (F,) numbered frame_no -> one row per frame and team
    that has players in it."""
    parts = []
    for k in (0, 1):
        d = {"frame": frame_no, "timestamp_ns": stamps, "t_s": (stamps - t0) * 1e-9, "team": TEAMS[k]}
        d.update({c: v[:, k] for c, v in shape.items()})
        part = pd.DataFrame(d)
        parts.append(part[part["players"] > 0])
    return pd.concat(parts).sort_values(["frame", "team"], kind="stable").reset_index(drop=True)


def run(
    result_dir: str | os.PathLike,
    config: AnalyticsConfig | str | os.PathLike | None = None,
    roster: list[RosterEntry] | str | os.PathLike | None = None,
    summary: dict | None = None,
    into: Callable[[str], Path] | None = None,
) -> dict:
    """Compute the analytics of a result folder and write players.csv, team.csv and report.html
    (all or none); returns a summary: outputs, players, teams, warnings, seconds.

    into: where each output goes (`ResultSet.path`, inside a run that commits them with the rest),
    else into the folder, each under a temporary name until all are written. summary: as compute's.
    """
    from sportcap.analytics.report import write_report

    t_start = time.perf_counter()
    a = compute(result_dir, config, roster, summary)
    folder = Path(result_dir)

    def write(paths: dict[str, Path]) -> None:
        a.players.round(4).to_csv(paths["players.csv"], index=False)
        a.team.round(4).to_csv(paths["team.csv"], index=False)
        write_report(a, paths["report.html"])

    try:
        if into is not None:
            write({name: into(name) for name in OUTPUTS})
        else:
            with ExitStack() as stack:  # every file under a temporary name until all are written
                write({name: stack.enter_context(atomic_path(folder / name)) for name in OUTPUTS})
    except OSError as e:
        raise OutputError(f"{folder}: cannot write the analytics ({e.strerror or e})") from None
    counts = a.players["team"].value_counts()
    return {
        **a.info,
        "outputs": list(OUTPUTS),
        "players": len(a.players),
        "teams": {t: int(counts.get(t, 0)) for t in TEAMS},
        "warnings": a.warnings,
        "speed_spikes": int(a.players["speed_spikes"].sum()),
        "accel_spikes": int(a.players["accel_spikes"].sum()),
        "seconds": round(time.perf_counter() - t_start, 3),
    }
