"""The offline pass (`sportcap process --offline`): identities corrected with hindsight.

The online tracker decides each frame from the past alone, and where players were in contact it
may have handed their tracks to each other. Hindsight shows it: once they part, each track goes
on with the other player's kit intensity and stature. The pass holds the tracker's output
`offline_lag_s` back and fixes three kinds of error over what it holds, and withholds the
tracks it finds without a body of their own (ghosts):

1. Swaps. For each spell of contact between two tracks (closer than `offline_contact_m`), what
   each looked like over `offline_window_s` before and after it (the medians of its detections'
   log intensities, over all their points and over their heads', and of their tops, from frames
   where no other track was within `offline_clean_m` and its detection held LOOK_POINTS points or
   more; a look the frames before do not show is taken from as far back as
   `offline_window_max_s`) is compared, on what all four windows show: when the two fit each
   other's past better than their own by `offline_margin` (a chi-square with
   `offline_intensity_sigma`, `offline_head_sigma` and `offline_height_sigma_m` per median) and
   fit it within `offline_swap_fit`, their identities are exchanged from the spell's closest
   approach on (or from the first frame still held, for a spell longer than the lag). Where one
   track shows no look after, the other's is told against both pasts and must fit one as closely
   as one player's looks drift (DRIFT), no third track in contact with them fitting it as well;
   where that look also contradicts its own track's past (by `offline_swap_fit`) and the other
   track showed none over `offline_window_max_s`, the other's past is taken from every frame
   kept (a player seen with a few points for long, in the goal mouth). A spell is decided once its after-window is in, on frames that may already have been given
   out: the pass keeps `offline_history_s` of them.
2. Takeovers. A track born within `offline_takeover_m` of where another was in the
   `offline_window_s` before, that looks as the other did before (within DRIFT) while the other
   no longer does (by `offline_margin`), is that player: the other's track had moved onto a
   neighbour's body (a player gone to ground beside a taller team-mate leaves his prediction on
   the team-mate's upper body). The two exchange identities from the birth on. The other's look
   after it is taken from every frame when none is clean: a track that shadows a neighbour is
   never clear of him. From the birth on, the other's track is a ghost: a track with no body of
   its own, riding on a part of a neighbour's cluster. A ghost's frames are withheld (given out
   as None) but where it stands clear of the others, detected; one that has stood clear for
   GHOST_CLEAR_S has a body again.
   Handovers. When a track whose last detection was within `offline_contact_m` of a ghost goes
   undetected for HANDOVER_S while the ghost goes on detected, the ghost has taken that player's
   body: the two exchange identities from there, and the other track is the ghost now.
3. Breaks. A track that ended (unseen for the tracker's max_lost_s) and one that started at most
   `offline_link_max_s` later, no farther away than a player runs at `offline_link_speed_mps`
   in between (and a metre), are one player when they look alike: tracklet stitching, the ends
   and starts in the buffer assigned to each other by least cost (Hungarian).

Memory holds offline_history_s of frames (their ids, positions and looks; the items only for
the offline_lag_s not yet given out), whatever the length of the log. Track ids come out as the
first tracklet of each player had them; a stitched one's own id is not used again.
"""

from __future__ import annotations

import itertools
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from sportcap.track.tracker import LOST, TrackerConfig, TrackState, log_intensity


@dataclass(eq=False)
class _Frame:
    stamp: int
    raw: np.ndarray    # (K,) the online tracker's ids
    out: np.ndarray    # (K,) the ids given out (changed by the pass while the frame is held)
    xy: np.ndarray     # (K, 2)
    look: np.ndarray   # (K, 3) log median intensities (all, head) and top of its detection (NaN: none)
    clean: np.ndarray  # (K,) bool: no other track within offline_clean_m
    seen: np.ndarray   # (K,) bool: detected this frame (not coasting)
    ghost: np.ndarray  # (K,) bool: a track without a body of its own (see Stitcher._haunt)
    pairs: np.ndarray  # (C, 2) rows of tracks in contact, (C,) their distance
    dist: np.ndarray
    item: object


