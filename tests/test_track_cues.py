"""Tracker cues beyond a frame's position: each detection's own observation time, the players'
heights, and one runner seen twice in a frame by unsynchronised sensors."""

import numpy as np

from sportcap.track import Detections, Tracker, TrackerConfig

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
