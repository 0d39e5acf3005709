"""Teams for tracks that carry no shirt colour: kick-off halves, identity over time, a roster.

1. Kick-off formations: runs of frames, at least `kickoff_hold_s` long, where at least
   `kickoff_min_tracks` tracks are present and `kickoff_still_fraction` of them are slower than
   `kickoff_max_speed_mps`, and each half of the pitch holds at most `players_per_team` + 1 of the
   tracks on the pitch (one more: a referee). A track outside the touchlines or goal lines at a
   formation is an official ("other"). A track first seen at most `kickoff_grace_s` after a
   formation, continuing none, stood in the formation before the tracker confirmed it (a far
   keeper, a sparse winger): it counts as in the formation where it was first seen.
2. Chains: a track born after another ended, at most `inherit_max_gap_s` later and within
   `inherit_radius_m` + `inherit_speed_mps` x the gap of where it ended, continues it (the
   nearest such, each track continued at most once). A chain is one player as far as the data
   can tell; team, jersey and name follow it.
3. Each chain takes its team from the first formation one of its tracks stands in: at the
   first formation the half `home_side` is home; at a later one (after a stoppage, or the other
   half of the match, when the teams have changed ends) the halves are mapped to teams by the
   majority of the tracks already known, and the chains first seen there take their half's
   team. A formation whose known tracks disagree with every mapping by more than a tenth is not
   a kick-off and is skipped. Chains in no formation and not placed by 4 are "other" (source
   "none").
4. A track born later that continues none (no track ended close enough) joins the team that has
   fewer than `players_per_team` tracks on the pitch at that moment (a team keeps its players);
   when both have fewer, the team of the nearest track that ended before it and that no track
   continues (source "count"). Only the tracks of officials then stay "other".
5. A roster (`read_roster`) names tracks: its entries set team, jersey and name of their track
   and of the tracks of its chain that no entry names, the nearest entry before them in the
   chain, else the first after.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from sportcap.analytics.config import TeamsConfig
from sportcap.config import Choice, ListOf, Number, Optional, load_yaml

TEAMS = ("home", "away", "other")
HOME, AWAY, OTHER = 0, 1, 2


@dataclass(frozen=True)
class RosterEntry:
    """A roster line: the track with id `track` (on the pitch at `at_s` seconds from the session's
    first frame, when given) is this player."""

    track: int
    at_s: float | None = None
    team: str | None = None
    jersey: int | None = None
    name: str | None = None


_ROSTER_SCHEMA = {
    "players": ListOf(
        {
            "track": Number(0, 2**62, integer=True),
            "at": Optional(Number(0.0, 1e7)),
            "team": Optional(Choice(TEAMS)),
            "jersey": Optional(Number(0, 999, integer=True)),
            "name": Optional(str),
        }
    )
}


def read_roster(path: str | os.PathLike) -> list[RosterEntry]:
    """A roster YAML (`players:` a list of {track, at, team, jersey, name}, all but track
    optional); a bad file is a one-line ConfigError naming it and the key."""
    doc = load_yaml(path, _ROSTER_SCHEMA)
    return [RosterEntry(p["track"], p.get("at"), p.get("team"), p.get("jersey"), p.get("name")) for p in doc["players"]]


@dataclass(frozen=True)
class Formation:
    """A kick-off formation at t_s: (n,) row indices of the tracks present and (n,) their half
    (-1: x < 0, +1: x > 0, 0: off the pitch)."""

    t_s: float
    rows: np.ndarray
    half: np.ndarray


@dataclass
class Teams:
    """Per track (K,), in the table's id order: team index (HOME, AWAY, OTHER), source
    ("kickoff", "inherited", "count", "roster", "none"), jersey (-1: unknown), name ("" unknown), the
    chain's predecessor (-1: none); the formations found and the warnings."""

    team: np.ndarray
    source: np.ndarray
    jersey: np.ndarray
    name: np.ndarray
    predecessor: np.ndarray
    formations: list[Formation] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def labels(self) -> np.ndarray:
        return np.array(TEAMS, dtype=object)[self.team]


