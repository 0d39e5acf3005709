"""The simulator's scenarios: open play's kick-off, FIFA's tracking drill, and their ground truth."""

import subprocess
import sys

import numpy as np
import pytest

from sportcap.errors import ConfigError
from sportcap.sim.play import (
    CENTRE_CIRCLE_M,
    KICKOFF_HOLD_S,
    MIN_SEPARATION_M,
    TEAM_REFEREE,
    simulate_play,
)
from sportcap.sim.setpieces import _Drill

PITCH = (105.0, 68.0)


def speed(tr):
    return np.linalg.norm(tr.velocity, axis=-1)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_open_play_starts_from_a_kickoff(seed):
    tr = simulate_play("open", 25, 6.0, PITCH, seed)
    p0, team = tr.position[:, 0], tr.team
    assert (p0[team == 0, 0] < 0).all() and (p0[team == 1, 0] > 0).all()  # each team in its own half
    r = np.hypot(*p0.T)
    kickers = [k for k in (0, 1) if (r[team == k] < 2.0).sum() == 2]
    assert len(kickers) == 1  # two forwards of one team at the centre spot
    other = team == 1 - kickers[0]
    assert r[other].min() >= CENTRE_CIRCLE_M  # the other team outside the centre circle
    ref = np.flatnonzero(team == TEAM_REFEREE)
    assert 9.0 < r[ref[0]] < 15.0  # the referee beside the circle
    for k, a in zip((1, 0), ref[1:]):  # an assistant on each touchline, level with his half's offside line
        x = np.sort(p0[team == k, 0])
        assert p0[a, 1] == pytest.approx(35.0 if k == 1 else -35.0)
        assert p0[a, 0] == pytest.approx(x[-2] if k == 1 else x[1])
    v = speed(tr)
    hold = tr.times < KICKOFF_HOLD_S[0]
    assert v[:, hold].max() < 1e-6  # everyone waits for the whistle
    assert np.median(v[team != TEAM_REFEREE, tr.times.searchsorted(KICKOFF_HOLD_S[1] + 1.5)]) > 1.0  # then play
    gap = np.linalg.norm(tr.position[:, None] - tr.position[None], axis=-1)[np.triu_indices(25, 1)]
    assert gap.min() > MIN_SEPARATION_M - 0.01


def test_scenarios_are_deterministic_per_seed():
    for scenario in ("open", "fifa-drill"):
        a, b = (simulate_play(scenario, 10, 4.0, PITCH, 7) for _ in range(2))
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.heading, b.heading)
        assert not np.array_equal(a.position, simulate_play(scenario, 10, 4.0, PITCH, 8).position)


def test_assistants_follow_the_offside_line():
    tr = simulate_play("open", 25, 30.0, PITCH, 4)
    team, ref = tr.team, np.flatnonzero(tr.team == TEAM_REFEREE)
    s = np.arange(0, tr.times.size, 50)
    for k, a in zip((1, 0), ref[1:]):
        x = np.sort(tr.position[team == k][:, s, 0], axis=0)
        line = np.clip(x[-2] if k == 1 else x[1], *((0, 52.5) if k == 1 else (-52.5, 0)))
        assert np.median(np.abs(tr.position[a, s, 0] - line)) < 3.0
        assert np.abs(np.abs(tr.position[a, s, 1]) - 35.0).max() < 1.0  # on his touchline


@pytest.fixture(scope="module")
def drill():
    return simulate_play("fifa-drill", 10, 60.0, PITCH, 5)