class Stitcher:
    """Push each frame's reported tracks (with anything to carry along) in time order; get back,
    offline_lag_s later, each frame's item with the ids it is to have ({online id: offline id, or
    None for a ghost's frame withheld})."""

    EVERY = 5  # frames between decisions
    LOOK_POINTS = 10  # a sparser detection's top and intensity say little of who it is
    # What one player's looks drifting by their 99th-percentile step costs him (the sigmas are set
    # so, see TrackerConfig): how closely one track's look must fit another's to be his.
    DRIFT = 3.0
    HANDOVER_S = 1.0  # a neighbour's track undetected this long beside a ghost has lost its player to it
    GHOST_CLEAR_S = 0.5  # a ghost that stands clear of the others this long has a body again

    def __init__(self, config: TrackerConfig):
        self.cfg = config
        self._pushed = 0
        # The last offline_history_s of frames; the last _held of them not yet given out. Those
        # given out keep their ids but still show what each player looked like and whom he met.
        self._frames: deque[_Frame] = deque()
        self._held = 0
        self._map: dict[int, int] = {}  # online id -> offline id, for the frames to come
        self._decided: set[tuple[int, int, int]] = set()
        self._linked: set[int] = set()  # offline ids continued under another's
        # online id -> (stamp it was last reported, since when it stands clear or None), while a ghost
        self._ghosts: dict[int, tuple[int, int | None]] = {}
        self.swaps = self.takeovers = self.handovers = self.links = self.withheld = 0

    def push(self, stamp_ns: int, tracks: list[TrackState], item) -> list[tuple[object, dict[int, int | None]]]:
        raw = np.array([t.track_id for t in tracks], np.int64)
        xy = np.array([t.position[:2] for t in tracks], np.float64).reshape(-1, 2)
        look = np.column_stack([log_intensity(np.array([t.intensity for t in tracks], np.float64)),
                                log_intensity(np.array([t.head_intensity for t in tracks], np.float64)),
                                [t.top for t in tracks]]).reshape(-1, 3)
        look[[t.n_points < self.LOOK_POINTS for t in tracks]] = np.nan
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        out = np.array([self._map.setdefault(int(r), int(r)) for r in raw], np.int64)
        near = d < self.cfg.offline_contact_m
        pairs = np.argwhere(np.triu(near, 1))
        clean = ~(d < self.cfg.offline_clean_m).any(1)
        seen = np.array([t.state != LOST for t in tracks], bool)
        self._frames.append(_Frame(int(stamp_ns), raw, out, xy, look, clean, seen, np.zeros(len(raw), bool), pairs,
                                   d[pairs[:, 0], pairs[:, 1]], item))
        for r in list(self._ghosts):
            self._step(self._frames[-1], r)
        self._held += 1
        self._pushed += 1
        if self._pushed % self.EVERY == 0:  # nothing is urgent: the frames are held for seconds
            self._decide(force=False)
        return self._emit(int(stamp_ns) - round(self.cfg.offline_lag_s * 1e9))

    def flush(self) -> list[tuple[object, dict[int, int | None]]]:
        """The frames still held, decided with what there is."""
        self._decide(force=True)
        return self._emit(None)

    def _emit(self, before_ns: int | None) -> list[tuple[object, dict[int, int | None]]]:
        done = []
        while self._held and (before_ns is None or self._frames[-self._held].stamp < before_ns):
            f = self._frames[-self._held]
            hide = f.ghost & ~(f.clean & f.seen)
            self.withheld += int(hide.sum())
            done.append((f.item, {r: None if h else o for r, o, h in zip(f.raw.tolist(), f.out.tolist(), hide.tolist())}))
            f.item = None
            self._held -= 1
        keep, trimmed = round(self.cfg.offline_history_s * 1e9), False
        while len(self._frames) > self._held and self._frames[0].stamp < self._frames[-1].stamp - keep:
            self._frames.popleft()
            trimmed = True
        if trimmed:  # the spells that began before what is kept are forgotten, and the ghosts gone
            self._decided = {k for k in self._decided if k[2] < 0 or k[2] >= self._frames[0].stamp}
            self._ghosts = {r: v for r, v in self._ghosts.items() if v[0] >= self._frames[0].stamp}
        return done

    # --- decisions over the held frames ---------------------------------------------------------

    def _decide(self, force: bool) -> None:
        for _ in range(64):  # each change renames tracks in later frames: look again
            if not (self._swap(force) or self._takeover(force) or self._handover(force) or self._link(force)):
                return

    def _looks(self, ident: int, lo_ns: int, hi_ns: int, clean: bool = True) -> np.ndarray:
        """(3,) medians of log intensities (all, head) and top of offline id `ident` over clean
        frames (any, if not `clean`) in [lo_ns, hi_ns], NaN where fewer than 3 measurements."""
        rows = [f.look[(f.out == ident) & (f.clean | (not clean))] for f in self._frames if lo_ns <= f.stamp <= hi_ns]
        v = np.concatenate(rows) if rows else np.zeros((0, 3))
        ok = np.isfinite(v)
        return np.array([np.median(v[ok[:, k], k]) if ok[:, k].sum() >= 3 else np.nan for k in range(3)])

    def _past(self, ident: int, edge_ns: int) -> np.ndarray:
        """(3,) looks of `ident` over offline_window_s before edge_ns, each one missing there taken
        from as far back as offline_window_max_s."""
        look = self._looks(ident, edge_ns - round(self.cfg.offline_window_s * 1e9), edge_ns - 1)
        if np.isfinite(look).all():
            return look
        return np.where(np.isfinite(look), look,
                        self._looks(ident, edge_ns - round(self.cfg.offline_window_max_s * 1e9), edge_ns - 1))

    def _mismatch(self, a: np.ndarray, b: np.ndarray) -> float:
        """Chi-square between two (3,) looks (0 for a part either lacks)."""
        s = np.array([self.cfg.offline_intensity_sigma, self.cfg.offline_head_sigma, self.cfg.offline_height_sigma_m])
        r = (a - b) / (np.sqrt(2.0) * s)
        return float(np.nansum(r * r))

    def _swap(self, force: bool) -> bool:
        """Decide the earliest decidable spell of contact; True if it exchanged two ids."""
        frames = list(self._frames)
        if not frames:
            return False
        newest = frames[-1].stamp
        w = round(self.cfg.offline_window_s * 1e9)
        spells: dict[tuple[int, int], list[tuple[int, float]]] = {}
        for k, f in enumerate(frames):
            for (a, b), dist in zip(f.out[f.pairs].tolist(), f.dist.tolist()):
                spells.setdefault((min(a, b), max(a, b)), []).append((k, dist))
        for (a, b), hits in sorted(spells.items(), key=lambda kv: kv[1][0][0]):
            for spell in _runs(hits, gap=3):
                k0, k1 = spell[0][0], spell[-1][0]
                key = (a, b, frames[k0].stamp)
                if key in self._decided:
                    continue
                if frames[k1].stamp + w > newest and not force:  # decided once its after-window is in
                    continue
                self._decided.add(key)
                t0, t1 = frames[k0].stamp, frames[k1].stamp
                before = [self._past(x, t0) for x in (a, b)]
                after = [self._looks(x, t1 + 1, t1 + w) for x in (a, b)]
                # Only what all four windows show: a look one lacks counted zero for either
                # hypothesis and handed the decision to the others. Where one track shows none
                # after (lost, or never clear of a heap), the other's after-look is told against
                # both before-looks (each hypothesis keeps one term) and must fit one of them as
                # closely as one player's looks drift.
                fin = np.isfinite(np.array(before + after))
                known = fin.all(0)
                single = not known.any()
                if single:
                    before = self._reach_back((a, b), before, after, t0)
                    fin = np.isfinite(np.array(before + after))
                    known = fin[:2].all(0) & fin[2:].any(0)
                if not known.any():
                    continue
                before, after = ([np.where(known, v, np.nan) for v in looks] for looks in (before, after))
                keep = self._mismatch(before[0], after[0]) + self._mismatch(before[1], after[1])
                swap = self._mismatch(before[0], after[1]) + self._mismatch(before[1], after[0])
                # Exchanged only when the exchange fits too: where neither does, a third player
                # was in it (a track handed from one to another to a third), not a pair swap; told
                # from one after-look, only when no third track in contact could be the one it shows.
                fit = self.DRIFT if single else self.cfg.offline_swap_fit
                if keep - swap > self.cfg.offline_margin and swap <= fit and not (
                        single and self._third(frames[k0:k1 + 1], (a, b), t0, known, after, swap)):
                    self._rename(min(spell, key=lambda h: h[1])[0], {a: b, b: a})
                    self.swaps += 1
                    return True
        return False

    def _reach_back(self, pair: tuple[int, int], before: list[np.ndarray], after: list[np.ndarray],
                    t0: int) -> list[np.ndarray]:
        """The pair's past looks, the one missing taken from every frame kept where one track
        alone shows a look after the spell and it contradicts its own past (by more than
        offline_swap_fit) while the other showed none over offline_window_max_s: a player seen
        with a few points for long (in the goal mouth, behind a heap) may be the one whose look
        the first track now shows."""
        shows = [bool(np.isfinite(v).any()) for v in after]
        had = [bool(np.isfinite(v).any()) for v in before]
        if shows.count(True) != 1:
            return before
        i = shows.index(True)
        j = 1 - i
        if not had[i] or had[j] or self._mismatch(before[i], after[i]) <= self.cfg.offline_swap_fit:
            return before
        out = list(before)
        out[j] = self._looks(pair[j], t0 - round(self.cfg.offline_history_s * 1e9), t0 - 1)
        return out

    def _third(self, spell: list[_Frame], pair: tuple[int, int], t0: int, known: np.ndarray,
               after: list[np.ndarray], swap: float) -> bool:
        """Whether a third track in contact with the pair during the spell may be the one whose
        look the pair's single after-look shows: its past unknown, or within offline_margin of
        the exchange's fit."""
        seen = after[0] if np.isfinite(after[0]).any() else after[1]
        others = {o for f in spell for row in f.out[f.pairs].tolist() if set(row) & set(pair) for o in row} - set(pair)
        for c in sorted(others):
            past = np.where(known, self._past(c, t0), np.nan)
            if not np.isfinite(past[known]).all() or self._mismatch(past, seen) <= swap + self.cfg.offline_margin:
                return True
        return False

    def _takeover(self, force: bool) -> bool:
        """Give a newborn track the identity of the one it took over from; True if any."""
        frames = list(self._frames)
        if not frames:
            return False
        cfg = self.cfg
        newest = frames[-1].stamp
        w = round(cfg.offline_window_s * 1e9)
        born: dict[int, int] = {}
        for k, f in enumerate(frames):
            for o in f.out.tolist():
                born.setdefault(o, k)
        for s, k0 in sorted(born.items(), key=lambda kv: kv[1]):
            ts = frames[k0].stamp
            if k0 == 0 or (0, s, ts) in self._decided or (ts + w > newest and not force):
                continue
            self._decided.add((0, s, ts))
            at = frames[k0].xy[frames[k0].out == s][0]
            near = {o for f in frames[:k0 + 1] if f.stamp >= ts - w
                    for o, p in zip(f.out.tolist(), f.xy) if o != s and np.linalg.norm(p - at) < cfg.offline_takeover_m}
            best, gain = None, cfg.offline_margin
            for t in sorted(near):
                before, mine, after = self._past(t, ts), self._looks(s, ts, ts + w), self._looks(t, ts + 1, ts + w)
                if not np.isfinite(after).any():  # never clear of the neighbour it shadows
                    after = self._looks(t, ts + 1, ts + w, clean=False)
                known = np.isfinite(np.array([before, mine, after])).all(0)
                if not known.any():
                    continue
                before, mine, after = (np.where(known, v, np.nan) for v in (before, mine, after))
                keep, take = self._mismatch(before, after), self._mismatch(before, mine)
                if keep - take > gain and take <= self.DRIFT:
                    best, gain = t, keep - take
            if best is not None:
                old = next((int(r) for f in frames[k0:] for r, o in zip(f.raw, f.out) if o == best), None)
                self._rename(k0, {best: s, s: best})
                if old is not None:  # the old track goes on without a body of its own
                    self._haunt(old, k0, True)
                self.takeovers += 1
                return True
        return False

    def _handover(self, force: bool) -> bool:
        """Give a ghost the identity of the track beside it that lost its player to it; True if any.

        A ghost lives on a part of a neighbour's cluster. When the neighbour's track goes undetected
        for HANDOVER_S (its last detection within offline_contact_m of the ghost's) while the ghost
        goes on detected, the ghost has taken the neighbour's body: the two exchange identities
        from there, and the neighbour's track is the ghost now."""
        frames = list(self._frames)
        first = len(frames) - self._held
        newest = frames[-1].stamp if frames else 0
        span = round(self.HANDOVER_S * 1e9)
        for k in range(max(first, 1), len(frames)):
            f, prev = frames[k], frames[k - 1]
            if f.stamp + span > newest and not force:
                return False
            ghosts = np.flatnonzero(f.ghost & f.seen)
            if not len(ghosts):
                continue
            # online ids detected in the HANDOVER_S from this frame on
            window = itertools.takewhile(lambda h, until=f.stamp + span: h.stamp <= until, itertools.islice(frames, k, None))
            detected = {int(r) for h in window for r in h.raw[h.seen]}
            for g in ghosts:
                at = prev.xy[prev.raw == f.raw[g]]
                if not len(at):
                    continue
                dist = np.linalg.norm(prev.xy - at[0], axis=1)
                near = np.flatnonzero(prev.seen & ~prev.ghost & (dist < self.cfg.offline_contact_m))
                # the nearest neighbour whose track lost its player to the ghost
                b = next((b for b in near[np.argsort(dist[near])] if int(prev.raw[b]) not in detected), None)
                if b is not None:
                    self._rename(k, {int(f.out[g]): int(prev.out[b]), int(prev.out[b]): int(f.out[g])})
                    self._haunt(int(f.raw[g]), k, False)
                    self._haunt(int(prev.raw[b]), k, True)
                    self.handovers += 1
                    return True
        return False

    def _link(self, force: bool) -> bool:
        """Stitch ended tracks to later-started ones; True if any."""
        frames = list(self._frames)[len(self._frames) - self._held:]
        if not frames:
            return False
        cfg = self.cfg
        newest = frames[-1].stamp
        w = round(cfg.offline_window_s * 1e9)
        first: dict[int, tuple[int, np.ndarray]] = {}
        last: dict[int, tuple[int, np.ndarray]] = {}
        for f in frames:
            for o, p in zip(f.out.tolist(), f.xy):
                first.setdefault(o, (f.stamp, p))
                last[o] = (f.stamp, p)
        ended = [o for o, (t, _) in last.items() if t < newest - cfg.max_lost_s * 1e9 or force]
        started = [o for o, (t, _) in first.items() if t > frames[0].stamp and o not in self._linked
                   and (t + w <= newest or force)]
        cost = np.full((len(ended), len(started)), np.inf)
        for i, e in enumerate(ended):
            te, pe = last[e]
            look_e = self._looks(e, te - w, te)
            for j, s in enumerate(started):
                ts, ps = first[s]
                gap = (ts - te) * 1e-9
                if not 0 < gap <= cfg.offline_link_max_s or (e, s, -1) in self._decided:
                    continue
                reach = 1.0 + cfg.offline_link_speed_mps * gap
                d = float(np.linalg.norm(ps - pe))
                if d <= reach:
                    cost[i, j] = (d / reach) ** 2 + self._mismatch(look_e, self._looks(s, ts, ts + w))
        ok = np.isfinite(cost) & (cost <= cfg.offline_margin)
        if not ok.any():
            return False
        rows, cols = linear_sum_assignment(np.where(ok, cost, 1e9))
        pairs = [(ended[r], started[c]) for r, c in zip(rows, cols) if ok[r, c]]
        for e, s in pairs:
            self._rename(0, {s: e})
            self._linked.add(s)
            self.links += 1
        for i, e in enumerate(ended):  # a pair looked at once is not looked at again
            for j, s in enumerate(started):
                if np.isfinite(cost[i, j]):
                    self._decided.add((e, s, -1))
        return bool(pairs)

    def _haunt(self, raw: int, start: int, on: bool) -> None:
        """Online track `raw` a ghost (`on`) or not from frame `start` of those kept (or the first
        held, if later) on, and in the frames to come. A ghost's frames are not given out except
        where it stands clear of the others, detected: a track with no body of its own rides on a
        part of a neighbour's cluster (a false positive beside him). It is a ghost no more once it
        has stood clear for GHOST_CLEAR_S: it has a body again."""
        self._ghosts.pop(raw, None)
        if on:
            self._ghosts[raw] = (0, None)
        for f in list(self._frames)[max(start, len(self._frames) - self._held):]:
            f.ghost = np.where(f.raw == raw, False, f.ghost)
            self._step(f, raw)

    def _step(self, f: _Frame, raw: int) -> None:
        """Frame f's ghost flag of online track `raw`, and whether it has stood clear long enough."""
        if raw not in self._ghosts or raw not in f.raw:
            return
        i = np.flatnonzero(f.raw == raw)[0]
        since = self._ghosts[raw][1]
        since = (f.stamp if since is None else since) if f.clean[i] and f.seen[i] else None
        if since is not None and f.stamp - since >= self.GHOST_CLEAR_S * 1e9:
            del self._ghosts[raw]
        else:
            f.ghost[i] = True
            self._ghosts[raw] = (f.stamp, since)

    def _rename(self, start: int, rename: dict[int, int]) -> None:
        """Offline ids renamed from frame `start` of those kept (or the first held, if later) on,
        and in the frames to come."""
        for f in list(self._frames)[max(start, len(self._frames) - self._held):]:
            f.out = np.array([rename.get(int(o), int(o)) for o in f.out], np.int64)
        self._map = {r: rename.get(o, o) for r, o in self._map.items()}


