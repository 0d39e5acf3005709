"""`sportcap export --format tracab | metrica-epts`: the files load in kloppy itself with every
player's positions within 1 cm of tracks.csv, the same frame count and player count; the lineup
rules (teams, jerseys, a player's several tracks, team other); bad input is a one-line error
that writes nothing."""

import dataclasses
import json
import warnings

import numpy as np
import pytest

kloppy = pytest.importorskip("kloppy")
from test_export import synthetic

from sportcap.cli import main
from sportcap.errors import InputError
from sportcap.export import TracksCsvWriter, read_tracks_csv
from sportcap.formats import lineup, metrica_epts, tracab

N_FRAMES = 24
CENTRE = np.array([52.5, 34.0, 0.0])  # synthetic() places players on a corner-origin pitch


def _result(tmp_path, players_csv: str | None = None, frames=None):
    """A result folder: tracks.csv of tracks 1-6 for frames 0-11 and 7-12 for 12-23 (venue frame),
    summary.json naming the venue, players.csv when given."""
    folder = tmp_path / "result"
    folder.mkdir()
    frames = frames or [dataclasses.replace(r, position=r.position - CENTRE)
                        for r in synthetic(N_FRAMES, n_tracks=6, n_points=20, skeleton_every=0, id_period=12)]
    with TracksCsvWriter(folder / "tracks.csv") as w:
        for r in frames:
            w.write(r)
    (folder / "summary.json").write_text(json.dumps({"venue": "football"}))
    if players_csv is not None:
        (folder / "players.csv").write_text(players_csv)
    return folder


def _load(fmt: str, out):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # kloppy's note that EPTS without kick-off direction has no orientation
        return (tracab.read(out) if fmt == "tracab" else metrica_epts.read(out, coordinates="tracab"))


def _check(dataset, folder, track_of: dict[str, list[int]]):
    """Every kloppy player's position in every frame against tracks.csv (1 cm), player by track."""
    t = read_tracks_csv(folder / "tracks.csv")
    rows = {(int(f), int(i)): (x, y) for f, i, x, y in zip(t["frame"], t["track_id"], t["x"], t["y"])}
    frames = sorted(set(t["frame"].tolist()))
    assert [r.frame_id for r in dataset.records] == frames
    players = {p.player_id: p for team in dataset.metadata.teams for p in team.players}
    assert set(players) == set(track_of)
    checked = 0
    for record in dataset.records:
        for pid, p in players.items():
            data = record.players_data.get(p)
            expected = [rows[(record.frame_id, tid)] for tid in track_of[pid] if (record.frame_id, tid) in rows]
            if not expected:
                assert data is None or data.coordinates is None or np.isnan(data.coordinates.x), (record.frame_id, pid)
                continue
            (x, y), = expected
            assert abs(data.coordinates.x - x * 100) <= 1.0, (record.frame_id, pid)
            assert abs(data.coordinates.y - y * 100) <= 1.0, (record.frame_id, pid)
            checked += 1
    return checked


@pytest.mark.parametrize("fmt", ["tracab", "metrica-epts"])
def test_one_team_round_trip(tmp_path, fmt, capsys):
    folder = _result(tmp_path)
    out = tmp_path / "out"
    assert main(["export", str(folder), "--format", fmt, "--out", str(out), "--quiet"]) == 0
    said = capsys.readouterr().out
    assert f"exported {N_FRAMES} frames at 10 Hz, 12 players (home 12; no players.csv" in said
    ds = _load(fmt, out)
    assert len(ds.records) == N_FRAMES and [len(team.players) for team in ds.metadata.teams] == [12, 0]
    assert ds.metadata.frame_rate == 10
    assert _check(ds, folder, {f"home_{t}": [t] for t in range(1, 13)}) == N_FRAMES * 6
    assert ds.metadata.pitch_dimensions.pitch_length == 105 and ds.metadata.pitch_dimensions.pitch_width == 68


PLAYERS = """track_id,team,jersey,name
1,home,7,Ada
2,home,8,
3,home,,
4,away,5,
5,away,,
6,other,,
7,home,7,Ada
8,home,,
9,away,9,
10,,,
"""
# 1 and 7: one player (home 7, before and after a broken track); 3: no jersey, its id 3; 8: no
# jersey, but 8 is track 2's: 1008; 5: away, its id 5 is track 4's jersey there: 1005; 6, 10 and
# 11-12 (no row): team other, in TRACAB with the unknown code, in neither team of kloppy.
TRACKS_OF = {"home_7": [1, 7], "home_8": [2], "home_3": [3], "home_1008": [8], "away_5": [4], "away_1005": [5],
             "away_9": [9]}


