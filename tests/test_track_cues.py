"""Tracker cues beyond a frame's position: each detection's own observation time, the players'
heights, and one runner seen twice in a frame by unsynchronised sensors."""

import numpy as np

from sportcap.records import Detections
from sportcap.track import Tracker, TrackerConfig

STEP_NS = 100_000_000  # 10 Hz


def detections(stamp_ns, xy, height, time_ns=None, n_points=60):
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    d = len(xy)
    return Detections(stamp_ns, np.column_stack([xy, np.broadcast_to(height, d)]), np.tile([0.5, 0.4, 1.8], (d, 1)),
                      np.full(d, n_points), np.full(d, 0.95), time_ns)


def runner(times_s):
    """(T, 2) positions at (T,) seconds of a player running at 8 m/s along x."""
    return np.column_stack([8.0 * times_s, np.zeros_like(times_s)])


def test_detections_are_filtered_at_their_own_time():
    # Sensors see the runner up to 80 ms before or after the frame's stamp: at 8 m/s, 0.64 m off.
    offset_ns = np.tile([-80_000_000, 60_000_000, 0, 80_000_000, -40_000_000], 8)
    ids = {True: set(), False: set()}
    err = []
    for own in (True, False):
        trk = Tracker()
        for k, off in enumerate(offset_ns):
            stamp = k * STEP_NS
            seen = runner(np.array([(stamp + off) * 1e-9]))
            out = trk.update(detections(stamp, seen, 1.8, np.array([stamp + off]) if own else None))
            ids[own] |= {s.track_id for s in out}
            if own and k >= 5:  # reported at the frame's stamp: where the runner was then
                err.append(np.linalg.norm(out[0].position[:2] - runner(np.array([stamp * 1e-9]))[0]))
    assert ids[True] == {1} and max(err) < 0.05, (ids, max(err))
    assert len(ids[False]) > 1  # taken as seen at the stamp, the jumps back and forth lose him


def test_a_runner_seen_twice_in_a_frame_is_one_track():
    ids = set()
    trk = Tracker()
    for k in range(40):
        stamp = k * STEP_NS
        # one sensor's sweep at first, then two sensors' sweeps 155 ms apart: two clusters 1.2 m apart
        t = np.array([stamp - 75_000_000, stamp + 80_000_000][:1 if k < 5 else 2])
        out = trk.update(detections(stamp, runner(t * 1e-9), 1.8, t))
        ids |= {s.track_id for s in out}
    assert ids == {1}
    # Two players side by side seen at one instant are two.
    trk = Tracker()
    for k in range(5):
        out = trk.update(detections(k * STEP_NS, [[0.0, 0.0], [0.6, 0.0]], 1.8))
    assert [s.track_id for s in out] == [1, 2]


def jostle(seed, frames=300):
    """Two players in contact, 0.5 m apart, moving together and turning about each other, their
    centres measured with 0.12 m noise: (frames, 2, 2) truth and the per-frame Detections
    (player 0 is 1.55 m tall, player 1 1.85 m)."""
    rng = np.random.default_rng(seed)
    centre = np.cumsum(rng.normal(0, 0.03, (frames, 2)), 0)
    angle = np.cumsum(rng.normal(0, 0.2, frames))
    half = 0.25 * np.column_stack([np.cos(angle), np.sin(angle)])
    truth = np.stack([centre - half, centre + half], 1)
    frames_ = []
    for k in range(frames):
        seen = truth[k] + rng.normal(0, 0.12, (2, 2))
        order = rng.permutation(2)
        frames_.append(detections(k * STEP_NS, seen[order], np.array([1.55, 1.85])[order] + rng.normal(0, 0.05, 2)))
    return truth, frames_


def switches(tracker, truth, frames):
    """Frames in which the track nearest player 0 changes id."""
    last, n = None, 0
    for k, det in enumerate(frames):
        out = tracker.update(det)
        if len(out) < 2:
            continue
        near = min(out, key=lambda s: np.linalg.norm(s.position[:2] - truth[k, 0])).track_id
        n += last is not None and near != last
        last = near
    return n


def test_height_tells_apart_players_in_contact():
    total = {True: 0, False: 0}
    for seed in range(8):
        truth, frames = jostle(seed)
        total[True] += switches(Tracker(), truth, frames)
        total[False] += switches(Tracker(TrackerConfig(height_chi2_cap=0.0)), truth, frames)  # position only
    assert total[True] <= 2 and total[False] >= 10, total


def contact_frame(stamp_ns, a, b):
    """Detections of two players in contact, each (x, y, top, n_points, confidence)."""
    rows = np.array([a, b], np.float64)
    return Detections(stamp_ns, np.column_stack([rows[:, :2], rows[:, 2]]), np.tile([0.5, 0.4, 1.6], (2, 1)),
                      rows[:, 3].astype(np.int64), rows[:, 4])


def test_a_track_keeps_its_own_detection_just_below_high_thresh():
    # Regression (corner seed 101, frame 126): a short player (1.45 m) at x = 0 and a tall one
    # (1.80 m) at x = 0.5, both seen by a handful of points. One frame the short one's cluster has
    # 4 points (confidence 0.45, low) and the tall one's 5 (0.55, high) but lost his head, so its
    # top is the short one's height. Matching high-confidence detections first gave it to the short
    # player's track and the leftover low one to the tall player's: a swap.
    trk = Tracker()
    for k in range(10):
        out = trk.update(contact_frame(k * STEP_NS, (0.0, 0.0, 1.45, 20, 0.95), (0.5, 0.0, 1.80, 20, 0.95)))
    assert [s.track_id for s in out] == [1, 2]
    out = trk.update(contact_frame(10 * STEP_NS, (0.05, 0.0, 1.45, 4, 0.45), (0.30, 0.0, 1.45, 5, 0.55)))
    assert {s.track_id: s.detection for s in out} == {1: 0, 2: 1}