def _runs(hits: list[tuple[int, float]], gap: int) -> list[list[tuple[int, float]]]:
    """(frame, distance) hits in frame order split where more than `gap` frames pass without one."""
    out: list[list[tuple[int, float]]] = []
    for h in hits:
        if out and h[0] - out[-1][-1][0] <= gap:
            out[-1].append(h)
        else:
            out.append([h])
    return out


def relabel(result, points: dict | None, mapping: dict[int, int | None]):
    """A FrameResult (before body capture) and its {track id: points} with the tracks renamed by
    `mapping` ({online id: offline id, or None: withheld}), its rows in the new ids' order; a
    withheld track's row and points are dropped (its points belong to no track)."""
    import dataclasses

    if all(k == v for k, v in mapping.items()):
        return result, points
    def new_id(i):
        return mapping.get(int(i), int(i))

    kept = np.array([new_id(i) is not None for i in result.track_ids], bool)
    new = np.array([new_id(i) for i in result.track_ids[kept]], np.int64)
    by_id = np.argsort(new, kind="stable")
    order = np.flatnonzero(kept)[by_id]
    owner = {i: -1 if o is None else o for i, o in mapping.items()}
    point_track = np.array([owner.get(int(i), int(i)) if i >= 0 else -1 for i in result.point_track], np.int32)
    rows = {k: getattr(result, k)[order] for k in ("position", "velocity", "size", "n_points", "confidence")}
    out = dataclasses.replace(result, track_ids=new[by_id], point_track=point_track, **rows)
    if points is not None:
        points = {new_id(k): v for k, v in points.items() if new_id(k) is not None}
    return out, points