@pytest.mark.parametrize("fmt", ["tracab", "metrica-epts"])
def test_teams_round_trip(tmp_path, fmt, capsys):
    folder = _result(tmp_path, PLAYERS)
    out = tmp_path / "out"
    assert main(["export", str(folder), "--format", fmt, "--out", str(out), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "11 players (home 4, away 3, other 4)" in captured.out
    assert "no row for 2 tracks" in captured.err  # 11 and 12
    ds = _load(fmt, out)
    home, away = ds.metadata.teams
    assert [p.jersey_no for p in home.players] == [3, 7, 8, 1008]
    assert [p.jersey_no for p in away.players] == [5, 9, 1005]
    assert next(p for p in home.players if p.jersey_no == 7).name.endswith("Ada")
    assert _check(ds, folder, TRACKS_OF) == 12 * 5 + 12 * 3  # frames 0-11: 1-5; 12-23: 7, 8, 9
    assert len(ds.records) == N_FRAMES


def test_tracab_layout(tmp_path):
    folder = _result(tmp_path, PLAYERS)
    session = lineup.read_session(folder)
    tracab.write(session, tmp_path / "out")
    lines = (tmp_path / "out" / tracab.RAW).read_text().splitlines()
    assert len(lines) == N_FRAMES and lines[0].startswith("0:") and lines[0].endswith(":0,0,0,0.00,H,Alive;:")
    cells = [c.split(",") for c in lines[0].split(":")[1].split(";") if c]
    # players in team and jersey order: home 3, 7, 8, away 5, 1005, other 6
    assert [int(c[0]) for c in cells] == [1, 1, 1, 0, 0, 4] and [int(c[1]) for c in cells] == [3, 1, 2, 4, 5, 6]
    assert [int(c[2]) for c in cells] == [3, 7, 8, 5, 1005, 6]
    t = read_tracks_csv(folder / "tracks.csv")
    one = cells[1]  # track 1, tracks.csv's first row
    assert int(one[3]) == round(t["x"][0] * 100) and int(one[4]) == round(t["y"][0] * 100)
    assert float(one[5]) == pytest.approx(np.hypot(t["vx"][0], t["vy"][0]), abs=0.005)
    meta = json.loads((tmp_path / "out" / tracab.META).read_text())
    assert (meta["FrameRate"], meta["PitchLongSide"], meta["PitchShortSide"]) == (10, 10500, 6800)
    assert (meta["Phase1StartFrame"], meta["Phase1EndFrame"], meta["Phase2StartFrame"]) == (0, N_FRAMES - 1, 0)
    starts = {p["JerseyNo"]: p["StartFrameCount"] for p in meta["HomeTeam"]["Players"]}
    assert starts == {3: 0, 7: 0, 8: 0, 1008: 12}


def test_two_tracks_of_one_player_in_a_frame(tmp_path, capsys):
    folder = _result(tmp_path, "track_id,team,jersey\n1,home,4\n2,home,4\n")  # a roster mistake: both are home 4
    assert main(["export", str(folder), "--format", "tracab", "--out", str(tmp_path / "out"), "--quiet"]) == 0
    assert "12 rows left out" in capsys.readouterr().err  # track 2's frames 0-11
    ds = _load("tracab", tmp_path / "out")
    assert _check(ds, folder, {"home_4": [1]}) == 12


@pytest.mark.parametrize("fault, message", [
    ("no tracks", "no tracks.csv"),
    ("header only", "empty session"),
    ("NaN", "non-finite position"),
    ("bad team", "team 'referee' is none of"),
    ("bad header", "no column vx, vy"),
])
def test_bad_input_writes_nothing(tmp_path, capsys, fault, message):
    folder = _result(tmp_path, PLAYERS)
    tracks = folder / "tracks.csv"
    if fault == "no tracks":
        tracks.unlink()
    elif fault == "header only":
        tracks.write_text(tracks.read_text().splitlines()[0] + "\n")
    elif fault == "NaN":
        lines = tracks.read_text().splitlines()
        cells = lines[40].split(",")
        cells[3] = "nan"
        lines[40] = ",".join(cells)
        tracks.write_text("\n".join(lines) + "\n")
    elif fault == "bad team":
        (folder / "players.csv").write_text(PLAYERS.replace("4,away,5,", "4,referee,5,"))
    else:
        tracks.write_text(tracks.read_text().replace("vx,vy", "speed_x,speed_y", 1))
    out = tmp_path / "out"
    for fmt in ("tracab", "metrica-epts"):
        assert main(["export", str(folder), "--format", fmt, "--out", str(out), "--quiet"]) == 1
        err = capsys.readouterr().err.strip()
        assert err.startswith("sportcap: ") and message in err and len(err.splitlines()) == 1, err
    assert not out.exists() or list(out.iterdir()) == []


def test_failure_midway_leaves_nothing(tmp_path):
    # a bad row after the first pass has read the file: the half-written pair must not appear
    folder = _result(tmp_path)
    session = lineup.read_session(folder)
    text = (folder / "tracks.csv").read_text().splitlines()
    text[-1] = text[-1].replace(text[-1].split(",")[3], "inf", 1)
    (folder / "tracks.csv").write_text("\n".join(text) + "\n")
    for module in (tracab, metrica_epts):
        with pytest.raises(InputError, match="non-finite"):
            module.write(session, tmp_path / "out")
    assert list((tmp_path / "out").iterdir()) == []
