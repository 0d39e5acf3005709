"""`analytics.rrd`: the team layer of a result folder, to open with its session.rrd
(`write_team_recording`; `sportcap export --format rerun`, and `sportcap process` with its
analytics)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from sportcap.atomic import atomic_path
from sportcap.errors import InputError
from sportcap.export.rerun_layout import (
    EPOCH_FROM_NS,
    FLUSH_EVERY_FRAMES,
    LABEL_LIFT_M,
    SERIES,
    default_blueprint,
    rgba32,
    set_time,
)
from sportcap.export.sinks import RrdPipe

TEAM_RGB = {"home": (31, 119, 180), "away": (214, 39, 40), "other": (150, 150, 150)}
TEAM_RECORDING = "analytics.rrd"
_SHAPE_Z = 0.05  # the team's outline just above the pitch lines
_TEAM_SERIES = (("width_m", "width"), ("length_m", "length"), ("defensive_line_m", "defensive line"))


def player_label(track_id: int, team: str, jersey: int | None, name: str) -> str:
    """The one label a player carries: "H7 Name #12" (home), "A10 #15" (away), "#3" (other)."""
    if team not in ("home", "away"):
        return f"#{track_id}"
    return " ".join(filter(None, [f"{team[0].upper()}{'' if jersey is None else jersey}", name, f"#{track_id}"]))


def _hull(xy: np.ndarray) -> np.ndarray | None:
    """(N, 2) -> the closed convex hull (H + 1, 3) on the pitch, None under 3 points or collinear."""
    from scipy.spatial import ConvexHull, QhullError

    if len(xy) < 3:
        return None
    try:
        ring = xy[ConvexHull(xy).vertices]
    except QhullError:
        return None
    ring = np.vstack([ring, ring[:1]])
    return np.column_stack([ring, np.full(len(ring), _SHAPE_Z)]).astype(np.float32)


def _team_rows(path: Path):
    """team.csv of sportcap.analytics -> {frame: {team: {column: value}}} of the plotted columns."""
    import pandas as pd

    cols = ["frame", "team", *(c for c, _ in _TEAM_SERIES)]
    try:
        table = pd.read_csv(path, usecols=lambda c: c in cols)
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not a readable team.csv ({e})") from None
    missing = sorted(set(cols) - set(table.columns))
    if missing:
        raise InputError(f"{path}: not a team.csv of sportcap analytics (no column {', '.join(missing)})")
    out: dict[int, dict[str, dict[str, float]]] = {}
    for row in table.itertuples(index=False):
        out.setdefault(int(row.frame), {})[row.team] = {c: float(getattr(row, c)) for c, _ in _TEAM_SERIES}
    return out


def write_team_recording(result, out=None, progress: bool = False, venue: str | None = None) -> dict:
    """The team layer of a result folder after `sportcap analytics`: `analytics.rrd` in `out`
    (default the result folder), with session.rrd's application and recording id, so that
    `rerun session.rrd analytics.rrd` opens them as one recording, in session.rrd's layout (this
    file carries it too, for the pitch of `venue`, else the result's).

    From players.csv (required) and tracks.csv, per frame: each player's one label with team and
    jersey (`player_label`) in his team's colour on `tracks/labels` (the same frame's whole row
    again; of two rows at one time rerun shows the one logged later, which is this file's), and
    each
    team's outline (the convex hull of its players) as `teams/<team>/shape`; statically, the team
    colour of every player's skeleton and series, and `team`, `jersey`, `name` in the table. From
    team.csv when there: width, length and defensive line height per team under
    `analytics/team/<team>/`. Returns a summary: path, session, frames, players, teams.
    """
    from sportcap.formats.lineup import pitch_size, read_players_csv, read_session

    result = Path(result)
    session = result / "session.rrd"
    for need in (session, result / "players.csv", result / "tracks.csv"):
        if not need.is_file():
            hint = ("run `sportcap analytics` first" if need.name == "players.csv"
                    else "not a result folder of sportcap process")
            raise InputError(f"{need}: missing ({hint})")
    try:
        entry = rr.chunk.RrdReader(session).recordings()[0]
    except (OSError, ValueError, IndexError, RuntimeError) as e:
        raise InputError(f"{session}: not a readable rerun recording ({e})") from None
    players = read_players_csv(result / "players.csv")
    shapes = _team_rows(result / "team.csv") if (result / "team.csv").is_file() else {}
    path = Path(out or result) / TEAM_RECORDING
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(entry.application_id, recording_id=entry.recording_id, send_properties=False,
                             batcher_config=rr.ChunkBatcherConfig.NEVER())
    rec.set_log_time_enabled(False)
    styled: set[int] = set()
    n_frames = 0
    with atomic_path(path) as tmp:
        pipe = RrdPipe(tmp, path)  # as RerunWriter's: rerun's file sink hangs after a failed write
        try:
            # session.rrd's layout again: whichever file the viewer reads first sets the layout
            length, width = pitch_size(result, venue)
            rec.save(pipe.fifo, default_blueprint=default_blueprint((-length / 2, length / 2, -width / 2, width / 2)))
            total = len(read_session(result).frames) if progress else None  # for the bar's time left
            n_frames = _log_teams(rec, result, players, shapes, styled, progress, total)
            rec.flush()
            rec.disconnect()
            pipe.finish()
        except BaseException:
            rec.disconnect()
            pipe.abort()
            raise
    used = sorted({players.get(t, ("other",))[0] for t in styled})
    return {"path": str(path), "session": str(session), "frames": n_frames, "players": len(styled), "teams": used}


def _log_teams(rec, result: Path, players: dict, shapes: dict, styled: set[int], progress: bool,
               total: int | None) -> int:
    """The team layer's rows (`write_team_recording`); returns the frames logged."""
    from sportcap.formats.lineup import rows

    for team, rgb in TEAM_RGB.items():
        for column, what in _TEAM_SERIES:
            rec.log(f"analytics/team/{team}/{column}", rr.SeriesLines(names=f"{team} {what} (m)", colors=rgb),
                    static=True)
    n_frames, epoch = 0, False
    for frame, stamp, tids, xyz in _frames_of(rows(result / "tracks.csv"), progress, total):
        known = [players.get(t, ("other", None, "")) for t in tids]
        for tid, (team, jersey, name) in zip(tids, known):
            if tid not in styled:
                _style_team(rec, tid, team, jersey, name)
                styled.add(tid)
        if not n_frames:
            epoch = stamp >= EPOCH_FROM_NS  # the rule RerunWriter decided session.rrd's time by
        set_time(rec, frame, stamp, epoch)
        team_of = np.array([team for team, _, _ in known])
        colors = rgba32(np.array([TEAM_RGB[team] for team in team_of], np.uint8).reshape(-1, 3))
        # the whole row, as session.rrd logs it: the viewer draws a time's newest row, not a
        # merge of the two files' components
        heads = np.column_stack([xyz[:, :2], xyz[:, 2] + LABEL_LIFT_M])
        rec.log("tracks/labels", rr.Points3D.from_fields(
            positions=heads, labels=[player_label(t, *k) for t, k in zip(tids, known)], colors=colors))
        for team in ("home", "away"):
            ring = _hull(xyz[team_of == team, :2])
            rec.log(f"teams/{team}/shape", rr.Clear(recursive=False) if ring is None else
                    rr.LineStrips3D([ring], colors=TEAM_RGB[team], radii=rr.Radius.ui_points(2.0)))
        for team, values in shapes.get(frame, {}).items():
            for column, value in values.items():
                if np.isfinite(value):
                    rec.log(f"analytics/team/{team}/{column}", rr.Scalars(value))
        n_frames += 1
        if n_frames % FLUSH_EVERY_FRAMES == 0:
            rec.flush(timeout_sec=0)
    return n_frames


