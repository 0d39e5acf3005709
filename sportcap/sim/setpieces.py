"""Scripted scenarios (sportcap.sim.play plays them): the drill, the half-court contact plays of
basketball and football's set pieces.

- "fifa-drill": FIFA's quality programme for tracking systems (`_Drill`).
- "screens", "post-up", "rebound": half-court sets with players in contact (`_HalfCourt`): an
  off-ball screen and the switch it forces, a post-up with the defender leaning on his man, a
  shot and the box-outs under the basket.
- "free-kick": a defensive wall shoulder to shoulder in front of the kicker; "celebration": a
  goal's scorer mobbed by his team-mates.

Each script is a class built from (team, slot, field length, width, duration, rng): `start`
gives the players' first positions and `step` each step's targets, cruise speeds, where each
looks, whether he may stop at random and the pairs in contact; sportcap.sim.play steers the
players towards the targets under human limits.
"""

from __future__ import annotations

import numpy as np

from sportcap.sim.play import (
    _FORMATION,
    MIN_SEPARATION_M,
    TEAM_REFEREE,
    _chase,
    _clamp_field,
    _keep_apart,
    _kickoff,
    _officials,
    _unit,
)


class _Drill:
    """FIFA's quality-programme drill for tracking systems, in a square of AREA_M on the centre spot.

    Until PHASES[0] of the session the players run circuits round the square, INSET_M inside its
    edge: walking, jogging, sprinting and jogging along its four sides (SPEEDS), spaced evenly in
    time, so nobody catches up with the man ahead. Each follows a point moving along the circuit
    at the side's speed: he steers for the spot a second's run ahead of it, and so runs at that
    speed on it and cuts the corners. Until PHASES[1], a 2v2 and a 3v3 side by side, each in its
    half of the square; then 5v5 on the whole square. In a game the team in possession spreads
    round its ball and the carrier runs with it, the other team marks man to man a metre goal-side
    (team 0 defends -x) and presses the ball with any spare man, and possession changes about
    every 6 s.
    """

    AREA_M = 30.0
    INSET_M = 3.0
    SPEEDS = (1.5, 3.5, 7.0, 3.5)  # m/s along the four sides: walk, jog, sprint, jog
    PHASES = (0.4, 0.7)  # fractions of the session: circuits, then small-sided games, then 5v5

    def __init__(self, team: np.ndarray, slot: np.ndarray, L: float, W: float, duration_s: float, rng):
        self.team = team
        self.side = self.AREA_M - 2 * self.INSET_M
        lap_s = sum(self.side / v for v in self.SPEEDS)
        self.arc = np.array([self._arc_after(k * lap_s / len(team)) for k in range(len(team))])
        self.ends = [f * duration_s for f in self.PHASES]
        self.rng = rng
        self.games: list[dict] = []
        self.phase = 0

    def _arc_after(self, t: float) -> float:
        """Where along the circuit (m from its first corner) its point is t seconds after the start."""
        for k, v in enumerate(self.SPEEDS):
            if t < self.side / v:
                return k * self.side + t * v
            t -= self.side / v
        return 0.0

    def _circuit(self, arc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, 2) points at (K,) arcs along the circuit and (K,) the speed there."""
        arc = arc % (4 * self.side)
        k = (arc // self.side).astype(int)
        u = arc - k * self.side
        h = self.side / 2
        corner = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        along = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
        return corner[k] + u[:, None] * along[k], np.array(self.SPEEDS)[k]

    def start(self) -> np.ndarray:
        return self._circuit(self.arc)[0]

    def _open_games(self, phase: int) -> None:
        """The games of phase 1 (a 2v2 in the -x half, the rest in the +x half) or 2 (one game)."""
        h = self.AREA_M / 2
        a, b = np.flatnonzero(self.team == 0), np.flatnonzero(self.team == 1)
        if phase == 1:
            rects, squads = [(-h, 0.0), (0.0, h)], [np.concatenate([a[:2], b[:2]]), np.concatenate([a[2:], b[2:]])]
        else:
            rects, squads = [(-h, h)], [np.arange(len(self.team))]
        self.games = [{"x": x, "members": m, "ball": np.array([(x[0] + x[1]) / 2, 0.0]), "v": np.zeros(2),
                       "goal": np.array([(x[0] + x[1]) / 2, 0.0]), "next": 0.0, "possession": int(self.rng.integers(2))}
                      for x, m in zip(rects, squads) if len(m)]

    def step(self, t: float, dt: float, pos: np.ndarray, intent: np.ndarray, sprinting: np.ndarray, v_max: np.ndarray, rng
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(P, 2) targets, (P,) cruise speeds, (P, 2) where each looks, (P,) whether he may stop at
        random, and the pairs in contact (none here), for the step at t."""
        P = len(self.team)
        phase = int(np.searchsorted(self.ends, t, side="right"))
        if phase == 0:
            speed = self._circuit(self.arc)[1]
            self.arc = self.arc + speed * dt
            ahead, _ = self._circuit(self.arc + speed / 0.9)  # desired speed 0.9 x distance: on the point, its speed
            return ahead, v_max.astype(float), self._circuit(self.arc + 3.0)[0], np.zeros(P, bool), []
        if phase != self.phase:
            self.phase = phase
            self._open_games(phase)
        target, look = np.zeros((P, 2)), np.zeros((P, 2))
        h = self.AREA_M / 2
        for g in self.games:
            x0, x1 = g["x"]
            if t >= g["next"]:
                g["goal"] = np.array([rng.uniform(x0 + 2, x1 - 2), rng.uniform(-h + 2, h - 2)])
                g["next"] = t + rng.uniform(1.5, 4.0)
            if rng.random() < dt / 6.0:
                g["possession"] ^= 1
            g["ball"], g["v"] = _chase(g["ball"], g["v"], g["goal"], dt, speed=5.0)
            m = g["members"]
            att, dfn = m[self.team[m] == g["possession"]], m[self.team[m] != g["possession"]]
            if len(att) == 0:
                att, dfn = dfn, att
            ball = g["ball"]
            ring = 2 * np.pi * np.arange(len(att)) / len(att) + 0.3 * t
            target[att] = ball + 4.0 * np.column_stack([np.cos(ring), np.sin(ring)]) + 0.5 * intent[att]
            target[att[np.argmin(np.linalg.norm(pos[att] - ball, axis=1))]] = ball  # the carrier
            for j, d in enumerate(dfn):
                if j < len(att):
                    own_goal = np.array([x0 if self.team[d] == 0 else x1, 0.0])
                    target[d] = pos[att[j]] + _unit(own_goal - pos[att[j]])
                else:
                    target[d] = ball
            target[m] = np.clip(target[m], [x0 + 0.5, -h + 0.5], [x1 - 0.5, h - 0.5])
            look[m] = ball
        return target, np.where(sprinting, v_max, 4.2), look, np.ones(P, bool), []


