"""TRACAB tracking data: `tracab_raw.dat` (positions) with `tracab_metadata.json`, as kloppy reads them.

`write(session, out)` writes a result folder's tracks (sportcap.formats.lineup says who is which
player) in TRACAB's layout; `read(out)` loads them back with `kloppy.tracab.load`.

Raw data, one line per frame that has tracks:
`<frame>:<team>,<target>,<jersey>,<x>,<y>,<speed>;...;:<ball x>,<ball y>,<ball z>,<ball speed>,H,Alive;:`

- frame: the frame index of tracks.csv (TRACAB's frame counter; time = frame / frame rate);
- team: 1 home, 0 away, 4 other (an unknown object: readers such as kloppy skip it); target: the
  track id; jersey: the player's (lineup rules); x, y: whole centimetres, TRACAB's frame (origin
  at the centre spot, x along the length, y across: the venue frame's x, y times 100); speed:
  m/s to the centimetre (the tracker's velocity's norm);
- the ball: sportcap tracks none, and TRACAB has no empty ball, so every frame's ball is at the
  centre spot with speed 0, owned by H and Alive (every frame of the session counts as play:
  `only_alive=True` keeps them all).

Metadata (TRACAB's JSON metadata as kloppy's TracabJSONMetadataParser reads it): FrameRate (whole
frames per second), PitchLongSide / PitchShortSide (cm), Phase1StartFrame / Phase1EndFrame (the
session is one period; phases 2-4 are 0), HomeTeam and AwayTeam with TeamID, ShortName and
Players (PlayerID "<team>_<jersey>", FirstName "", LastName the roster's name or "track <ids>",
JerseyNo, StartFrameCount: the player's first frame).
"""

from __future__ import annotations

import json
from contextlib import ExitStack
from pathlib import Path

from sportcap.atomic import atomic_path
from sportcap.errors import InputError
from sportcap.formats.lineup import Player, Session, frames

RAW = "tracab_raw.dat"
META = "tracab_metadata.json"
TEAM_CODE = {"home": 1, "away": 0, "other": 4}
_BALL = "0,0,0,0.00,H,Alive;:"


def _team_json(session: Session, team: str, first: dict[int, int]) -> dict:
    return {
        "TeamID": team, "ShortName": team.capitalize(),
        "Players": [{"PlayerID": session.players[i].key, "FirstName": "",
                     "LastName": session.players[i].name or _track_name(session.players[i]),
                     "JerseyNo": session.players[i].jersey, "StartFrameCount": first[i]}
                    for i in session.team(team)],
    }


def _track_name(player: Player) -> str:
    return "track " + "+".join(map(str, player.track_ids))


def write(session: Session, out: str | Path, progress: bool = False) -> list[Path]:
    """Write RAW and META into folder `out` (each under a temporary name, both renamed at the end;
    a tqdm bar when `progress`); returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    first: dict[int, int] = {}
    with ExitStack() as stack:
        raw = stack.enter_context(atomic_path(out / RAW))
        meta = stack.enter_context(atomic_path(out / META))
        with open(raw, "w", encoding="ascii", newline="\n") as f:
            for frame, _, seen in frames(session, progress):
                cells = []
                for i, (x, y, speed, tid) in sorted(seen.items()):
                    p = session.players[i]
                    first.setdefault(i, frame)
                    cells.append(f"{TEAM_CODE[p.team]},{tid},{p.jersey},{round(x * 100)},{round(y * 100)},{speed:.2f};")
                f.write(f"{frame}:{''.join(cells)}:{_BALL}\n")
        length, width = session.pitch
        doc = {
            "GameID": session.path.resolve().name, "FrameRate": session.frame_rate,
            "PitchLongSide": round(length * 100), "PitchShortSide": round(width * 100),
            "Phase1StartFrame": int(session.frames[0]), "Phase1EndFrame": int(session.frames[-1]),
            **{f"Phase{k}{edge}Frame": 0 for k in (2, 3, 4) for edge in ("Start", "End")},
            "HomeTeam": _team_json(session, "home", first), "AwayTeam": _team_json(session, "away", first),
        }
        meta.write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return [out / RAW, out / META]


def read(folder: str | Path, coordinates: str = "tracab"):
    """The kloppy TrackingDataset of a folder `write` filled, in kloppy's `coordinates` (default
    TRACAB's own: centimetres from the centre spot)."""
    from kloppy import tracab

    folder = Path(folder)
    for name in (RAW, META):
        if not (folder / name).is_file():
            raise InputError(f"{folder / name}: missing (not a folder of `sportcap export --format tracab`)")
    try:
        return tracab.load(meta_data=str(folder / META), raw_data=str(folder / RAW), coordinates=coordinates)
    except (ValueError, KeyError, IndexError) as e:
        raise InputError(f"{folder}: kloppy cannot read the TRACAB files ({e})") from None
