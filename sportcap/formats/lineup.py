"""A result folder's tracks as the players of two teams: what the tracking-data exports write.

`read_session(result)` reads `tracks.csv` once, streaming (a 90-minute match is over a million
rows), for its frames, frame rate and track ids, and `players.csv` of sportcap.analytics when
there, for teams, jerseys and names; `frames(result)` streams the rows again, a frame at a time.

Who is a player (the rules `sportcap export` documents in docs/formats.md):

- with `players.csv`: a track of team home or away is a player of that team, one player per
  (team, jersey), so tracks the roster gave the same jersey are one player (the same person
  before and after a broken track). A track without a jersey gets its track id as jersey, or
  1000 + its track id where the track id is another track's jersey in that team. Tracks of team
  other (referees, and what the analytics could not place), tracks without a team and tracks
  missing from players.csv are team "other": TRACAB keeps them with its team code for unknown
  objects, which kloppy skips; EPTS, which has two teams only, leaves them out.
- without `players.csv`: every track is a player of the home team, its track id the jersey.

Two tracks of one player in the same frame (a roster mistake) keep the first one; the others'
rows are counted (`Session.dropped`) and reported.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sportcap.errors import InputError
from sportcap.export.tables import TRACKS_CSV_COLUMNS

TEAMS = ("home", "away", "other")
_NEEDED = ("frame", "timestamp_ns", "track_id", "x", "y", "z", "vx", "vy")
_NO_JERSEY_OFFSET = 1000


@dataclass(frozen=True)
class Player:
    """One exported player: team (home / away / other), jersey, name ("" unknown), key (an id
    safe in XML ids and regex group names: "<team>_<jersey>") and the tracks that are him."""

    team: str
    jersey: int
    name: str
    track_ids: tuple[int, ...]

    @property
    def key(self) -> str:
        return f"{self.team}_{self.jersey}"


@dataclass
class Session:
    """What the exports need of a result folder (`read_session`).

    frames: the frame indices that have tracks, ascending; frame_rate: whole frames per second
    (the median frame step's); players: in team order, then jersey; player_of: track id -> index
    into players; pitch: (length, width) m; single_team: no players.csv; dropped: rows left out
    because another track of the same player was in the frame (counted by `frames`).
    """

    path: Path
    frames: np.ndarray
    stamps_ns: np.ndarray
    frame_rate: int
    players: list[Player]
    player_of: dict[int, int]
    pitch: tuple[float, float]
    single_team: bool
    dropped: int = 0
    warnings: list[str] = field(default_factory=list)

    def team(self, name: str) -> list[int]:
        """Indices into players of team `name`."""
        return [i for i, p in enumerate(self.players) if p.team == name]


def rows(path: Path) -> Iterator[tuple[int, int, int, float, float, float, float, float]]:
    """tracks.csv rows as (frame, timestamp_ns, track_id, x, y, z, vx, vy), checked as they come."""
    with open(path, encoding="ascii", newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise InputError(f"{path}: empty, not even a header")
        missing = [c for c in _NEEDED if c not in header]
        if missing:
            raise InputError(f"{path}: not a sportcap tracks.csv (no column {', '.join(missing)}; "
                             f"expected {','.join(TRACKS_CSV_COLUMNS)})")
        at = [header.index(c) for c in _NEEDED]
        last = (-1, -1)
        for line, cells in enumerate(reader, start=2):
            try:
                frame, stamp, tid = (int(cells[i]) for i in at[:3])
                x, y, z, vx, vy = (float(cells[i]) for i in at[3:])
            except (ValueError, IndexError):
                raise InputError(f"{path}: line {line}: not a row of {len(header)} numbers") from None
            if not all(math.isfinite(v) for v in (x, y)):
                raise InputError(f"{path}: line {line}: track {tid} has a non-finite position")
            if frame < last[0] or (frame == last[0]) != (stamp == last[1]) or (frame > last[0] and stamp < last[1]):
                raise InputError(f"{path}: line {line}: frame {frame} at {stamp} ns does not follow "
                                 f"frame {last[0]} at {last[1]} ns")
            last = (frame, stamp)
            yield frame, stamp, tid, x, y, z, vx, vy


def read_players_csv(csv_path: Path) -> dict[int, tuple[str, int | None, str]]:
    """players.csv of sportcap.analytics -> {track id: (team, jersey or None, name or "")}; an
    empty team is "other"."""
    rows: dict[int, tuple[str, int | None, str]] = {}
    with open(csv_path, encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or not {"track_id", "team"} <= set(reader.fieldnames):
            raise InputError(f"{csv_path}: not a players.csv (needs the columns track_id and team)")
        for line, row in enumerate(reader, start=2):
            try:
                tid = int(row["track_id"])
                jersey = int(float(row["jersey"])) if (row.get("jersey") or "").strip() else None
            except ValueError:
                raise InputError(f"{csv_path}: line {line}: track_id and jersey must be whole numbers") from None
            team = (row["team"] or "").strip() or "other"
            if team not in TEAMS:
                raise InputError(f"{csv_path}: line {line}: team {team!r} is none of {', '.join(TEAMS)}")
            rows[tid] = (team, jersey, (row.get("name") or "").strip())
    return rows


def _lineup(path: Path, track_ids: list[int], first_frame: dict[int, int]) -> tuple[list[Player], bool, list[str]]:
    """(players, single_team, warnings) from players.csv, or every track a home player when the
    result has none (module docstring)."""
    csv_path = path / "players.csv"
    if not csv_path.is_file():
        return [Player("home", t, "", (t,)) for t in track_ids], True, []
    rows = read_players_csv(csv_path)
    warnings = []
    unknown = sorted(set(rows) - set(track_ids))
    if unknown:
        warnings.append(f"{csv_path}: {len(unknown)} tracks not in tracks.csv (ids {', '.join(map(str, unknown[:5]))}"
                        f"{'...' if len(unknown) > 5 else ''}); left out")
    absent = [t for t in track_ids if t not in rows]
    if absent:
        warnings.append(f"{csv_path}: no row for {len(absent)} tracks of tracks.csv; exported as team other")
    taken = {(team, j) for team, j, _ in rows.values() if j is not None}
    members: dict[tuple[str, int], list[int]] = {}
    names: dict[tuple[str, int], str] = {}
    for tid in track_ids:
        team, jersey, name = rows.get(tid, ("other", None, ""))
        if jersey is None:
            jersey = tid if (team, tid) not in taken else _NO_JERSEY_OFFSET + tid
        members.setdefault((team, jersey), []).append(tid)
        names[(team, jersey)] = names.get((team, jersey)) or name
    order = sorted(members, key=lambda k: (TEAMS.index(k[0]), k[1]))
    players = [Player(team, j, names[(team, j)], tuple(sorted(members[(team, j)], key=first_frame.get)))
               for team, j in order]
    return players, False, warnings


def pitch_size(path: Path, venue: str | None = None) -> tuple[float, float]:
    """(length, width) m of the venue named by `venue`, else by the result's summary.json, else
    football's."""
    from sportcap.venue import load_venue

    if venue is None and (path / "summary.json").is_file():
        try:
            venue = json.loads((path / "summary.json").read_text()).get("venue")
        except (OSError, ValueError):
            raise InputError(f"{path / 'summary.json'}: not readable JSON") from None
    v = load_venue(venue or "football")
    return float(v.field_length_m), float(v.field_width_m)


def read_session(result: str | Path, venue: str | None = None) -> Session:
    """A result folder's frames and players (module docstring); InputError naming the file for
    a missing or malformed tracks.csv or players.csv, and for a session without tracks."""
    path = Path(result)
    tracks = path / "tracks.csv"
    if not tracks.is_file():
        raise InputError(f"{path}: no tracks.csv (not a result folder of sportcap process)")
    frames, stamps, first = [], [], {}
    for frame, stamp, tid, *_ in rows(tracks):
        if not frames or frames[-1] != frame:
            frames.append(frame)
            stamps.append(stamp)
        first.setdefault(tid, frame)
    if not frames:
        raise InputError(f"{tracks}: no tracks in it (an empty session): nothing to export")
    frames, stamps = np.array(frames, np.int64), np.array(stamps, np.int64)
    steps = np.diff(stamps) / np.diff(frames) if len(frames) > 1 else np.array([1e8])
    rate = max(1, round(1e9 / float(np.median(steps))))
    players, single, warnings = _lineup(path, sorted(first), first)
    player_of = {t: i for i, p in enumerate(players) for t in p.track_ids}
    return Session(path, frames, stamps, rate, players, player_of, pitch_size(path, venue), single, 0, warnings)


def frames(session: Session, progress: bool = False
           ) -> Iterator[tuple[int, int, dict[int, tuple[float, float, float, int]]]]:
    """(frame, timestamp_ns, {player index: (x, y, speed, track id)}) per frame of tracks.csv,
    streamed (with a tqdm bar when `progress`); a second track of a player in a frame is counted
    in session.dropped."""
    from tqdm import tqdm

    current, stamp, seen = None, 0, {}
    bar = tqdm(total=len(session.frames), unit="frame", desc="exporting", disable=not progress)
    for frame, ts, tid, x, y, _, vx, vy in rows(session.path / "tracks.csv"):
        if frame != current:
            if current is not None:
                bar.update(1)
                yield current, stamp, seen
            current, stamp, seen = frame, ts, {}
        p = session.player_of.get(tid)
        if p is None:
            raise InputError(f"{session.path / 'tracks.csv'}: track {tid} was not there when the file was first read "
                             "(it changed during the export)")
        if p in seen:
            session.dropped += 1
            continue
        speed = math.hypot(vx, vy) if math.isfinite(vx) and math.isfinite(vy) else float("nan")
        seen[p] = (x, y, speed, tid)
    if current is not None:
        bar.update(1)
        yield current, stamp, seen
    bar.close()