def test_fifa_drill_circuits(drill):
    tr = drill
    assert (tr.team == 0).sum() == 5 and (tr.team == 1).sum() == 5
    assert (np.abs(tr.position) <= 15.0).all()  # in the 30 x 30 m square
    lap = (tr.times > 2.0) & (tr.times < _Drill.PHASES[0] * 60.0)
    v = speed(tr)[:, lap]
    x, y = tr.position[:, lap, 0], tr.position[:, lap, 1]
    h = _Drill.AREA_M / 2 - _Drill.INSET_M
    mid = lambda c: np.abs(c) < h - 4.0  # noqa: E731  away from the corners
    for side, want in (((y < -h + 0.5) & mid(x), 1.5), ((x > h - 0.5) & mid(y), 3.5), ((y > h - 0.5) & mid(x), 7.0)):
        assert side.sum() > 50
        assert np.median(v[side]) == pytest.approx(want, rel=0.1)  # walk, jog, sprint
    d = np.linalg.norm(tr.position[:, None, lap] - tr.position[None, :, lap], axis=-1)
    d[np.arange(10), np.arange(10)] = np.inf
    assert d.min() > 2.0  # spaced in time: nobody runs into the man ahead
    acc = np.linalg.norm(np.gradient(tr.velocity, tr.times, axis=1), axis=-1)
    assert speed(tr).max() < 10.0 and np.percentile(acc, 99) < 7.5


def test_fifa_drill_small_sided_games(drill):
    tr = drill
    t = tr.times
    games = (t > _Drill.PHASES[0] * 60.0 + 4.0) & (t < _Drill.PHASES[1] * 60.0)
    x = tr.position[:, games, 0]
    small = np.r_[0, 1, 5, 6]  # the 2v2 in the -x half, the 3v3 in the +x half
    assert (x[small] < 0.5).mean() > 0.95 and (x[np.setdiff1d(np.arange(10), small)] > -0.5).mean() > 0.95
    full = t > _Drill.PHASES[1] * 60.0 + 4.0
    d = np.linalg.norm(tr.position[:, None, full] - tr.position[None, :, full], axis=-1)
    d[np.arange(10), np.arange(10)] = np.inf
    opponents = tr.team[:, None] != tr.team[None, :]
    assert np.where(opponents[..., None], d, np.inf).min(1).min(0).mean() < 2.5  # 5v5: marked tightly
    assert d.min() > MIN_SEPARATION_M - 0.01
    assert (np.ptp(tr.position[:, full, 0], axis=1) > 5.0).all()  # everyone plays