def formations(
    frame: np.ndarray, t: np.ndarray, xy: np.ndarray, speed: np.ndarray, pitch: tuple[float, float], cfg: TeamsConfig
) -> list[Formation]:
    """Kick-off formations (module docstring, 1) in rows (R,) frame index, t seconds, (R, 2) xy m
    and speed m/s; pitch (length, width) m. Each is taken at the last frame of its run."""
    order = np.argsort(frame, kind="stable")
    f = frame[order]
    frames, first, count = np.unique(f, return_index=True, return_counts=True)
    if not len(frames):
        return []
    still = np.add.reduceat((speed[order] < cfg.kickoff_max_speed_mps).astype(np.int64), first)
    on = (np.abs(xy[order, 0]) <= pitch[0] / 2) & (np.abs(xy[order, 1]) <= pitch[1] / 2)
    left = np.add.reduceat((on & (xy[order, 0] < 0)).astype(np.int64), first)
    right = np.add.reduceat((on & (xy[order, 0] >= 0)).astype(np.int64), first)
    cap = cfg.players_per_team + 1
    ok = (
        (count >= cfg.kickoff_min_tracks)
        & (still >= cfg.kickoff_still_fraction * count)
        & (left <= cap)
        & (right <= cap)
    )
    ok &= (left > 0) & (right > 0)
    m = np.concatenate([[False], ok, [False]]).astype(np.int8)
    starts, ends = np.flatnonzero(np.diff(m) == 1), np.flatnonzero(np.diff(m) == -1)
    frame_t = t[order][first]
    out = []
    for s, e in zip(starts, ends):
        if frame_t[e - 1] - frame_t[s] + 1e-6 < cfg.kickoff_hold_s:
            continue
        rows = order[first[e - 1] : first[e - 1] + count[e - 1]]
        half = np.where(on[first[e - 1] : first[e - 1] + count[e - 1]], np.where(xy[rows, 0] < 0, -1, 1), 0)
        out.append(Formation(float(frame_t[e - 1]), rows, half))
    return out


def chains(
    first_t: np.ndarray, last_t: np.ndarray, first_xy: np.ndarray, last_xy: np.ndarray, cfg: TeamsConfig
) -> np.ndarray:
    """(K,) first and last time s and (K, 2) first and last position m of each track -> (K,)
    the track each continues (module docstring, 2), -1 for none."""
    K = len(first_t)
    pred = np.full(K, -1, np.int64)
    taken = np.zeros(K, bool)
    for b in np.argsort(first_t, kind="stable"):
        gap = first_t[b] - last_t
        d = np.linalg.norm(first_xy[b] - last_xy, axis=1)
        ok = (
            (gap > 0)
            & (gap <= cfg.inherit_max_gap_s)
            & ~taken
            & (d <= cfg.inherit_radius_m + cfg.inherit_speed_mps * gap)
        )
        if ok.any():
            a = int(np.flatnonzero(ok)[np.argmin(d[ok])])
            pred[b], taken[a] = a, True
    return pred


def _chain_members(pred: np.ndarray) -> list[list[int]]:
    """(K,) predecessors -> the chains, each its tracks in order."""
    succ = np.full(len(pred), -1)
    succ[pred[pred >= 0]] = np.flatnonzero(pred >= 0)
    out = []
    for head in np.flatnonzero(pred < 0):
        chain, k = [], int(head)
        while k >= 0:
            chain.append(k)
            k = int(succ[k])
        out.append(chain)
    return out