def test_confidence_weighs_in_association():
    # A track at the origin; its player's confident detection 0.15 m off and a low-confidence
    # blob (clutter, confidence 0.12) 0.05 m off. By position alone the track takes the blob.
    def frame(k):
        return Detections(k * STEP_NS, np.array([[0.15, 0.0, 1.8], [0.05, 0.0, 1.8]]), np.tile([0.5, 0.4, 1.8], (2, 1)),
                          np.array([40, 40]), np.array([0.95, 0.12]))
    taken = {}
    for weight in (TrackerConfig().confidence_weight, 0.0):
        trk = Tracker(TrackerConfig(confidence_weight=weight))
        for k in range(5):
            trk.update(detections(k * STEP_NS, [[0.0, 0.0]], 1.8))
        taken[weight] = [s.detection for s in trk.update(frame(5))]
    assert taken == {3.0: [0], 0.0: [1]}


def test_a_fragment_beside_a_tracked_player_starts_no_track():
    # Regression (corner seed 101, frames 185 and 468): the head-peak split cut a runner's striding
    # leg, or a standing player's arm held out, into a second cluster 0.3-0.4 m from his, seen at
    # the same instant; it became a second track, which then took the player over.
    trk = Tracker()
    for k in range(40):
        stamp = k * STEP_NS
        x = runner(np.array([stamp * 1e-9]))
        seen = np.vstack([x + [0.1, 0.0], x + [-0.25, 0.0]]) if 10 <= k < 16 else x  # in two for six frames
        out = trk.update(detections(stamp, seen, 1.8, np.full(len(seen), stamp)))
        assert [s.track_id for s in out] in ([], [1]), k
    # A player who shows up farther away is a new track.
    for k in range(40, 45):
        x = runner(np.array([k * STEP_NS * 1e-9]))
        out = trk.update(detections(k * STEP_NS, np.vstack([x, x + [0.0, 0.8]]), 1.8))
    assert [s.track_id for s in out] == [1, 2]


def test_a_fragment_feeds_no_tentative_track():
    # Regression (held-out session seed 201, frames 65-77): a player reaching overhead was split
    # at his raised hand into two clusters 0.52-0.68 m apart for three frames. The first piece was
    # just far enough to start a tentative track, the next two confirmed it (a fragment fed it),
    # and the ghost then took the player over: an ID switch and ten false positives.
    trk = Tracker()
    away = {10: 0.56, 11: 0.52, 12: 0.68, 18: 0.57, 19: 0.51, 21: 0.54, 22: 0.39}  # fragment distance, m
    for k in range(30):
        stamp = k * STEP_NS
        x = np.array([[1.0 + 0.05 * k, 2.0]])
        seen = np.vstack([x, x + [away[k] * 0.8, away[k] * 0.6]]) if k in away else x
        out = trk.update(detections(stamp, seen, 1.8, np.full(len(seen), stamp)))
        assert [s.track_id for s in out] in ([], [1]), k
        if out and k in away and away[k] < 0.55:  # the piece is his: its points go to his body capture
            assert out[0].detection == 0 and out[0].fragments == (1,) and out[0].clusters == (0, 1), k
        elif out:
            assert out[0].fragments == (), k
    # Apart by more than birth_min_sep_m for three frames, a second player is a track.
    for k in range(30, 34):
        x = np.array([[1.0 + 0.05 * k, 2.0]])
        out = trk.update(detections(k * STEP_NS, np.vstack([x, x + [0.0, 0.7]]), 1.8))
    assert len(out) == 2 and out[0].track_id == 1


def test_a_lost_track_competes_with_active_ones():
    # Regression (corner seed 101, frame 109): a short runner passes a tall standing player, hidden
    # behind him for two frames, and turns. He reappears 0.24 m from the standing player's track and
    # 0.47 m from his own lost track's prediction, while the standing player's cluster, half hidden,
    # has lost its head. Matching active tracks first gave the runner's detection to the standing
    # player's track and the leftover to the runner's: a swap.
    def frame(k, rows):
        rows = np.array(rows, np.float64).reshape(-1, 5)
        return Detections(k * STEP_NS, rows[:, :3], np.tile([0.5, 0.4, 1.6], (len(rows), 1)),
                          rows[:, 3].astype(np.int64), rows[:, 4])
    trk = Tracker(TrackerConfig(report_lost_s=0.0))
    for k in range(10):
        runner_row = [(0.1 + 0.2 * (k - 10), 0.25, 1.45, 30, 0.99)] if k < 8 else []
        out = trk.update(frame(k, [(0.0, 0.0, 1.80, 40, 0.99)] + runner_row))
    assert [(s.track_id, s.state) for s in out] == [(1, "confirmed")]
    out = trk.update(frame(10, [(0.1, -0.22, 1.45, 30, 0.99), (0.1, 0.28, 1.15, 12, 0.8)]))
    assert {s.track_id: s.detection for s in out} == {1: 1, 2: 0}