def test_a_scenario_on_the_wrong_venue_is_refused(tmp_path):
    from sportcap.sim.session import SimConfig, plan
    from sportcap.venue import load_venue

    with pytest.raises(ConfigError, match="fifa-drill.*football venue"):
        plan(SimConfig(venue="basketball", scenario="fifa-drill"), load_venue("basketball"), None)
    r = subprocess.run([sys.executable, "-m", "sportcap.cli", "simulate", "--scenario", "fifa-drill", "--venue", "basketball",
                        "--duration", "0.3", "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 1 and "football venue" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_drill_session_ground_truth_has_the_teams_and_the_kits_differ(tmp_path):
    from sportcap.formats import lidar_mcap
    from sportcap.sim.session import SimConfig, simulate

    r = simulate(SimConfig(scenario="fifa-drill", players=10, duration_s=1.0, seed=9), tmp_path, progress=False)
    gt = np.load(tmp_path / "gt.npz")
    assert r.frames == 11 and gt["team"].tolist() == [0] * 5 + [1] * 5
    assert (np.abs(gt["joints"][:, :, 0, :2]) < 15.5).all()
    shirts = {0: [], 1: []}
    for f in lidar_mcap.read(tmp_path / "session.mcap"):
        torso = np.isin(f.labels[:, 1], (3, 6, 9))
        for k in (0, 1):
            shirts[k].append(f.intensity[torso & np.isin(f.labels[:, 0], np.flatnonzero(gt["team"] == k))])
    light, dark = (np.median(np.concatenate(shirts[k])) for k in (0, 1))
    assert light > 1.8 * dark  # team 0's light kit against team 1's dark one (sim.kit)


def test_kit_and_skin_reflectivity():
    from sportcap.sim.kit import BOOTS, KIT, SKIN, body_reflectivity

    team = np.array([0, 1, 2, 0])
    for sport, shin in (("football", True), ("basketball", False)):
        r = body_reflectivity(team, sport, seed=1)
        assert r.shape == (4, 24)
        assert r[:, 3].tolist() == [KIT[0], KIT[1], KIT[2], KIT[0]]  # the shirt
        assert ((r[:, 15] >= SKIN[0]) & (r[:, 15] <= SKIN[1])).all() and r[0, 15] != r[3, 15]  # each his skin
        assert (r[:, 10] == BOOTS).all() and (r[:, 4] == r[:, 3]).all() == shin  # socks or bare shins
    np.testing.assert_array_equal(body_reflectivity(team, "football", 1), body_reflectivity(team, "football", 1))


def neighbours(tr, within):
    """(P, S) number of other players (not referees) within `within` metres of each player."""
    p = tr.position
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    d[np.arange(len(p)), np.arange(len(p))] = np.inf
    d[:, tr.team == TEAM_REFEREE] = np.inf
    return (d < within).sum(1)


COURT = (28.0, 15.0)


@pytest.mark.parametrize("scenario, field, players", [
    ("screens", COURT, 10), ("post-up", COURT, 10), ("rebound", COURT, 10), ("free-kick", PITCH, 25),
    ("celebration", PITCH, 25),
])
def test_contact_scenarios_move_like_people(scenario, field, players):
    tr = simulate_play(scenario, players, 40.0, field, 21)
    v = speed(tr)
    acc = np.linalg.norm(np.gradient(tr.velocity, tr.times, axis=1), axis=-1)
    assert v.max() < 10.0 and np.percentile(acc, 99) < 7.5
    gap = np.linalg.norm(tr.position[:, None] - tr.position[None], axis=-1)[np.triu_indices(players, 1)]
    assert gap.min() > MIN_SEPARATION_M - 0.01
    assert (np.abs(tr.position) <= np.array(field) / 2 + 1.5).all()
    np.testing.assert_array_equal(simulate_play(scenario, players, 40.0, field, 21).position, tr.position)  # the same seed, the same play


def test_basketball_contact_plays():
    ring = np.array([14.0 - 1.575, 0.0])
    screens, post, rebound = (simulate_play(s, 10, 40.0, COURT, 22) for s in ("screens", "post-up", "rebound"))
    attackers = screens.team == 0
    d = np.linalg.norm(screens.position[:, None] - screens.position[None], axis=-1)
    d[np.arange(10), np.arange(10)] = np.inf
    screened = (d[attackers][:, ~attackers] < 0.6).any(1).any(0)  # a screener on a defender
    assert screened.mean() > 0.05
    near_ring = np.linalg.norm(post.position - ring, axis=-1) < 3.5
    pairs = (neighbours(post, 0.55) > 0) & near_ring  # a post player and his man in contact by the ring
    assert pairs.any(0).mean() > 0.3
    heap = (np.linalg.norm(rebound.position - ring, axis=-1) < 4.0).sum(0)
    assert heap.max() >= 6 and (neighbours(rebound, 0.55) > 0).mean() > 0.05  # crashing the boards, boxing out


def test_free_kick_wall_and_celebration_heap():
    fk = simulate_play("free-kick", 25, 20.0, PITCH, 23)
    defenders = fk.team == 1
    wall = (neighbours(fk, 0.5)[defenders] > 0).sum(0)  # defenders shoulder to shoulder
    assert (wall >= 4).mean() > 0.2
    cel = simulate_play("celebration", 25, 39.0, PITCH, 24)
    heap = neighbours(cel, 1.0).max(0)
    assert heap.max() >= 5 and (heap >= 5).sum() > 2 * 50  # a heap of six or more for 2 s
    p0, team = cel.position[:, -1], cel.team  # back in a kick-off formation after the goal
    assert (p0[team == 0, 0] < 0.5).all() and (p0[team == 1, 0] > -0.5).all()
