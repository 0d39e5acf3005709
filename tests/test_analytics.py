"""sportcap.analytics and `sportcap eval --physical` on small generated data: metrics against
values worked by hand, teams, roster, the written tables and report, bad inputs."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from sportcap.analytics import run
from sportcap.analytics.body import body_metrics, jump_metrics, lean_deg, step_metrics
from sportcap.analytics.config import (
    AnalyticsConfig,
    BodyConfig,
    KinematicsConfig,
    PhysicalConfig,
    ReportConfig,
    TeamsConfig,
)
from sportcap.analytics.kinematics import Motion, TrackTable, kinematics
from sportcap.analytics.physical import efforts, metabolic_power, physical_metrics
from sportcap.analytics.shape import hull_area, line_depths
from sportcap.analytics.teams import read_roster
from sportcap.cli import main as cli_main
from sportcap.errors import ConfigError, InputError
from sportcap.evaluate.cli import main_eval
from sportcap.evaluate.physical import evaluate_physical, write_physical_report
from sportcap.export.tables import TRACKS_CSV_COLUMNS

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
DT = 0.1
G = 9.80665


# ---- helpers -------------------------------------------------------------------------------


def interval_motion(interval_speed=None, accel=None, dt=DT) -> Motion:
    """One track whose intervals carry the given speeds (m/s) or accelerations (m/s^2)."""
    n = len(interval_speed if interval_speed is not None else accel) + 1
    zeros = np.zeros(n - 1)
    return Motion(
        ids=np.array([1]),
        start=np.array([0, n]),
        t=np.arange(n) * dt,
        xy=np.zeros((n, 2)),
        velocity=np.zeros((n, 2)),
        speed=np.zeros(n),
        segment=np.zeros(n, np.int64),
        dt=dt,
        valid=np.ones(n - 1, bool),
        interval_dt=np.full(n - 1, dt),
        interval_speed=zeros if interval_speed is None else np.asarray(interval_speed, float),
        accel=zeros if accel is None else np.asarray(accel, float),
        speed_spikes=np.zeros(1, np.int64),
        accel_spikes=np.zeros(1, np.int64),
    )


def standing_body(pelvis_xy: np.ndarray, z: float = 0.95) -> np.ndarray:
    """(T, 24, 3) joints of an upright body facing +x at each (T, 2) pelvis position."""
    T = len(pelvis_xy)
    j = np.zeros((T, 24, 3))
    j[:, :, :2] = pelvis_xy[:, None]
    j[:, 0, 2] = z
    j[:, 1, 1] += 0.1  # left hip at +y (facing +x)
    j[:, 2, 1] -= 0.1
    j[:, 1:3, 2] = z - 0.05
    j[:, 7:9, 2] = 0.1  # ankles
    j[:, 10:12, 2] = 0.05  # feet
    j[:, 12, 2] = z + 0.5  # neck
    return j


def write_result(
    folder: Path,
    frames: np.ndarray,
    ids: np.ndarray,
    xy: np.ndarray,
    joints: dict | None = None,
    stamps_ns: np.ndarray | None = None,
    venue: str = "football",
) -> Path:
    """A minimal result folder: tracks.csv rows (frame, id, xy), summary.json, and bodies.npz
    from {track id: (T, 24, 3)} joints on all frames."""
    folder.mkdir(parents=True, exist_ok=True)
    T = int(frames.max()) + 1
    stamps = np.arange(T, dtype=np.int64) * 100_000_000 if stamps_ns is None else stamps_ns
    order = np.lexsort((ids, frames))
    frames, ids, xy = frames[order], ids[order], xy[order]
    df = pd.DataFrame(
        {
            "frame": frames,
            "timestamp_ns": stamps[frames],
            "track_id": ids,
            "x": xy[:, 0],
            "y": xy[:, 1],
            "z": 1.8,
            "vx": 0.0,
            "vy": 0.0,
            "length": 0.5,
            "width": 0.4,
            "height": 1.8,
            "n_points": 50,
            "confidence": 1.0,
        }
    )
    df[list(TRACKS_CSV_COLUMNS)].to_csv(folder / "tracks.csv", index=False)
    (folder / "summary.json").write_text(
        json.dumps({"venue": venue, "first_stamp_ns": int(stamps[0]), "log": "synthetic"})
    )
    if joints is not None:
        tids = np.array(sorted(joints), np.int64)
        np.savez(
            folder / "bodies.npz",
            track_ids=tids,
            timestamps_ns=stamps,
            joints=np.stack([joints[t] for t in tids]).astype(np.float32),
        )
    return folder


def kickoff_session(rng, T: int = 300, swap_at: int | None = None):
    """22 players standing 2 s in their halves (team 0 in x < 0), then moving about; two
    officials beyond the touchlines; player 5's track breaks at frame 150 and goes on as id 105
    at frame 158; player 16's ends at frame 60 and he reappears as id 300 at frame 200, too late
    and too far to continue it (his team is a player short then). With swap_at, the teams stand in the other halves from that frame for 2 s
    and a player first seen there (id 200) joins team 1. Returns rows and the true team per id."""
    frames, ids, xy, team = [], [], [], {}
    t = np.arange(T) * DT
    for p in range(24):
        side = -1 if p < 11 else 1
        home = (
            np.array([side * (5 + 4 * (p % 11)), -25 + 5 * (p % 11)])
            if p < 22
            else np.array([0.0, 35.5 * (1 if p == 22 else -1)])
        )
        moving = np.clip(t - 2.0, 0, None)
        phase = rng.uniform(0, 2 * np.pi, 2)
        path = home + np.stack(
            [3 * np.sin(0.3 * moving + phase[0]) * moving / 3, 2 * np.sin(0.4 * moving + phase[1])], 1
        )
        if p >= 22:
            path[:, 1] = home[1]
        if swap_at is not None:
            after = t >= swap_at * DT
            path[after] = np.array([-home[0], home[1]]) if p < 22 else path[after]
        tid = p + 1
        for f in range(T):
            if (p == 5 and 150 <= f < 158) or (p == 15 and 60 <= f < 200):
                continue
            tid_f = 105 if (p == 5 and f >= 158) else (300 if (p == 15 and f >= 200) else tid)
            frames.append(f)
            ids.append(tid_f)
            xy.append(path[f])
        team[tid] = 0 if p < 11 else (1 if p < 22 else 2)
    team[105], team[300] = team[6], team[16]
    if swap_at is not None:
        for f in range(swap_at, T):
            frames.append(f)
            ids.append(200)
            xy.append(np.array([-30.0, 20.0]))  # the left half, where team 1 now stands
        team[200] = 1
    return np.array(frames), np.array(ids), np.array(xy), team


# ---- physical metrics ----------------------------------------------------------------------


def test_metabolic_power_against_worked_values():
    # running, v = 4 m/s, a = 0: ES = 0.0037 * 16 / g = 0.0060367, EM = 1.0000182,
    # C = 39.5 ES + 3.6 exp(-4 ES) = 3.75253 J/(kg m), P = EM C v = 15.0105 W/kg
    # running, v = 5, a = 2: ES = 0.213376, P = 50.9295; v = 3, a = -2: ES = -0.200548, P = 5.92993
    # walking, v = 1.5, a = 0: ES = 0.000849 (transition at 2.2685 m/s), 0.99151 x 2.344375 (ES 0
    # row) + 0.00849 x 5.44625 (ES 0.1 row) = 2.37071, P = 3.55606
    p = metabolic_power(np.array([4.0, 5.0, 3.0, 1.5]), np.array([0.0, 2.0, -2.0, 0.0]))
    assert p == pytest.approx([15.0105, 50.9295, 5.92993, 3.55606], rel=1e-4)


def test_runners_at_known_speeds_cover_known_distances_in_their_bands():
    # five players, 10 s each in a straight line at one speed of each band (km/h 5.4, 10.8, 18, 23.4, 28.8)
    speeds = np.array([1.5, 3.0, 5.0, 6.5, 8.0])
    t = np.arange(101) * DT
    ids = np.repeat(np.arange(1, 6), len(t))
    xy = np.concatenate([np.stack([s * t, np.full_like(t, 3.0 * k)], 1) for k, s in enumerate(speeds)])
    m = kinematics(TrackTable.from_rows(ids, np.tile(t, 5), xy), KinematicsConfig())
    out = physical_metrics(m, PhysicalConfig())
    assert out["time_on_s"] == pytest.approx(np.full(5, 10.0))
    assert out["distance_m"] == pytest.approx(10 * speeds)
    assert out["top_speed_mps"] == pytest.approx(speeds)
    bands = np.stack([out[f"band{b}_m"] for b in range(1, 6)], 1)
    assert bands == pytest.approx(np.diag(10 * speeds))
    assert out["distance_per_min_m"] == pytest.approx(60 * speeds)
    assert out["sprints"].tolist() == [0, 0, 0, 0, 1]  # 28.8 km/h held 10 s
    assert out["accelerations"].sum() == out["decelerations"].sum() == 0
    assert out["metabolic_power_wkg"] == pytest.approx(metabolic_power(speeds, np.zeros(5)), rel=1e-6)


def test_a_sprint_counts_when_held_one_second_not_nine_tenths():
    fast, slow = 7.2, 5.0  # 25.9 and 18 km/h
    held = lambda n: [slow] * 5 + [fast] * n + [slow] * 5
    cfg = PhysicalConfig()
    assert efforts(
        np.array(held(10)) >= cfg.sprint_kmh / 3.6, interval_motion(held(10)), cfg.sprint_min_s
    ).tolist() == [1]
    assert efforts(np.array(held(9)) >= cfg.sprint_kmh / 3.6, interval_motion(held(9)), cfg.sprint_min_s).tolist() == [
        0
    ]
    # two 1.2 s sprints with one slow interval between them are two sprints
    two = [fast] * 12 + [slow] + [fast] * 12
    assert physical_metrics(interval_motion(two), cfg)["sprints"].tolist() == [2]


def test_an_acceleration_of_three_for_half_a_second_counts_and_less_does_not():
    cfg = PhysicalConfig()
    for n, want in ((5, 1), (4, 0)):
        a = [0.0] * 5 + [3.0] * n + [0.0] * 5 + [-3.0] * n
        out = physical_metrics(interval_motion(accel=a), cfg)
        assert (out["accelerations"].tolist(), out["decelerations"].tolist()) == ([want], [want])
    # end to end: from 2 m/s at 3.2 m/s^2 for 1.5 s, then steady (positions of the exact motion)
    t = np.arange(101) * DT
    v = np.where(t < 3, 2.0, np.where(t < 4.5, 2.0 + 3.2 * (t - 3), 6.8))
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * DT)])
    m = kinematics(TrackTable.from_rows(np.ones(101), t, np.stack([x, np.zeros(101)], 1)), KinematicsConfig())
    out = physical_metrics(m, cfg)
    assert out["accelerations"].tolist() == [1] and out["decelerations"].tolist() == [0]
    assert out["top_speed_mps"][0] == pytest.approx(6.8, abs=0.02)


def test_spikes_are_capped_and_counted_and_long_gaps_not_bridged():
    t = np.arange(60) * DT
    x = 2.0 * t
    x[30:] += 3.0  # a 3 m jump in one frame: 30 m/s
    m = kinematics(TrackTable.from_rows(np.ones(60), t, np.stack([x, 0 * x], 1)), KinematicsConfig(filter="raw"))
    assert m.speed.max() == pytest.approx(10.0) and m.speed_spikes[0] == 2 and m.accel_spikes[0] >= 1
    # a track seen 0-2 s and 5-7 s: two segments, 4 s on the pitch, no distance across the gap
    t = np.concatenate([np.arange(21), np.arange(50, 71)]) * DT
    xy = np.stack([3.0 * t, np.zeros_like(t)], 1)
    out = physical_metrics(
        kinematics(TrackTable.from_rows(np.ones(len(t)), t, xy), KinematicsConfig()), PhysicalConfig()
    )
    assert out["time_on_s"][0] == pytest.approx(4.0) and out["distance_m"][0] == pytest.approx(12.0)


# ---- body metrics --------------------------------------------------------------------------


def test_steps_of_a_known_cadence_and_stride():
    # ankles swap along the forward axis (+x) at 1.5 strides a second (180 steps a minute) while
    # the pelvis moves at 1.5 m/s: a 1.0 m stride
    t = np.arange(101) * DT
    j = standing_body(np.stack([1.5 * t, np.zeros_like(t)], 1))
    sep = 0.4 * np.sin(2 * np.pi * 1.5 * t + np.pi / 4)
    j[:, 7, 0] += sep / 2
    j[:, 8, 0] -= sep / 2
    steps, cadence, stride = step_metrics(j, t, BodyConfig(), max_gap_s=1.0)
    assert steps == 30  # the 30 sign changes of sep in 10 s
    assert cadence == pytest.approx(180, rel=0.01) and stride == pytest.approx(1.0, rel=0.01)
    j[:, 7:9, 0] = j[:, :1, 0]  # feet together: no step
    assert step_metrics(j, t, BodyConfig(), 1.0)[0] == 0


def test_a_jump_of_known_height():
    h = 0.5
    t = np.arange(60) * DT
    v0 = np.sqrt(2 * G * h)
    tau = t - 2.03  # take-off between frames; the peak at 2.349 s falls between frames too
    lift = np.where((tau > 0) & (tau < 2 * v0 / G), v0 * tau - G / 2 * tau**2, 0.0)
    j = standing_body(np.zeros((60, 2)))
    j[..., 2] += lift[:, None]
    n, height = jump_metrics(j, t, BodyConfig())
    assert n == 1 and height == pytest.approx(h, abs=1e-6)
    j = standing_body(np.zeros((60, 2)))
    j[..., 2] += lift[:, None] * 0.2  # a 0.1 m hop: the feet never clear 0.15 m
    assert jump_metrics(j, t, BodyConfig())[0] == 0


def test_body_lean_in_sprints():
    j = standing_body(np.zeros((20, 2)))
    lean = np.radians(12.0)
    j[:, 12] = j[:, 0] + 0.5 * np.array(
        [np.cos(np.pi / 3) * np.sin(lean), np.sin(np.pi / 3) * np.sin(lean), np.cos(lean)]
    )
    v = np.tile(8.0 * np.array([np.cos(np.pi / 3), np.sin(np.pi / 3)]), (20, 1))  # 28.8 km/h along the lean
    assert lean_deg(j, v, 25 / 3.6) == pytest.approx(12.0)
    assert np.isnan(lean_deg(j, v * 0.5, 25 / 3.6))
    out = body_metrics(j[None], np.arange(20) * DT, v[None], BodyConfig(), 1.0)
    assert out["lean_deg"][0] == pytest.approx(12.0) and out["steps"][0] == 0


# ---- team shape ----------------------------------------------------------------------------


def test_hull_area_matches_scipy_convexhull():
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(300, 11, 2)) * 10
    pts[rng.random((300, 11)) < 0.3] = np.nan
    pts[0, :4] = [[0, 0], [1, 1], [2, 2], [3, 3]]  # collinear
    pts[0, 4:] = np.nan
    want = [
        ConvexHull(p[np.isfinite(p).all(1)]).volume if np.isfinite(p).all(1).sum() >= 3 and i else 0.0
        for i, p in enumerate(pts)
    ]
    assert hull_area(pts) == pytest.approx(want, abs=1e-9)
    assert np.isnan(hull_area(np.full((1, 3, 2), np.nan))[0])


def test_line_depths_split_by_the_formation():
    depth = np.array([[5.0, 6, 7, 8, 20, 21, 22, 23, 40, 42, np.nan]])
    assert line_depths(depth, np.array([0.4, 0.4, 0.2]))[0] == pytest.approx([6.5, 21.5, 41.0])


# ---- teams, roster, outputs ---------------------------------------------------------------


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    rng = np.random.default_rng(11)
    frames, ids, xy, team = kickoff_session(rng)
    joints = {tid: standing_body(np.zeros((300, 2))) for tid in (1, 2)}
    folder = write_result(tmp_path_factory.mktemp("a") / "res", frames, ids, xy, joints)
    roster = folder.parent / "roster.yaml"
    roster.write_text(
        "players:\n  - {track: 6, at: 3.0, team: home, jersey: 7, name: Ada}\n  - {track: 999, name: Nobody}\n"
    )
    summary = run(folder, None, roster=roster)
    return folder, summary, team


def test_teams_from_the_kickoff_halves_and_continuity(session):
    folder, summary, team = session
    players = pd.read_csv(folder / "players.csv")
    got = dict(zip(players["track_id"], players["team"]))
    want = {tid: ("home", "away", "other")[k] for tid, k in team.items()}
    assert got == want
    source = dict(zip(players["track_id"], players["team_source"]))
    assert source[105] == "roster" and source[300] == "count"  # 105 named through its chain
    assert summary["kickoffs_s"] and summary["kickoffs_s"][0] < 2.5


def test_roster_names_follow_the_tracks_and_unknown_tracks_are_warned(session):
    folder, summary, _ = session
    players = pd.read_csv(folder / "players.csv").set_index("track_id")
    assert players.loc[6, "name"] == players.loc[105, "name"] == "Ada"
    assert players.loc[105, "jersey"] == 7 and pd.isna(players.loc[1, "jersey"])
    warned = [w for w in summary["warnings"] if "roster" in w]
    assert len(warned) == 1 and "999" in warned[0] and "1 entries" in warned[0]


def test_players_and_team_tables_read_back(session):
    folder, _, _ = session
    players = pd.read_csv(folder / "players.csv")
    want = [
        "track_id",
        "team",
        "team_source",
        "jersey",
        "name",
        "first_s",
        "last_s",
        "time_on_s",
        "distance_m",
        "band1_m",
        "band2_m",
        "band3_m",
        "band4_m",
        "band5_m",
        "top_speed_mps",
        "sprints",
        "accelerations",
        "decelerations",
        "distance_per_min_m",
        "metabolic_power_wkg",
        "energy_kjkg",
        "equivalent_distance_m",
        "high_power_distance_m",
        "speed_spikes",
        "accel_spikes",
        "steps",
        "cadence_spm",
        "stride_m",
        "jumps",
        "jump_height_m",
        "lean_deg",
    ]
    assert list(players.columns) == want
    assert len(players) == 26 and (players["time_on_s"] > 0).all()
    assert players[[f"band{b}_m" for b in range(1, 6)]].sum(axis=1).to_numpy() == pytest.approx(
        players["distance_m"], abs=1e-3
    )
    assert players.set_index("track_id").loc[[1, 2], "steps"].tolist() == [0, 0]
    team = pd.read_csv(folder / "team.csv")
    assert set(team["team"]) == {"home", "away"} and team["frame"].max() == 299
    first = team[(team["frame"] == 0)].set_index("team")
    assert first.loc["home", "players"] == 10 and first.loc["home", "centroid_x"] < 0 < first.loc["away", "centroid_x"]
    assert (team["hull_area_m2"] > 0).all() and (team["width_m"] > 0).all()


def test_report_is_one_self_contained_page_under_5_mb(session):
    folder, _, _ = session
    page = (folder / "report.html").read_text()
    assert (folder / "report.html").stat().st_size < 5 << 20
    assert (
        page.count("data:image/png;base64,") >= 5
        and "<script" not in page
        and "http" not in page.replace("http-equiv", "")
    )
    assert "Heatmaps" in page and "Team shape" in page and "Ada" in page


def test_teams_swap_ends_after_a_second_kickoff(tmp_path):
    frames, ids, xy, _ = kickoff_session(np.random.default_rng(5), T=400, swap_at=250)
    folder = write_result(tmp_path / "res", frames, ids, xy)
    from sportcap.analytics.pipeline import compute

    a = compute(folder)
    got = dict(zip(a.players["track_id"], a.players["team"]))
    assert got[200] == "away" and got[1] == "home" and got[12] == "away"
    assert len(a.info["kickoffs_s"]) == 2


def test_session_is_deterministic(session, tmp_path):
    folder, _, _ = session
    cfg = AnalyticsConfig(report=ReportConfig(max_players=4))
    copies = [tmp_path / "a" / "res", tmp_path / "b" / "res"]
    for c in copies:
        shutil.copytree(folder, c)
        (c / "report.html").unlink()
        run(c, cfg, roster=folder.parent / "roster.yaml")
    for name in ("players.csv", "team.csv"):
        assert (copies[0] / name).read_bytes() == (copies[1] / name).read_bytes() == (folder / name).read_bytes()
    pages = [(c / "report.html").read_text().replace(str(c), "R") for c in copies]  # the page names its folder
    assert pages[0] == pages[1] and pages[0].count("data:image/png;base64,") >= 5


# ---- bad input -----------------------------------------------------------------------------


def test_bad_inputs_are_one_line_errors_and_write_nothing(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="tracks.csv: no such file"):
        run(empty)
    (empty / "tracks.csv").write_text(",".join(TRACKS_CSV_COLUMNS) + "\n")
    with pytest.raises(InputError, match="an empty session"):
        run(empty)
    assert sorted(p.name for p in empty.iterdir()) == ["tracks.csv"]
    assert cli_main(["analytics", str(empty)]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "empty session" in err
    bad = tmp_path / "roster.yaml"
    bad.write_text("players: [ {track: 1\n")
    with pytest.raises(ConfigError, match="roster.yaml: invalid YAML") as e:
        read_roster(bad)
    assert "\n" not in str(e.value)
    bad.write_text("players:\n  - {track: 1, team: visitors}\n")
    with pytest.raises(ConfigError, match=r"players\[0\].team"):
        read_roster(bad)
    cfg = tmp_path / "a.yaml"
    cfg.write_text("physical:\n  speed_bands_kmh: [0, 15, 7]\n")
    with pytest.raises(ConfigError, match="speed_bands_kmh"):
        AnalyticsConfig.load(cfg)


def test_nan_positions_are_left_out_with_a_counted_warning(tmp_path):
    t = np.arange(50)
    xy = np.stack([0.1 * t, np.zeros(50)], 1)
    xy[10:13] = np.nan
    folder = write_result(tmp_path / "res", t, np.ones(50, np.int64), xy)
    s = run(folder)
    assert any("3 rows with NaN" in w and "tracks 1" in w for w in s["warnings"])
    assert pd.read_csv(folder / "players.csv")["distance_m"][0] == pytest.approx(4.9, abs=0.01)


def test_the_shipped_default_file_changes_nothing():
    assert AnalyticsConfig.load() == AnalyticsConfig() and AnalyticsConfig.load().teams == TeamsConfig()


# ---- accuracy against ground truth ---------------------------------------------------------


def test_eval_physical_scores_a_noisy_copy_of_the_truth(tmp_path, capsys):
    rng = np.random.default_rng(2)
    frames, ids, xy, team = kickoff_session(rng, T=200)
    keep = (ids <= 22) | (ids == 105)  # the officials (23, 24) are not in this truth; 300 is after frame 200
    frames, ids, xy = frames[keep], ids[keep], xy[keep]
    P, T = 22, 200
    pelvis = np.full((P, T, 2), np.nan)
    pelvis[np.where(ids == 105, 6, ids) - 1, frames] = xy
    present = np.isfinite(pelvis[..., 0])
    for p in range(P):  # the truth has no gap: fill player 6's break by a line
        bad = ~present[p]
        if bad.any():
            for c in range(2):
                pelvis[p, bad, c] = np.interp(np.flatnonzero(bad), np.flatnonzero(~bad), pelvis[p, ~bad, c])
    joints = np.stack([standing_body(pelvis[p]) for p in range(P)])
    t = np.arange(T) * DT
    sep = 0.3 * np.sin(2 * np.pi * 1.2 * t + 0.5)
    joints[:, :, 7, 0] += sep / 2
    joints[:, :, 8, 0] -= sep / 2
    gt = tmp_path / "gt.npz"
    np.savez(
        gt,
        joints=joints.astype(np.float32),
        timestamps_ns=np.arange(T, dtype=np.int64) * 100_000_000,
        team=np.array([team[p + 1] for p in range(P)], np.int8),
        player_ids=np.arange(1, P + 1),
        betas=np.zeros((P, 10), np.float32),
        transl=np.zeros((P, T, 3), np.float32),
    )
    noisy = xy + rng.normal(0, 0.03, xy.shape)
    body = {int(i): joints[(6 if i == 105 else i) - 1] + rng.normal(0, 0.005, (T, 24, 3)) for i in np.unique(ids)}
    res = write_result(tmp_path / "res", frames, ids, noisy, body)
    out = evaluate_physical(gt, res)
    s = out["summary"]
    assert s["matched_tracks"] == 23 and s["players"] == 22
    assert s["position_rmse_m"] == pytest.approx(0.03 * np.sqrt(2), rel=0.15)
    assert abs(s["position_bias_m"][0]) < 0.01 and s["speed_rmse_mps"] < 0.15
    assert s["team"]["accuracy"] == 1.0 and s["distance_error_pct_mean"] < 2 and s["distance_error_pct_max"] < 5
    assert s["steps_within_5pct"] == 1.0 and s["steps_gt"] > 0
    for name in ("rep.md", "rep.html"):
        write_physical_report(out, tmp_path / name, str(gt), str(res))
        assert "speed RMSE m/s" in (tmp_path / name).read_text()
    assert (tmp_path / "rep.png").is_file() and "data:image/png;base64" in (tmp_path / "rep.html").read_text()
    assert main_eval(["--physical", "--gt", str(tmp_path / "no.npz"), "--pred", str(res)]) == 1
    assert "no.npz: no such file" in capsys.readouterr().err


# ---- the report in a browser ---------------------------------------------------------------


@pytest.mark.skipif(shutil.which("chromium") is None and not Path("/usr/bin/chromium").exists(), reason="no chromium")
def test_report_renders_in_headless_chromium(session, tmp_path):
    folder, _, _ = session
    png = tmp_path / "shot.png"
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools" / "screenshot_report.py"),
            str(folder / "report.html"),
            "--out",
            str(png),
            "--height",
            "1500",
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    from PIL import Image

    img = np.asarray(Image.open(png).convert("L"))
    assert img.shape[0] == 1500 and img.std() > 20  # drawn, not blank