def _style_team(rec: rr.RecordingStream, tid: int, team: str, jersey: int | None, name: str) -> None:
    """A player's static team look: skeleton and series colour, series name, the table's columns."""
    color = TEAM_RGB[team]
    label = player_label(tid, team, jersey, name)
    rec.log(f"players/{tid}/skeleton", rr.Points3D.from_fields(colors=color), static=True)
    for series in SERIES:
        rec.log(f"analytics/{series}/{tid}", rr.SeriesLines(names=label, colors=color), static=True)
    rec.log(f"analytics/table/{tid}", rr.AnyValues(team=team, jersey=-1 if jersey is None else jersey, name=name),
            static=True)


def _frames_of(row_iter, progress: bool, total: int | None = None):
    """tracks.csv rows -> (frame, stamp_ns, track ids (list), (K, 3) x, y, top height) per frame."""
    from tqdm import tqdm

    bar = tqdm(total=total, unit="frame", desc="team layer", disable=not progress)
    current, stamp, tids, xyz = None, 0, [], []
    for frame, ts, tid, x, y, z, _, _ in row_iter:
        if frame != current:
            if current is not None:
                bar.update(1)
                yield current, stamp, tids, np.array(xyz, np.float64).reshape(-1, 3)
            current, stamp, tids, xyz = frame, ts, [], []
        tids.append(tid)
        xyz.append((x, y, z))
    if current is not None:
        bar.update(1)
        yield current, stamp, tids, np.array(xyz, np.float64).reshape(-1, 3)
    bar.close()
