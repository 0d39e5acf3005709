"""Where the players go: ground-plane trajectories that move like play.

A moving focus of play (the ball, roughly) drags two team blocks around the field; each player
steers towards a spot in its block, with occasional sprints, stops and checks, under human limits
on speed, acceleration, deceleration and turning. Numbers from FIELD_NOTES: top speeds 8.5-10 m/s
(football) and 7-8 m/s (basketball), accelerations up to 4-6 m/s^2, decelerations harsher, most
of the time under 4 m/s.

Scenarios (SCENARIOS; SPORT names the venue each is played on):
- "open": football open play from a kick-off. Each team stands in its own half (team 0 defends
  -x), the kicking team's two forwards at the centre spot, the other team outside the centre
  circle, the referee beside the circle and the assistants on the touchlines level with their
  half's second-last defender; play is released 1-2 s in (KICKOFF_HOLD_S). The assistants then
  run their touchline with that defender.
- "corner": about 12 players crowded in a penalty box, markers in contact about 0.5 m from their
  attackers.
- "basketball": 10 players, half-court sets and transitions.
- "fifa-drill": FIFA's quality programme for tracking systems: ten players in a 30 x 30 m square
  on the centre spot, walk / jog / sprint circuits round it, then a 2v2 beside a 3v3, then 5v5.
- "screens", "post-up", "rebound" (basketball), "free-kick" and "celebration" (football): contact
  plays. These and the drill are scripted in sportcap/sim/setpieces.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sportcap.errors import ConfigError
from sportcap.sim.scenarios import SCENARIOS, SPORT

TEAM_REFEREE = 2
KICKOFF_HOLD_S = (1.0, 2.0)  # open play is released this long after the kick-off formation
CENTRE_CIRCLE_M = 9.15
# How close two players' ground positions (their pelvises) may come: two torsos about 0.22 m deep
# and 0.35 m wide touch at about this distance, front to back or at an angle.
MIN_SEPARATION_M = 0.35


@dataclass(frozen=True)
class Trajectories:
    """times: S seconds; position: P x S x 2; heading: P x S yaw (rad) a player faces when he
    stands (moving, his direction of travel and the clip playing decide: sim.animate); team: P."""

    times: np.ndarray
    position: np.ndarray
    heading: np.ndarray
    team: np.ndarray

    @property
    def velocity(self) -> np.ndarray:
        """P x S x 2 (finite differences)."""
        return np.gradient(self.position, self.times, axis=1)


@dataclass(frozen=True)
class _Limits:
    v_max: np.ndarray  # P top speed
    a_max: np.ndarray  # P acceleration
    d_max: np.ndarray  # P deceleration
    a_lat: float = 7.0  # lateral (turning) acceleration


# 4-4-2 block for the team attacking +x, as (depth, width) fractions of a 40 x 36 m block.
_FORMATION = np.array(
    [[-1.0, 0.0], [-0.55, -0.75], [-0.6, -0.25], [-0.6, 0.25], [-0.55, 0.75],
     [0.0, -0.8], [-0.05, -0.27], [-0.05, 0.27], [0.0, 0.8], [0.5, -0.2], [0.5, 0.2]]
)


def simulate_play(scenario: str, n_players: int, duration_s: float, field: tuple[float, float], seed: int, rate_hz: float = 50.0) -> Trajectories:
    """Trajectories of `n_players` over `duration_s` at `rate_hz` on a field (length, width)."""
    if scenario not in SCENARIOS:
        raise ConfigError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    if n_players < 1:
        raise ConfigError(f"players must be at least 1, got {n_players}")
    rng = np.random.default_rng(seed)
    S = round(duration_s * rate_hz) + 1
    dt = 1.0 / rate_hz
    L, W = field
    kickoff = scenario == "open"
    release = rng.uniform(*KICKOFF_HOLD_S) if kickoff else 0.0
    focus = _focus_path(scenario, S, dt, L, W, rng, release)
    team, slots = _roles(scenario, n_players, rng)
    basketball = SPORT[scenario] == "basketball"
    limits = _Limits(
        v_max=np.where(team == TEAM_REFEREE, 7.5, rng.uniform(7.0, 8.0, n_players) if basketball else rng.uniform(8.5, 9.8, n_players)),
        a_max=rng.uniform(3.8, 5.2, n_players),
        d_max=rng.uniform(5.5, 7.0, n_players),
    )
    from sportcap.sim.setpieces import SCRIPTS  # it builds on this module's steering

    script = SCRIPTS[scenario](team, slots, L, W, duration_s, rng) if scenario in SCRIPTS else None
    if script is not None:
        pos = script.start()
    else:
        pos = _kickoff(team, slots, L, W, rng) if kickoff else _initial_positions(scenario, team, slots, focus[0], L, W, rng)
    vel = np.zeros_like(pos)
    heading = np.where(team == 1, np.pi, 0.0) + rng.normal(0, 0.3, n_players)
    out_p = np.empty((n_players, S, 2))
    out_h = np.empty((n_players, S))
    # per-player "intent" state: a personal offset that changes every few seconds, runs and stops
    intent = rng.normal(0, 2.0, (n_players, 2))
    run_until = np.zeros(n_players)
    stop_until = np.zeros(n_players)
    marks = _marking_pairs(scenario, team, rng)
    may_stop = np.ones(n_players, bool)
    for s in range(S):
        t = s * dt
        change = rng.random(n_players) < dt / 4.0
        intent[change] = rng.normal(0, 2.5, (change.sum(), 2))
        burst = (rng.random(n_players) < dt / (20.0 if basketball else 35.0)) & (team != TEAM_REFEREE)
        run_until[burst] = t + rng.uniform(1.5, 3.5, burst.sum())
        intent[burst] = rng.normal(0, 14.0 if not basketball else 5.0, (burst.sum(), 2))
        halt = (rng.random(n_players) < dt / 30.0) & (run_until < t)
        stop_until[halt] = t + rng.uniform(0.8, 2.5, halt.sum())
        sprinting = run_until > t
        contact = marks
        if script is not None:
            target, cruise, look, may_stop, contact = script.step(t, dt, pos, intent, sprinting, limits.v_max, rng)
        else:
            base, own = _targets(scenario, team, slots, focus[s], L, W, pos)
            target = base + intent * own[:, None]
            defended = np.array([np.sign(focus[s][0]) * (L / 2 - (1.6 if basketball else 0.0)), 0.0])
            for a, b in marks:  # a marker stays goal-side of his attacker, in contact
                target[a] = pos[b] + 0.5 * _unit(defended - pos[b])
            target = _clamp_field(target, L, W, margin=-1.0)
            cruise = np.where(sprinting, limits.v_max, np.where(team == TEAM_REFEREE, 5.0, 4.2))
            if scenario == "corner":
                cruise = np.minimum(cruise, np.where(sprinting, 5.0, 2.2))
            look = focus[s]
        to = target - pos
        dist = np.linalg.norm(to, axis=1, keepdims=True)
        desired = _unit(to) * np.minimum(cruise[:, None], 0.9 * dist)
        desired[(stop_until > t) & may_stop] = 0.0
        if t < release:  # the kick-off formation waits for the whistle
            desired[:] = 0.0
        desired += _separation(pos, contact)
        vel = _limit_motion(vel, desired, limits, dt)
        moved = _keep_apart(pos + vel * dt, MIN_SEPARATION_M)
        vel, pos = (moved - pos) / dt, moved
        speed = np.linalg.norm(vel, axis=1)
        face = np.where(speed > 1.0, np.arctan2(vel[:, 1], vel[:, 0]), np.arctan2(*(look - pos).T[::-1]))
        heading = heading + np.clip(_wrap(face - heading), -6.0 * dt, 6.0 * dt)  # at most ~340 deg/s
        out_p[:, s], out_h[:, s] = pos, heading
    return Trajectories(times=np.arange(S) * dt, position=out_p, heading=out_h, team=team)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-9)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _limit_motion(vel: np.ndarray, desired: np.ndarray, lim: _Limits, dt: float) -> np.ndarray:
    """One step towards the desired velocity within acceleration, deceleration and turn limits."""
    speed = np.linalg.norm(vel, axis=1)
    dv = desired - vel
    # the part of the change along the current direction speeds up or brakes; the rest turns
    u = _unit(vel)
    along = (dv * u).sum(1)
    cap = np.where(along >= 0, lim.a_max, lim.d_max)
    cap = np.where(speed < 0.5, lim.a_max, cap)
    n = np.linalg.norm(dv, axis=1)
    lateral = np.linalg.norm(dv - along[:, None] * u, axis=1)
    scale = np.minimum(1.0, cap * dt / np.maximum(n, 1e-9))
    # turning at speed is limited by grip: lateral acceleration a_lat
    scale = np.where(speed > 0.5, np.minimum(scale, lim.a_lat * dt / np.maximum(lateral, 1e-9) + (lateral < 1e-9)), scale)
    new = vel + dv * scale[:, None]
    s = np.linalg.norm(new, axis=1, keepdims=True)
    return new * np.minimum(1.0, lim.v_max[:, None] / np.maximum(s, 1e-9))


def _separation(pos: np.ndarray, marks: list[tuple[int, int]]) -> np.ndarray:
    """Velocity pushing players apart below 0.8 m (0.45 m for marking pairs, who are in contact)."""
    d = pos[:, None] - pos[None]
    r = np.linalg.norm(d, axis=-1)
    np.fill_diagonal(r, np.inf)
    near = np.full(r.shape, 0.8)
    for a, b in marks:
        near[a, b] = near[b, a] = 0.45
    push = np.clip(near - r, 0, None) / near * 3.0
    return (push[..., None] * d / np.maximum(r, 1e-6)[..., None]).sum(1)


def _keep_apart(pos: np.ndarray, min_m: float, sweeps: int = 4) -> np.ndarray:
    """P x 2 positions with every pair at least min_m apart: each pair closer than that is pushed
    apart along its line, half each, in a few Jacobi sweeps (position-based dynamics' contact
    projection). The steering's separation term is soft and a runner could pass through a
    defender; bodies cannot. A coincident pair is split along x."""
    pos = pos.copy()
    i = np.arange(len(pos))
    along_x = np.sign(i[:, None] - i[None])[..., None] * np.array([1.0, 0.0])
    for _ in range(sweeps):
        d = pos[:, None] - pos[None]
        r = np.linalg.norm(d, axis=-1)
        np.fill_diagonal(r, np.inf)
        deficit = np.clip(min_m - r, 0, None)
        if not deficit.any():
            break
        u = np.where(r[..., None] > 1e-9, d / np.maximum(r, 1e-9)[..., None], along_x)
        pos += 0.5 * (deficit[..., None] * u).sum(1)
    return pos


def _clamp_field(p: np.ndarray, L: float, W: float, margin: float) -> np.ndarray:
    lim = np.array([L / 2 - margin, W / 2 - margin])
    return np.clip(p, -lim, lim)


def _focus_path(scenario: str, S: int, dt: float, L: float, W: float, rng, release_s: float = 0.0) -> np.ndarray:
    """S x 2 focus of play: moves between random spots, faster than the players (a ball), from
    release_s on (before it, at the centre spot: a kick-off). The drill has its own balls."""
    f = np.zeros((S, 2))
    if scenario == "fifa-drill":
        return f
    if scenario == "corner":
        box = np.array([L / 2 - 8.0, 0.0])
        f[:] = box + np.cumsum(rng.normal(0, 0.05, (S, 2)), 0).clip(-3, 3)
        return f
    p = np.array([0.0, 0.0]) if scenario == "open" else np.array([L / 4, 0.0])
    goal = p.copy()
    v = np.zeros(2)
    next_change = release_s
    half = 1.0
    for s in range(S):
        t = s * dt
        if t < release_s:
            f[s] = p
            continue
        if t >= next_change:
            if scenario == "basketball":
                if rng.random() < 0.25:
                    half = -half  # transition to the other end
                goal = np.array([half * rng.uniform(0.2, 0.42) * L, rng.uniform(-0.35, 0.35) * W])
            else:
                goal = np.array([rng.uniform(-0.42, 0.42) * L, rng.uniform(-0.42, 0.42) * W])
            next_change = t + rng.uniform(2.5, 7.0)
        desired = _unit(goal - p) * min(6.0, np.linalg.norm(goal - p))
        v += np.clip(desired - v, -3.0 * dt, 3.0 * dt)
        p = p + v * dt
        f[s] = p
    return f


def _roles(scenario: str, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Team of each player (0, 1, 2 = referee) and its formation slot index (a referee's: 0 the
    referee, 1 and 2 the assistants, then fourth officials, in open play)."""
    if scenario == "fifa-drill":  # two teams, the first half of the players and the rest
        team = (np.arange(n) >= (n + 1) // 2).astype(int)
        return team, np.where(team == 0, np.arange(n), np.arange(n) - (n + 1) // 2)
    per_team = 5 if SPORT[scenario] == "basketball" else 11
    team = np.full(n, TEAM_REFEREE)
    slot = np.zeros(n, dtype=int)
    for i in range(min(n, 2 * per_team)):
        team[i], slot[i] = i % 2, i // 2
    if SPORT[scenario] != "basketball" and n <= 2 * per_team:
        slot = rng.permutation(n) % per_team if n < 2 * per_team else slot
    if scenario not in ("corner", "basketball"):
        slot[team == TEAM_REFEREE] = np.arange(int((team == TEAM_REFEREE).sum()))
    return team, slot


def _marking_pairs(scenario: str, team: np.ndarray, rng) -> list[tuple[int, int]]:
    """(marker, attacker) pairs that play in contact: corners and the paint."""
    if scenario not in ("corner", "basketball"):
        return []
    defenders = list(np.flatnonzero(team == 1))
    attackers = list(np.flatnonzero(team == 0))
    k = min(len(defenders), len(attackers), 4 if scenario == "corner" else 2)
    return [(int(defenders[i]), int(attackers[i])) for i in range(k)]


def _targets(scenario: str, team: np.ndarray, slot: np.ndarray, focus: np.ndarray, L: float, W: float,
             pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P x 2 spot each player steers to from P x 2 positions pos, before personal offsets, and (P,)
    whether his personal offset applies (not to an assistant referee on his touchline)."""
    P = len(team)
    out = np.zeros((P, 2))
    own = np.ones(P, bool)
    if scenario == "basketball":
        ring = np.array([np.sign(focus[0]) * (L / 2 - 1.6), 0.0])
        # attackers spread around the arc, defenders between them and the ring
        ang = np.linspace(-1.2, 1.2, 5)
        for i in range(P):
            if team[i] == TEAM_REFEREE:
                out[i] = [focus[0] * 0.6, W / 2 + 0.5]
                continue
            a = ang[slot[i] % 5]
            spot = ring + 6.0 * np.array([-np.sign(ring[0]) * np.cos(a), np.sin(a)])
            out[i] = 0.6 * spot + 0.4 * focus if team[i] == 0 else 0.7 * spot + 0.3 * ring
        return out, own
    if scenario == "corner":
        goal = np.array([L / 2, 0.0])
        for i in range(P):
            jitter = np.array([-(slot[i] % 4) * 2.5 - 3.0, ((slot[i] * 7) % 9 - 4) * 2.4])
            out[i] = goal + jitter if team[i] != TEAM_REFEREE else goal + np.array([-18.0, 12.0])
        out[(team == 1) & (slot == 0)] = goal + np.array([-1.0, 0.0])  # the defending keeper
        return out, own
    line = team == TEAM_REFEREE
    line[line] = slot[line] >= 1
    out[line], own[line] = _officials(team, slot, pos, L, W)[line], False
    for i in range(P):
        if team[i] == TEAM_REFEREE:
            if slot[i] == 0:
                out[i] = focus + np.array([-6.0, 8.0]) * (1 + (i % 3) * 0.5)
            continue
        depth, width = _FORMATION[slot[i] % 11]
        sign = 1.0 if team[i] == 0 else -1.0
        block_centre = np.array([0.55 * focus[0] - sign * 8.0, 0.5 * focus[1]])
        out[i] = block_centre + np.array([sign * depth * 20.0, width * 18.0])
        if slot[i] % 11 == 0:  # keepers stay near their goal
            out[i] = np.array([-sign * (L / 2 - 5.0) + 0.1 * focus[0], 0.2 * focus[1]])
    return out, own


def _initial_positions(scenario: str, team, slot, focus, L, W, rng) -> np.ndarray:
    start = _targets(scenario, team, slot, focus, L, W, np.zeros((len(team), 2)))[0] + rng.normal(0, 1.5, (len(team), 2))
    return _clamp_field(start, L, W, margin=0.5)


def _officials(team: np.ndarray, slot: np.ndarray, pos: np.ndarray, L: float, W: float) -> np.ndarray:
    """P x 2 places of the officials on the touchlines (the rows of other players are 0): the
    assistant referees (slots 1, 2) a metre outside opposite touchlines, each level with the
    second-last player of the team defending his half (the offside line; team 1 defends +x), a
    fourth official (slot 3 on) beside the halfway line."""
    out = np.zeros((len(team), 2))
    for i in np.flatnonzero((team == TEAM_REFEREE) & (slot >= 1)):
        if slot[i] > 2:
            out[i] = [2.0 * (slot[i] - 3) - 3.0, -(W / 2 + 1.0)]
            continue
        defending = 1 if slot[i] == 1 else 0
        x = pos[team == defending, 0]
        line = (np.sort(x)[::-1] if defending == 1 else np.sort(x))[1] if len(x) >= 2 else (L / 4 if defending else -L / 4)
        out[i] = [np.clip(line, 0.0, L / 2) if defending else np.clip(line, -L / 2, 0.0), (W / 2 + 1.0) * (1 if defending else -1)]
    return out


def _kickoff(team: np.ndarray, slot: np.ndarray, L: float, W: float, rng) -> np.ndarray:
    """P x 2 kick-off formation (see the module docstring): a formation slot's depth sets its
    distance from the halfway line (a keeper 2 m off his goal line), with 0.7 m of personal
    scatter; the team kicking off (drawn) has its two forwards (slots 9, 10) at the centre spot;
    the other team's players stand outside the centre circle."""
    kicking = int(rng.integers(2))
    pos = np.zeros((len(team), 2))
    players = np.flatnonzero(team != TEAM_REFEREE)
    scatter = rng.normal(0.0, 0.7, (len(team), 2))
    for i in players:
        depth, width = _FORMATION[slot[i] % 11]
        sign = 1.0 if team[i] == 0 else -1.0
        back = L / 2 - 2.0 if slot[i] % 11 == 0 else L / 2 * (0.2 - 0.55 * depth)
        x, y = max(back + scatter[i, 0], 1.0), width * 0.4 * W + scatter[i, 1]
        if team[i] == kicking and slot[i] % 11 in (9, 10):
            x, y = (0.25, 0.3) if slot[i] % 11 == 9 else (0.6, -1.5)
        elif team[i] != kicking and np.hypot(x, y) < CENTRE_CIRCLE_M + 0.5:
            x, y = np.array([x, y]) * (CENTRE_CIRCLE_M + 0.5) / np.hypot(x, y)
        pos[i] = [-sign * x, y]
    referee = (team == TEAM_REFEREE) & (slot == 0)
    pos[referee] = [3.0 if kicking == 0 else -3.0, -11.0]  # beside the circle, in the receiving half
    line = (team == TEAM_REFEREE) & (slot >= 1)
    pos[line] = _officials(team, slot, pos, L, W)[line]
    return _keep_apart(pos, MIN_SEPARATION_M)


def _chase(p: np.ndarray, v: np.ndarray, goal: np.ndarray, dt: float, speed: float = 6.0, accel: float = 3.0
           ) -> tuple[np.ndarray, np.ndarray]:
    """One step of a (2,) ball at p with velocity v towards goal: up to `speed` m/s, its velocity
    changing at most `accel` m/s^2 per axis."""
    desired = _unit(goal - p) * min(speed, np.linalg.norm(goal - p))
    v = v + np.clip(desired - v, -accel * dt, accel * dt)
    return p + v * dt, v