def assign_teams(
    row_track: np.ndarray,
    forms: list[Formation],
    pred: np.ndarray,
    first_t: np.ndarray,
    last_t: np.ndarray,
    first_xy: np.ndarray,
    last_xy: np.ndarray,
    pitch: tuple[float, float],
    cfg: TeamsConfig,
    roster: list[RosterEntry] | None = None,
    roster_rows: dict[int, int] | None = None,
) -> Teams:
    """Teams of K tracks (module docstring, 3-5): row_track (R,) track index of each row, the
    formations over those rows, pred (K,) from `chains`, (K,) first and last time s and (K, 2)
    first and last position m of each track, pitch (length, width) m; roster entries with
    roster_rows {entry index: track index} for the entries whose track was found."""
    K = len(pred)
    members = _chain_members(pred)
    chain_of = np.zeros(K, np.int64)
    for c, tracks in enumerate(members):
        chain_of[tracks] = c
    chain_team = np.full(len(members), -1)
    warnings = []
    used = []
    home_half = -1 if cfg.home_side == "left" else 1
    for fm in forms:
        ch = chain_of[row_track[fm.rows]]
        known = (chain_team[ch] >= 0) & (fm.half != 0)
        if used:
            # the half of home at this formation: the mapping most known tracks agree with
            agree = [
                np.mean((chain_team[ch[known]] == HOME) == (fm.half[known] == h)) if known.any() else 1.0
                for h in (-1, 1)
            ]
            if max(agree) < 0.9:
                continue
            home_half = (-1, 1)[int(np.argmax(agree))]
        new = chain_team[ch] < 0
        chain_team[ch[new & (fm.half == 0)]] = OTHER
        chain_team[ch[new & (fm.half == home_half)]] = HOME
        chain_team[ch[new & (fm.half == -home_half)]] = AWAY
        # tracks the tracker confirmed only after the formation's frame, with nothing before them
        late = (pred < 0) & (first_t > fm.t_s) & (first_t <= fm.t_s + cfg.kickoff_grace_s) & (chain_team[chain_of] < 0)
        on = (np.abs(first_xy[:, 0]) <= pitch[0] / 2) & (np.abs(first_xy[:, 1]) <= pitch[1] / 2)
        half = np.where(first_xy[:, 0] < 0, -1, 1)
        chain_team[chain_of[late & ~on]] = OTHER
        chain_team[chain_of[late & on & (half == home_half)]] = HOME
        chain_team[chain_of[late & on & (half != home_half)]] = AWAY
        used.append(fm)
        for h in (-1, 1):
            n = len(np.unique(ch[fm.half == h]))
            if n > cfg.players_per_team:
                warnings.append(
                    f"kick-off at {fm.t_s:.1f} s: {n} tracks in the {'left' if h < 0 else 'right'} half, more than "
                    f"{cfg.players_per_team} players: a referee among them takes that half's team (name him in a roster)"
                )
    if not used:
        warnings.append(
            "no kick-off formation found (tracks standing in their halves): every track is 'other' unless a roster names it"
        )
    counted = (
        _count_orphans(chain_team, chain_of, pred, first_t, last_t, first_xy, last_xy, used[0].t_s, cfg) if used else []
    )
    team = np.where(chain_team[chain_of] >= 0, chain_team[chain_of], OTHER)
    source = np.where(chain_team[chain_of] < 0, "none", np.where(pred >= 0, "inherited", "kickoff")).astype(object)
    source[counted] = "count"
    jersey = np.full(K, -1, np.int64)
    name = np.full(K, "", dtype=object)
    if roster:
        _apply_roster(roster, roster_rows or {}, members, team, source, jersey, name)
    return Teams(team, source, jersey, name, pred, used, warnings)


def _count_orphans(
    chain_team, chain_of, pred, first_t, last_t, first_xy, last_xy, after_s: float, cfg: TeamsConfig
) -> list[int]:
    """Teams for the tracks born after the first formation that continue no track (module
    docstring, 5), in birth order; returns them."""
    orphans = np.flatnonzero((pred < 0) & (first_t > after_s) & (chain_team[chain_of] < 0))
    continued = np.zeros(len(pred), bool)
    continued[pred[pred >= 0]] = True
    done = []
    for b in orphans[np.argsort(first_t[orphans], kind="stable")]:
        team = chain_team[chain_of]
        alive = (first_t <= first_t[b]) & (last_t >= first_t[b])
        short = [cfg.players_per_team - int(np.sum(alive & (team == k))) for k in (HOME, AWAY)]
        if (short[0] > 0) != (short[1] > 0):
            chain_team[chain_of[b]] = HOME if short[0] > 0 else AWAY
        elif short[0] > 0:
            gone = np.flatnonzero((last_t < first_t[b]) & ~continued & ((team == HOME) | (team == AWAY)))
            if not len(gone):
                continue
            a = gone[np.argmin(np.linalg.norm(last_xy[gone] - first_xy[b], axis=1))]
            chain_team[chain_of[b]], continued[a] = team[a], True
        else:
            continue
        done.append(int(b))
    return done


def _apply_roster(roster, rows: dict[int, int], members, team, source, jersey, name) -> None:
    """Roster entries onto their tracks and the unnamed tracks of their chains (module docstring, 5)."""
    named = {rows[i]: e for i, e in enumerate(roster) if i in rows}
    for chain in members:
        hits = [j for j, k in enumerate(chain) if k in named]
        for j, k in enumerate(chain):
            if not hits:
                break
            before = [h for h in hits if h <= j]
            e = named[chain[before[-1] if before else hits[0]]]
            if e.team is not None:
                team[k], source[k] = TEAMS.index(e.team), "roster"
            jersey[k] = -1 if e.jersey is None else e.jersey
            name[k] = e.name or ""