class _HalfCourt:
    """Basketball half-court play towards the +x ring, man to man: team 0 attacks from five spots
    (top, wings, corners), team 1 defends (defender k guards attacker guard[k], a metre goal-side),
    referees walk the sidelines. Every PERIOD_S a possession starts and the subclass scripts its
    contact play (`begin`, `play`); the other players keep to their spots with personal moves."""

    PERIOD_S = (6.0, 8.0)
    SPOTS = np.array([[-7.0, 0.0], [-5.5, 4.2], [-5.5, -4.2], [-1.0, 6.4], [-1.0, -6.4]])  # from the ring

    def __init__(self, team: np.ndarray, slot: np.ndarray, L: float, W: float, duration_s: float, rng):
        self.team, self.L, self.W, self.rng = team, L, W, rng
        self.ring = np.array([L / 2 - 1.575, 0.0])
        self.att, self.dfn, self.refs = (np.flatnonzero(team == k) for k in (0, 1, TEAM_REFEREE))
        self.guard = np.arange(len(self.dfn)) % max(len(self.att), 1)
        self.spot = self.ring + self.SPOTS[np.arange(len(self.att)) % 5]
        self.t0 = self.next = 0.0
        self.busy: list[int] = []  # this possession's players: no random stops

    def start(self) -> np.ndarray:
        pos = np.zeros((len(self.team), 2))
        pos[self.att] = self.spot + self.rng.normal(0, 0.5, (len(self.att), 2))
        for k, d in enumerate(self.dfn):
            pos[d] = self.man(pos, k, 1.0)
        pos[self.refs] = self._ref_spots()
        return _keep_apart(pos, MIN_SEPARATION_M)

    def man(self, pos: np.ndarray, k: int, gap: float) -> np.ndarray:
        """Where defender k stands: gap metres from his man towards the ring."""
        if not len(self.att):
            return self.ring + np.array([-2.0, 0.0])
        a = pos[self.att[self.guard[k]]]
        return a + gap * _unit(self.ring - a)

    def defender_of(self, a: int) -> int:
        """The player guarding attacker a (an index into att), or -1."""
        k = np.flatnonzero(self.guard == a)
        return int(self.dfn[k[0]]) if len(k) else -1

    def _ref_spots(self) -> np.ndarray:
        k = np.arange(len(self.refs))
        return np.column_stack([self.ring[0] - 5.0 - 4.0 * (k // 2), np.where(k % 2 == 0, 1.0, -1.0) * (self.W / 2 + 0.8)])

    def step(self, t, dt, pos, intent, sprinting, v_max, rng):
        """(P, 2) targets, (P,) cruise speeds, (P, 2) where each looks, (P,) whether he may stop
        at random, and the pairs in contact, for the step at t."""
        if t >= self.next:
            self.t0, self.next = t, t + rng.uniform(*self.PERIOD_S)
            self.begin(pos, rng)
        target = np.zeros_like(pos)
        target[self.att] = self.spot + 0.5 * intent[self.att]
        for k, d in enumerate(self.dfn):
            target[d] = self.man(pos, k, 1.0)
        target[self.refs] = self._ref_spots()
        cruise = np.where(sprinting, v_max, 4.2)
        ball = self.ring + self.SPOTS[0]
        contact, ball = self.play(t - self.t0, pos, target, cruise, ball, rng)
        court = np.setdiff1d(np.arange(len(pos)), self.refs)
        target[court] = np.clip(target[court], -np.array([self.L, self.W]) / 2 + 0.3, np.array([self.L, self.W]) / 2 - 0.3)
        may_stop = np.ones(len(pos), bool)
        may_stop[self.busy] = False
        return target, cruise, np.broadcast_to(ball, pos.shape), may_stop, contact

    def begin(self, pos: np.ndarray, rng) -> None:
        raise NotImplementedError

    def play(self, tau, pos, target, cruise, ball, rng) -> tuple[list[tuple[int, int]], np.ndarray]:
        raise NotImplementedError


class _Screens(_HalfCourt):
    """Pick and roll, a possession each: a screener sets a screen on the ball handler's defender,
    in contact, from 1 s; from 3.2 s the handler drives round the screener's shoulder (in
    contact) towards the ring and the screener rolls to it; the defenders switch men (half the
    time, and stay switched) or the handler's defender fights over the screen, squeezing past the
    screener, while the screener's defender hedges. From 5 s both go back out."""

    def begin(self, pos, rng):
        h, s = (rng.choice(len(self.att), 2, replace=False) if len(self.att) >= 2 else (0, 0))
        self.h, self.s, self.side, self.switch = int(h), int(s), float(rng.choice([-1.0, 1.0])), bool(rng.random() < 0.5)
        self.switched, self.screen_at = False, None
        self.busy = [int(self.att[h]), int(self.att[s])] if len(self.att) >= 2 else []

    def play(self, tau, pos, target, cruise, ball, rng):
        if not self.busy:
            return [], ball
        a_h, a_s = self.busy
        d_h, d_s = self.defender_of(self.h), self.defender_of(self.s)
        top = self.ring + np.array([-7.0, self.side])
        u = _unit(self.ring - pos[a_h])
        n = self.side * np.array([-u[1], u[0]])  # towards the side he drives to
        contact = []
        if tau < 3.2:
            target[a_h] = top
            if tau >= 1.0 and d_h >= 0:
                target[a_s] = pos[d_h] + 0.5 * n
                contact.append((a_s, d_h))
        elif tau < 5.0:
            if self.screen_at is None:
                self.screen_at = pos[a_s].copy()
            passing = tau < 3.9
            target[a_h] = self.screen_at + 0.5 * n + 0.6 * u if passing else self.ring + np.array([-1.5, 0.8 * self.side])
            cruise[a_h] = 6.0
            target[a_s] = self.screen_at if tau < 3.7 else self.ring + np.array([-1.5, -0.8 * self.side])
            contact.append((a_h, a_s))
            if self.switch and not self.switched and tau >= 3.4 and d_h >= 0 and d_s >= 0:
                k_h, k_s = np.flatnonzero(self.guard == self.h)[0], np.flatnonzero(self.guard == self.s)[0]
                self.guard[k_h], self.guard[k_s] = self.s, self.h
                self.switched = True
            if not self.switch and d_h >= 0:
                target[d_h] = pos[a_h] + 0.5 * _unit(self.ring - pos[a_h])
                contact += [(d_h, a_s), (d_h, a_h)]
                if d_s >= 0 and passing:
                    target[d_s] = pos[a_h] + 0.8 * n
        return contact, pos[a_h]


class _PostUp(_HalfCourt):
    """Post-ups, a possession each: a post player walks to a low block, then from 1.5 s backs his
    defender down towards the ring in contact, jostling, for 3 s (40 % of the time a second
    defender comes to double him, in contact too); at 4.5 s he spins to the ring with his
    defender on him; from 5.5 s they go back out."""

    def begin(self, pos, rng):
        self.p = int(rng.integers(max(len(self.att), 1)))
        self.side = float(rng.choice([-1.0, 1.0]))
        self.double = bool(rng.random() < 0.4) and len(self.dfn) >= 2
        self.busy = [int(self.att[self.p])] if len(self.att) else []

    def play(self, tau, pos, target, cruise, ball, rng):
        if not self.busy or tau >= 5.5:
            return [], ball
        a = self.busy[0]
        d = self.defender_of(self.p)
        block = self.ring + np.array([-1.2, 1.9 * self.side])
        to_ring = _unit(self.ring - pos[a])
        across = np.array([-to_ring[1], to_ring[0]])
        contact = [(a, d)] if d >= 0 else []
        if tau < 1.5:
            target[a] = block
        elif tau < 4.5:
            target[a] = (pos[d] if d >= 0 else block) + 0.5 * np.sin(3.0 * tau) * across  # backing in, jostling
            cruise[a] = 0.8
            if self.double and tau >= 2.5:
                others = [k for k in range(len(self.dfn)) if self.dfn[k] != d]
                helper = int(self.dfn[min(others, key=lambda k: np.linalg.norm(pos[self.dfn[k]] - pos[a]))])
                target[helper] = pos[a] - 0.45 * self.side * across
                contact.append((helper, a))
        else:
            target[a] = self.ring + np.array([-0.8, 0.5 * self.side])
            cruise[a] = 4.0
        if d >= 0 and tau >= 1.0:
            target[d] = pos[a] + 0.45 * to_ring
        return contact, pos[a]


class _Rebound(_HalfCourt):
    """Rebounds under the basket, a possession each: a shot at 1.5-3 s; every defender boxes out
    his man, his back on him between man and ring, while the attackers crash the boards; 2.5 s
    after the shot all within 2.5 m of where the ball comes down go for it, a heap in contact;
    a second later they go back out."""

    def begin(self, pos, rng):
        self.shot = rng.uniform(1.5, 3.0)
        self.drop = self.ring + np.array([-rng.uniform(1.0, 3.0), rng.uniform(-2.0, 2.0)])
        self.busy = list(self.att) + list(self.dfn)

    def play(self, tau, pos, target, cruise, ball, rng):
        dt = tau - self.shot
        if dt < 0 or dt >= 3.5:
            return [], ball
        contact = []
        if dt < 2.5:
            for k, dfd in enumerate(self.dfn):
                if len(self.att):
                    a = self.att[self.guard[k]]
                    target[a] = self.drop + 1.5 * _unit(pos[a] - self.drop)
                    target[dfd] = pos[a] + 0.45 * _unit(self.ring - pos[a])
                    cruise[[a, dfd]] = 5.0
                    contact.append((int(dfd), int(a)))
            return contact, self.ring
        near = [int(i) for i in self.busy if np.linalg.norm(pos[i] - self.drop) < 2.5]
        for i in near:
            target[i] = self.drop + 0.5 * _unit(pos[i] - self.drop)
        return [(a, b) for j, a in enumerate(near) for b in near[j + 1:]], self.drop


class _FreeKick:
    """Free kicks near the box, one every PERIOD_S: team 0 attacks +x. The defending team builds a
    wall of WALL players shoulder to shoulder (0.42 m apart, in contact) 9.15 m from the ball on
    the line to the goal, two attackers join its ends (in contact), the keeper stands on his line
    and the other defenders mark the attackers in the box goal-side, in contact, jostling. The
    kick comes 7-10 s in (players walk into place for the first 3 s): each attacker runs most of the
    way from his place towards where the ball lands, the markers on their men, the wall drops back
    across the box; 3 s later all push out of the box, to the next one."""

    PERIOD_S = (18.0, 22.0)
    WALL = 5

    def __init__(self, team, slot, L, W, duration_s, rng):
        self.team, self.slot, self.L, self.W, self.rng = team, slot, L, W, rng
        self.goal = np.array([L / 2, 0.0])

    def start(self) -> np.ndarray:
        self._setup(self.rng, 0.0)
        return _keep_apart(self.places + self.rng.normal(0, 1.5, self.places.shape), MIN_SEPARATION_M)

    def _setup(self, rng, t: float) -> None:
        L, team, slot = self.L, self.team, self.slot
        self.t0, self.next = t, t + rng.uniform(*self.PERIOD_S)
        self.kick, self.ball = rng.uniform(7.0, 10.0), np.array([L / 2 - rng.uniform(18.0, 26.0), rng.uniform(-14.0, 14.0)])
        self.land = np.array([L / 2 - rng.uniform(4.0, 10.0), rng.uniform(-8.0, 8.0)])
        u = _unit(self.goal - self.ball)
        n = np.array([-u[1], u[0]])
        att = [i for i in np.flatnonzero(team == 0) if slot[i] not in (0, 1, 2)]  # keeper and two stay back
        dfn = [i for i in np.flatnonzero(team == 1) if slot[i] != 0]
        keeper = np.flatnonzero((team == 1) & (slot == 0))
        P = len(team)
        places = np.zeros((P, 2))
        self.wall = dfn[:self.WALL]
        w = len(self.wall)
        centre = self.ball + 9.15 * u
        places[self.wall] = centre + (np.arange(w) - (w - 1) / 2)[:, None] * 0.42 * n
        kickers, self.ends, box = att[:2], att[2:4], att[4:]
        places[kickers] = self.ball - np.array([[0.8], [1.6]]) * u + np.array([[0.0], [1.0]]) * n
        for j, a in enumerate(self.ends):
            places[a] = centre + ((w - 1) / 2 * 0.42 + 0.42) * (1 if j == 0 else -1) * n
        places[box] = np.column_stack([L / 2 - rng.uniform(6.0, 12.0, len(box)), rng.uniform(-10.0, 10.0, len(box))])
        self.marks = list(zip(dfn[w:], box))
        for d, a in self.marks:
            places[d] = places[a] + 0.5 * _unit(self.goal - places[a])
        spare = dfn[w + len(box):]  # at the edge of the box
        places[spare] = self.goal + np.column_stack([np.full(len(spare), -14.0), np.linspace(-4.0, 4.0, len(spare))])
        places[keeper] = [L / 2 - 0.8, float(np.clip(0.2 * self.ball[1], -3.0, 3.0))]
        places[(team == 0) & (slot == 0)] = [-5.0, 0.0]
        back = np.flatnonzero((team == 0) & np.isin(slot, (1, 2)))  # two defenders stay back at halfway
        places[back] = np.column_stack([np.full(len(back), 8.0), np.linspace(-10.0, 10.0, len(back))])
        referee = (team == TEAM_REFEREE) & (slot == 0)
        places[referee] = self.ball + 4.0 * u + 6.0 * n
        self.places, self.att_box, self.kickers = places, box, kickers
        self.contact = [(a, b) for a, b in zip(self.wall, self.wall[1:])] + [(a, self.wall[0 if j == 0 else -1]) for j, a in enumerate(self.ends) if w]

    def step(self, t, dt, pos, intent, sprinting, v_max, rng):
        if t >= self.next:
            self._setup(rng, t)
        tau = t - self.t0
        target = self.places.copy()
        cruise = np.full(len(pos), 3.0 if tau < 3.0 else 2.0)
        line = (self.team == TEAM_REFEREE) & (self.slot >= 1)
        target[line] = _officials(self.team, self.slot, pos, self.L, self.W)[line]
        contact = list(self.contact)
        sway = 0.3 * np.sin(2.0 * tau + np.arange(len(pos)))[:, None] * np.array([0.0, 1.0])
        look = np.broadcast_to(self.ball, pos.shape)
        if tau < self.kick:
            for d, a in self.marks:  # jostling for position at the marking distance
                target[a] = self.places[a] + sway[a]
                target[d] = pos[a] + 0.5 * _unit(self.goal - pos[a])
                contact.append((d, a))
        elif tau < self.kick + 3.0:  # the ball is in: each attacker makes his run towards it, the wall drops back
            runners = [*self.att_box, *self.ends, *self.kickers]
            target[runners] = self.places[runners] + 0.6 * (self.land - self.places[runners]) + 0.3 * intent[runners]
            w = len(self.wall)
            target[self.wall] = self.goal + np.column_stack([np.full(w, -8.0), np.linspace(-6.0, 6.0, w)])
            for d, a in self.marks:
                target[d] = pos[a] + 0.5 * _unit(self.goal - pos[a])
                contact.append((d, a))
            cruise = np.where(sprinting, v_max, 6.0)
            contact = contact[len(self.contact):]
            look = np.broadcast_to(self.land, pos.shape)
        else:  # cleared: out of the box, to about 28 m from goal
            out = (pos[:, 0] > self.L / 2 - 25.0) & (self.team != TEAM_REFEREE)
            target = pos.copy()
            target[out] = np.column_stack([np.full(int(out.sum()), self.L / 2 - 28.0), pos[out, 1]]) + intent[out]
            keeper = (self.team == 1) & (self.slot == 0)
            target[keeper] = self.places[keeper]
            target[line] = _officials(self.team, self.slot, pos, self.L, self.W)[line]
            cruise = np.full(len(pos), 4.0)
            contact = []
        return _clamp_field(target, self.L, self.W, -1.0), cruise, look, np.zeros(len(pos), bool), contact


class _Celebration:
    """Goals and their celebrations, one every PERIOD_S, the teams scoring in turn (team 0 at +x,
    team 1 at -x). A forward runs at goal with the ball for 4 s while his team joins the attack
    and the defenders track back; at the goal he sprints for the corner flag, where his
    teammates (the 5-7 nearest) run to him and heap round him in contact (an embrace 0.4-0.7 m
    across) until 16-18 s in while the other team walks back; then all jog back into a kick-off
    formation (the team that conceded kicking off) and wait for the whistle."""

    PERIOD_S = 40.0

    def __init__(self, team, slot, L, W, duration_s, rng):
        self.team, self.slot, self.L, self.W, self.rng = team, slot, L, W, rng
        self.scorer_team = 0

    def start(self) -> np.ndarray:
        self._setup(self.rng, 0.0)
        return _keep_apart(self.places, MIN_SEPARATION_M)

    def _setup(self, rng, t: float) -> None:
        self.t0, self.next = t, t + self.PERIOD_S
        team, slot, L, W = self.team, self.slot, self.L, self.W
        sc = self.scorer_team
        self.scorer_team = 1 - sc
        self.sign = 1.0 if sc == 0 else -1.0  # the way the scoring team attacks
        own = np.flatnonzero(team == sc)
        fwd = [i for i in own if slot[i] in (9, 10)] or list(own)
        self.scorer = int(fwd[int(rng.integers(len(fwd)))]) if len(fwd) else -1
        side = float(rng.choice([-1.0, 1.0]))
        self.run_from = np.array([self.sign * (L / 2 - 28.0), side * rng.uniform(2.0, 12.0)])
        self.shot_at = np.array([self.sign * (L / 2 - 12.0), side * rng.uniform(0.0, 6.0)])
        self.flag = np.array([self.sign * (L / 2 - 2.5), side * (W / 2 - 2.5)])
        self.heap_s = rng.uniform(4.0, 6.0)
        self.mates = int(rng.integers(5, 8))
        self.joiners: list[int] = []
        places = np.zeros((len(team), 2))
        for i in range(len(team)):  # the attack: the scoring team pushed up, the others goal-side of them
            if team[i] == TEAM_REFEREE:
                continue
            depth, width = _FORMATION[slot[i] % 11]
            s = self.sign if team[i] == sc else -self.sign
            places[i] = [s * (depth * 22.0 + (12.0 if team[i] == sc else -14.0)), width * 0.35 * W]
            if slot[i] % 11 == 0:
                places[i] = [-s * (L / 2 - 3.0 if team[i] != sc else L / 2 - 25.0), 0.0]
        places[self.scorer] = self.run_from
        places[(team == TEAM_REFEREE) & (slot == 0)] = [self.sign * 20.0, -12.0]
        line = (team == TEAM_REFEREE) & (slot >= 1)
        places[line] = _officials(team, slot, places, L, W)[line]
        self.places = places
        self.kickoff = _kickoff(team, slot, L, W, rng)

    def step(self, t, dt, pos, intent, sprinting, v_max, rng):
        if t >= self.next:
            self._setup(rng, t)
        tau = t - self.t0
        P = len(pos)
        target = self.places + 0.3 * intent
        cruise = np.where(sprinting, v_max, 4.2)
        line = (self.team == TEAM_REFEREE) & (self.slot >= 1)
        ball = pos[self.scorer]
        contact: list[tuple[int, int]] = []
        if tau < 4.0:  # the run at goal
            target[self.scorer] = self.shot_at
            cruise[self.scorer] = 7.0
        elif tau < 12.0 + self.heap_s:  # the goal, the runs to the flag (up to 8 s) and the heap
            target[self.scorer] = self.flag
            cruise[self.scorer] = v_max[self.scorer]
            if not self.joiners:
                mates = [i for i in np.flatnonzero(self.team == self.team[self.scorer]) if i != self.scorer and self.slot[i] % 11]
                self.joiners = sorted(mates, key=lambda i: np.linalg.norm(pos[i] - pos[self.scorer]))[:self.mates]
            heap = [self.scorer, *self.joiners]
            ring = 2 * np.pi * np.arange(len(self.joiners)) / max(len(self.joiners), 1)
            target[self.joiners] = pos[self.scorer] + 0.5 * np.column_stack([np.cos(ring), np.sin(ring)])
            cruise[self.joiners] = np.where(np.linalg.norm(pos[self.joiners] - pos[self.scorer], axis=1) > 3.0,
                                            v_max[self.joiners], 2.0)
            others = np.flatnonzero((self.team != self.team[self.scorer]) & (self.team != TEAM_REFEREE))
            target[others], cruise[others] = self.kickoff[others], 1.5
            contact = [(a, b) for j, a in enumerate(heap) for b in heap[j + 1:]]
            ball = self.flag
        else:  # back for the kick-off
            target, cruise = self.kickoff.copy(), np.full(P, 4.0)
            ball = np.zeros(2)
        target[line] = _officials(self.team, self.slot, pos, self.L, self.W)[line]
        return _clamp_field(target, self.L, self.W, -1.0), cruise, np.broadcast_to(ball, pos.shape), np.zeros(P, bool), contact


SCRIPTS = {"fifa-drill": _Drill, "screens": _Screens, "post-up": _PostUp, "rebound": _Rebound,
            "free-kick": _FreeKick, "celebration": _Celebration}
