"""Metrica's EPTS (FIFA's tracking exchange format): `epts_metadata.xml` with `epts_raw.txt`.

`write(session, out)` writes a result folder's tracks (sportcap.formats.lineup says who is which
player) as the EPTS pair Metrica Sports publishes; `read(out)` loads it back with
`kloppy.metrica.load_tracking_epts`.

The metadata declares everything the raw lines hold: one Device with a `position` sensor
(channels x and y, unit "normalized") and a `speed` sensor (channel s, metres per second), the
players of the home and the away team (EPTS has two teams: team "other" is left out) with a
PlayerChannel per player and channel, and one DataFormatSpecification over the session's frames:

`<frame>:<x>,<y>,<s>;<x>,<y>,<s>;...:<ball x>,<ball y>`

a group per player in the metadata's order, NaN where the player has no track in the frame;
the ball, which sportcap does not track, NaN. Coordinates as Metrica's EPTS defines them:
normalised by the FieldSize of the metadata (the pitch in whole metres), origin at the top-left
corner, x along the length, y down: x_n = 0.5 + x / length, y_n = 0.5 - y / width for the venue
frame's x, y, to 7 decimals. ProviderName "Metrica Sports" names that dialect: kloppy picks its
coordinate system (and so its pitch dimensions) by it; GlobalConfig's FileName and the device's
name say the data came from sportcap. The session is one period (`first_half_start` /
`first_half_end` in frames), kick-off direction unknown.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from contextlib import ExitStack
from pathlib import Path

from sportcap.atomic import atomic_path
from sportcap.errors import InputError
from sportcap.formats.lineup import Session, frames

RAW = "epts_raw.txt"
META = "epts_metadata.xml"
TEAMS = ("home", "away")
_CHANNELS = (("x", "position_x", "normalized"), ("y", "position_y", "normalized"))
_NAN = "NaN"


def _sub(parent: ET.Element, tag: str, text=None, **attrib) -> ET.Element:
    e = ET.SubElement(parent, tag, {k: str(v) for k, v in attrib.items()})
    if text is not None:
        e.text = str(text)
    return e


def _parameters(parent: ET.Element, tag: str, values: dict) -> None:
    params = _sub(parent, tag)
    for name, value in values.items():
        p = _sub(params, "ProviderParameter")
        _sub(p, "Name", name)
        _sub(p, "Value", value)


def metadata(session: Session, size: tuple[int, int], players: list[int]) -> ET.ElementTree:
    """The metadata XML of `players` (indices into session.players) on a pitch of `size`
    (length, width) whole metres."""
    root = ET.Element("main")
    meta = _sub(root, "Metadata")
    config = _sub(meta, "GlobalConfig")
    _sub(config, "FileName", f"{session.path.resolve().name} (sportcap)")
    _sub(config, "ProviderName", "Metrica Sports")
    _sub(config, "FrameRate", session.frame_rate)
    _parameters(config, "ProviderGlobalParameters",
                {"first_half_start": int(session.frames[0]), "first_half_end": int(session.frames[-1])})
    sess = _sub(_sub(meta, "Sessions"), "Session", id="1")
    field_size = _sub(sess, "FieldSize")
    _sub(field_size, "Width", size[0])
    _sub(field_size, "Height", size[1])
    teams = _sub(meta, "Teams")
    for team in TEAMS:
        t = _sub(teams, "Team", id=team)
        _sub(t, "Name", team.capitalize())
        _parameters(t, "ProviderTeamsParameters", {})
    players_e = _sub(meta, "Players")
    for i in players:
        p = session.players[i]
        pe = _sub(players_e, "Player", id=p.key, teamId=p.team)
        _sub(pe, "Name", p.name or "track " + "+".join(map(str, p.track_ids)))
        _sub(pe, "ShirtNumber", p.jersey)
        _parameters(pe, "ProviderPlayerParameters", {})
    device = _sub(_sub(meta, "Devices"), "Device", id="sportcap")
    _sub(device, "Name", "sportcap multi-LiDAR tracking")
    sensors = _sub(device, "Sensors")
    position = _sub(sensors, "Sensor", id="position")
    _sub(position, "Name", "Position")
    channels = _sub(position, "Channels")
    for cid, name, unit in _CHANNELS:
        c = _sub(channels, "Channel", id=cid)
        _sub(c, "Name", name)
        _sub(c, "Unit", unit)
    speed = _sub(sensors, "Sensor", id="speed")
    _sub(speed, "Name", "Speed")
    c = _sub(_sub(speed, "Channels"), "Channel", id="s")
    _sub(c, "Name", "speed")
    _sub(c, "Unit", "meters per second")
    player_channels = _sub(meta, "PlayerChannels")
    for i in players:
        key = session.players[i].key
        for cid in ("x", "y", "s"):
            _sub(player_channels, "PlayerChannel", id=f"{key}_{cid}", playerId=key, channelId=cid)
    spec = _sub(_sub(root, "DataFormatSpecifications"), "DataFormatSpecification",
                startFrame=int(session.frames[0]), endFrame=int(session.frames[-1]), separator=":")
    _sub(spec, "StringRegister", name="frameCount")
    groups = _sub(spec, "SplitRegister", separator=";")
    for i in players:
        g = _sub(groups, "SplitRegister", separator=",")
        for cid in ("x", "y", "s"):
            _sub(g, "PlayerChannelRef", playerChannelId=f"{session.players[i].key}_{cid}")
    ball = _sub(spec, "SplitRegister", separator=",")
    for cid in ("x", "y"):
        _sub(ball, "BallChannelRef", channelId=cid)
    ET.indent(root)
    return ET.ElementTree(root)


def write(session: Session, out: str | Path, progress: bool = False) -> list[Path]:
    """Write RAW and META into folder `out` (each under a temporary name, both renamed at the end;
    a tqdm bar when `progress`); returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    players = [i for team in TEAMS for i in session.team(team)]
    size = tuple(max(1, round(v)) for v in session.pitch)
    empty = f"{_NAN},{_NAN},{_NAN}"
    with ExitStack() as stack:
        raw = stack.enter_context(atomic_path(out / RAW))
        meta = stack.enter_context(atomic_path(out / META))
        metadata(session, size, players).write(meta, encoding="utf-8", xml_declaration=True)
        with open(raw, "w", encoding="ascii", newline="\n") as f:
            for frame, _, seen in frames(session, progress):
                groups = []
                for i in players:
                    if i not in seen:
                        groups.append(empty)
                        continue
                    x, y, speed, _ = seen[i]
                    s = f"{speed:.2f}" if math.isfinite(speed) else _NAN
                    groups.append(f"{0.5 + x / size[0]:.7f},{0.5 - y / size[1]:.7f},{s}")
                f.write(f"{frame}:{';'.join(groups)}:{_NAN},{_NAN}\n")
    return [out / RAW, out / META]


def read(folder: str | Path, coordinates: str | None = None):
    """The kloppy TrackingDataset of a folder `write` filled, in kloppy's `coordinates` (default
    kloppy's own: normalised, origin top-left)."""
    from kloppy import metrica

    folder = Path(folder)
    for name in (RAW, META):
        if not (folder / name).is_file():
            raise InputError(f"{folder / name}: missing (not a folder of `sportcap export --format metrica-epts`)")
    try:
        return metrica.load_tracking_epts(meta_data=str(folder / META), raw_data=str(folder / RAW),
                                          coordinates=coordinates)
    except (ValueError, KeyError, IndexError, AttributeError) as e:
        raise InputError(f"{folder}: kloppy cannot read the EPTS files ({e})") from None
