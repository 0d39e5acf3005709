"""Ground-plane player tracker: Kalman step against hand computation, association, life cycle,
synthetic football scenes scored with sportcap.evaluate, and the naive baseline."""

import numpy as np
import pytest

from sportcap.errors import ConfigError
from sportcap.evaluate import TrackSet, evaluate
from sportcap.pipeline import PipelineConfig
from sportcap.records import Detections
from sportcap.track import Tracker, TrackerConfig, kalman
from sportcap.track.baseline import BaselineTracker, dbscan_detections
from sportcap.track.tracker import assign, decayed_time, gated_cost, height_cost, keep_apart

STEP_NS = 100_000_000  # 10 Hz


def frame(stamp_ns, xy, conf=None, n_points=None, height=1.8):
    """Detections at (D, 2) ground positions, players' height and size."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    d = len(xy)
    return Detections(stamp_ns, np.column_stack([xy, np.full(d, height)]), np.tile([0.5, 0.4, 1.8], (d, 1)),
                      np.full(d, 100) if n_points is None else n_points, np.full(d, 0.9) if conf is None else conf)


def run(tracker, frames):
    """Per frame: (n,) ids and (n, 3) positions of the reported tracks."""
    ids, pos = [], []
    for det in frames:
        out = tracker.update(det)
        ids.append(np.array([s.track_id for s in out], np.int64))
        pos.append(np.array([s.position for s in out]).reshape(-1, 3))
    return ids, pos


def score(truth, frames, tracker):
    """evaluate() of a tracker's output against (K, N, 2) truth positions (all players, every frame)."""
    k, n, _ = truth.shape
    stamps = np.array([f.stamp_ns for f in frames], np.int64)
    gt = TrackSet(stamps, [np.arange(n, dtype=np.int64)] * k,
                  [np.column_stack([truth[i], np.full(n, 1.8)]) for i in range(k)], "points")
    ids, pos = run(tracker, frames)
    return evaluate(gt, TrackSet(stamps, ids, pos, "points"))


def football_paths(rng, n=22, frames=300):
    """(frames, n, 2) positions and velocities of players on a 105 x 68 m pitch at 10 Hz.

    Each player picks a new intended velocity about every 2 s (mostly walking and jogging, some
    sprints up to 9 m/s; back inward near the lines) and reaches it at up to 4.5 m/s^2.
    """
    dt = STEP_NS * 1e-9
    pos = rng.uniform([-45, -28], [45, 28], (n, 2))
    vel, target = np.zeros((n, 2)), np.zeros((n, 2))
    out_p, out_v = np.zeros((frames, n, 2)), np.zeros((frames, n, 2))
    for k in range(frames):
        speed = rng.choice([1.0, 3.0, 5.5, 8.0], n, p=[0.35, 0.35, 0.2, 0.1]) + rng.uniform(-1, 1, n)
        heading = rng.uniform(0, 2 * np.pi, n)
        new = speed[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
        edge = (np.abs(pos[:, 0]) > 48) | (np.abs(pos[:, 1]) > 31)
        new[edge] = -pos[edge] / np.linalg.norm(pos[edge], axis=1, keepdims=True) * speed[edge, None]
        renew = edge | (rng.random(n) < dt / 2.0)
        target[renew] = new[renew]
        acc = (target - vel) / dt
        acc *= np.minimum(1.0, 4.5 / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-9))
        vel = vel + acc * dt
        vel *= np.minimum(1.0, 9.0 / np.maximum(np.linalg.norm(vel, axis=1, keepdims=True), 1e-9))
        pos = pos + vel * dt
        out_p[k], out_v[k] = pos, vel
    return out_p, out_v


def noisy_detections(rng, truth, hidden, noise=0.1, miss=0.03, fp_rate=0.02):
    """Per frame Detections of (K, N, 2) truth: noise (m per axis), random misses, false positives
    (fp_rate per player, anywhere on the pitch, mostly low confidence), nothing where (K, N) hidden.
    One true detection in ten has a low confidence (a partly hidden player)."""
    out = []
    for k in range(truth.shape[0]):
        keep = ~hidden[k] & (rng.random(truth.shape[1]) >= miss)
        m, f = int(keep.sum()), rng.poisson(fp_rate * truth.shape[1])
        xy = np.vstack([truth[k, keep] + rng.normal(0, noise, (m, 2)), rng.uniform([-50, -32], [50, 32], (f, 2))])
        conf = np.concatenate([np.where(rng.random(m) < 0.1, rng.uniform(0.2, 0.5, m), rng.uniform(0.6, 1.0, m)),
                               rng.uniform(0.1, 0.7, f)])
        npts = np.concatenate([rng.integers(20, 200, m), rng.integers(3, 30, f)])
        order = rng.permutation(m + f)
        out.append(frame(k * STEP_NS, xy[order], conf[order], npts[order]))
    return out


@pytest.fixture(scope="module")
def football():
    """22 players, 300 frames, four single-player occlusions of 1.5-2.0 s: (truth, frames, occlusions)."""
    rng = np.random.default_rng(1)
    truth, _ = football_paths(rng)
    hidden = np.zeros(truth.shape[:2], bool)
    occlusions = [(int(p), int(s), int(n)) for p, s, n in
                  zip(rng.choice(22, 4, replace=False), [50, 110, 170, 230], rng.integers(15, 21, 4))]
    for p, s, n in occlusions:
        hidden[s:s + n, p] = True
    return truth, noisy_detections(rng, truth, hidden), occlusions


# --- Kalman filter ---------------------------------------------------------------------------------

def test_kalman_step_matches_hand_computation():
    dt, sigma_a, r0, sv = 0.2, 4.0, 0.0144, 5.0
    f = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    # White acceleration held over dt: per axis sigma_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]].
    q = np.array([[0.0064, 0, 0.064, 0], [0, 0.0064, 0, 0.064], [0.064, 0, 0.64, 0], [0, 0.064, 0, 0.64]])
    h = np.array([[1, 0, 0, 0], [0, 1, 0, 0.0]])
    p0 = np.diag([r0, r0, sv**2, sv**2])
    x0 = np.array([1.0, 2.0, 0.0, 0.0])
    assert np.allclose(kalman.transition(dt), f, rtol=0, atol=1e-15)
    assert np.allclose(kalman.process_noise(dt, sigma_a), q, rtol=0, atol=1e-12)

    kf = kalman.new_ground_filter(x0[:2], r0, sv)
    assert np.allclose(kf.P, p0, rtol=0, atol=0)
    kalman.predict_ground(kf, kalman.transition(dt), kalman.process_noise(dt, sigma_a))
    xp, pp = f @ x0, f @ p0 @ f.T + q
    assert pp[0, 0] == pytest.approx(0.0144 + 0.04 * 25 + 0.0064, abs=1e-12)  # 1.0208
    assert pp[0, 2] == pytest.approx(0.2 * 25 + 0.064, abs=1e-12)
    assert np.allclose(kf.x[:, 0], xp, rtol=0, atol=1e-9) and np.allclose(kf.P, pp, rtol=0, atol=1e-9)

    z, r = np.array([1.3, 1.9]), 0.02 * np.eye(2)
    s = h @ pp @ h.T + r
    k = pp @ h.T @ np.linalg.inv(s)
    x1, p1 = xp + k @ (z - h @ xp), (np.eye(4) - k @ h) @ pp
    kalman.update_ground(kf, z, 0.02)
    assert np.allclose(kf.x[:, 0], x1, rtol=0, atol=1e-9)
    assert np.allclose(kf.P, p1, rtol=0, atol=1e-9)
    # Per axis by hand: gain on x = 1.0208 / 1.0408, on vx = 5.064 / 1.0408.
    assert kf.x[0, 0] == pytest.approx(1.0 + 0.3 * 1.0208 / 1.0408, abs=1e-9)
    assert kf.x[2, 0] == pytest.approx(0.3 * 5.064 / 1.0408, abs=1e-9)

    xs, ps = kalman.predicted(kf.x[:, 0][None], kf.P[None], 0.1, sigma_a)
    f1 = kalman.transition(0.1)
    assert np.allclose(xs[0], f1 @ x1, atol=1e-12)
    assert np.allclose(ps[0], f1 @ p1 @ f1.T + kalman.process_noise(0.1, sigma_a), atol=1e-12)


def test_height_filter_and_measurement_noise():
    kf = kalman.new_height_filter(1.8, 0.1)
    kalman.predict_height(kf, 0.5, 1.0)
    assert kf.P[0, 0] == pytest.approx(0.01 + 0.5, abs=1e-12)
    kalman.update_height(kf, 2.3)
    gain = 0.51 / 0.52
    assert kf.x[0, 0] == pytest.approx(1.8 + gain * 0.5, abs=1e-9)
    assert kf.P[0, 0] == pytest.approx((1 - gain) * 0.51, abs=1e-9)
    # Full sigma at the reference count and above; variance grows as ref / n below it.
    assert np.allclose(kalman.measurement_var(np.array([200, 20, 5, 0]), 0.12, 20.0),
                       0.0144 * np.array([1, 1, 4, 20]), rtol=1e-12)


def test_gated_cost_and_assignment():
    rng = np.random.default_rng(0)
    mean = rng.normal(0, 2, (4, 5, 2))  # each track predicted to each detection's own time
    a = rng.normal(0, 0.3, (4, 5, 2, 2))
    cov = a @ a.swapaxes(-1, -2) + 0.05 * np.eye(2)
    z, r2 = rng.normal(0, 2, (5, 2)), rng.uniform(0.01, 0.05, 5)
    gate = np.array([2.5, 2.5, 1.0, 10.0])
    cost = gated_cost(mean, cov, gate, z, r2, 9.21)
    for i in range(4):
        for j in range(5):
            s = cov[i, j] + r2[j] * np.eye(2)
            d = z[j] - mean[i, j]
            m2 = d @ np.linalg.inv(s) @ d
            inside = m2 <= 9.21 and np.linalg.norm(d) <= gate[i]
            expect = m2 + np.log(np.linalg.det(s)) if inside else np.inf
            assert cost[i, j] == pytest.approx(expect, rel=1e-9)
    # Height: Gaussian NLL with the squared standardised difference capped.
    h, hv, top, hr2 = np.array([[1.8, 1.8], [1.5, 1.5]]), np.full((2, 2), 0.01), np.array([1.8, 2.5]), np.array([0.01, 0.01])
    hc = height_cost(h, hv, top, hr2, 9.0)
    assert hc[0, 0] == pytest.approx(np.log(0.02)) and hc[1, 0] == pytest.approx(0.09 / 0.02 + np.log(0.02))
    assert hc[0, 1] == hc[1, 1] == pytest.approx(9.0 + np.log(0.02))  # both far off: capped alike
    # Assignment keeps as many allowed pairs as possible, never a forbidden one.
    c = np.array([[1.0, 2.0], [np.inf, 0.5], [np.inf, np.inf]])
    rows, cols = assign(c)
    assert rows.tolist() == [0, 1] and cols.tolist() == [0, 1]
    rows, cols = assign(np.array([[1.0, 8.0], [2.0, np.inf]]))  # two pairs beat the single cheapest
    assert rows.tolist() == [0, 1] and cols.tolist() == [1, 0]
    assert assign(np.full((2, 3), np.inf))[0].size == 0


# --- Tracker behaviour ----------------------------------------------------------------------------

def test_football_identities_through_occlusions(football):
    truth, frames, occlusions = football
    assert all(15 <= n <= 20 for _, _, n in occlusions)
    r = score(truth, frames, Tracker(TrackerConfig(report_lost_s=0.3)))
    assert r["idf1"] >= 0.95, r["idf1"]
    assert r["mota"] >= 0.95, r["mota"]
    assert r["num_switches"] <= 2, r["num_switches"]
    assert r["motp"] < 0.15  # metres

    # Only matched tracks reported: the random misses become false negatives, ids are the same.
    plain = score(truth, frames, Tracker(TrackerConfig(report_lost_s=0.0)))
    assert plain["num_misses"] > r["num_misses"] and plain["num_switches"] <= 2

    base = score(truth, frames, BaselineTracker())
    assert base["idf1"] < r["idf1"] - 0.3, (base["idf1"], r["idf1"])
    assert base["num_switches"] > 50


def test_deterministic(football):
    _, frames, _ = football
    t1, t2 = Tracker(), Tracker()
    a = [[(s.track_id, s.position.tobytes(), s.velocity.tobytes(), s.state) for s in t1.update(f)] for f in frames]
    b = [[(s.track_id, s.position.tobytes(), s.velocity.tobytes(), s.state) for s in t2.update(f)] for f in frames]
    assert a == b


def crossing(rng, speed=6.0, offset=0.5, frames=60):
    """Two players running at each other along x, passing offset metres apart at frame frames/2."""
    t = (np.arange(frames) - frames / 2) * STEP_NS * 1e-9
    a = np.column_stack([speed * t, np.zeros(frames)])
    b = np.column_stack([-speed * t, np.full(frames, offset)])
    truth = np.stack([a, b], axis=1)
    return truth, [frame(k * STEP_NS, truth[k] + rng.normal(0, 0.1, (2, 2))) for k in range(frames)]


def test_crossing_players_keep_identities():
    baseline_switches = 0
    for seed in range(10):
        truth, frames = crossing(np.random.default_rng(seed))
        r = score(truth, frames, Tracker())
        assert r["num_switches"] == 0 and r["num_unique_objects"] == 2, seed
        ids = {i for f in run(Tracker(), frames)[0] for i in f}
        assert ids == {1, 2}
        baseline_switches += score(truth, frames, BaselineTracker())["num_switches"]
    assert baseline_switches > 0  # no motion model: frame-to-frame matching swaps them


def head_on(rng, frames=50, noise=0.05):
    """A runner at 3 m/s meets a team-mate walking at 1 m/s head on, 0.1 m off his line, slows to
    1 m/s within 0.5 m of him, and they squeeze past each other: bodies closer than 0.35 m are
    pushed apart along the line between them, half each (as the simulator does)."""
    a, b, va = np.array([3.0, 0.05]), np.array([-1.0, -0.05]), 3.0
    truth = []
    for _ in range(frames):
        a, b = a - [0.1 * va, 0.0], b + [0.1, 0.0]
        d = a - b
        dist = np.linalg.norm(d)
        va = 1.0 if dist < 0.5 else va
        if dist < 0.35:
            a, b = a + 0.5 * (0.35 - dist) * d / dist, b - 0.5 * (0.35 - dist) * d / dist
        truth.append(np.stack([a, b]))
    truth = np.array(truth)
    return truth, [frame(k * STEP_NS, truth[k] + rng.normal(0, noise, (2, 2))) for k in range(frames)]


def test_team_mates_meeting_head_on_keep_identities():
    # Regression (basketball seed 552 at 18.5 s): the runner's constant-velocity prediction went
    # through his team-mate, onto the team-mate's detection; same kit, same stature, nothing else
    # told them apart. Predictions of two bodies are kept from passing through each other.
    on = [score(*head_on(np.random.default_rng(seed)), Tracker())["num_switches"] for seed in range(20)]
    off = [score(*head_on(np.random.default_rng(seed)), Tracker(TrackerConfig(body_sep_m=0)))["num_switches"]
           for seed in range(20)]
    assert sum(on) == 0, on
    assert sum(off) > 0, off  # the test can fail: without it they trade tracks


def test_keep_apart_pushes_crossing_predictions_apart_half_each():
    ref = np.array([[0.0, 0.0], [0.5, 0.0], [5.0, 0.0]])
    mean = np.array([[[0.3, 0.1]], [[0.4, 0.0]], [[5.0, 1.0]]])  # (3 tracks, 1 detection time, 2)
    out = keep_apart(mean, ref, np.array([True, True, True]), 0.3)
    # 0 and 1 come within 0.1 of each other along x (from 0.5 apart): each pushed 0.1 away
    np.testing.assert_allclose(out[:, 0], [[0.2, 0.1], [0.5, 0.0], [5.0, 1.0]], atol=1e-12)
    # tracks closer than body_sep_m now are only kept from coming closer
    close = keep_apart(np.array([[[0.0, 0.0]], [[0.1, 0.0]]]), np.array([[0.0, 0.0], [0.2, 0.0]]), np.ones(2, bool), 0.3)
    np.testing.assert_allclose(close[:, 0], [[-0.05, 0.0], [0.15, 0.0]], atol=1e-12)
    assert (keep_apart(mean, ref, np.array([True, False, True]), 0.3) == mean).all()  # 1 not matched last frame


def test_a_player_hidden_beside_another_keeps_his_track():
    # Regression (basketball seed 553 at 21.8-24.1 s): a crouching defender is one cluster with
    # the taller player he guards for 2.2 s, longer than max_lost_s, and comes out of it 0.7 m
    # away. Last seen beside a tracked player, his track is kept (hidden_max_lost_s), and its
    # velocity decays while lost, so it is predicted near where he went under, not metres on.
    def run_once(cfg):
        rng, tracker, out = np.random.default_rng(0), Tracker(cfg), []
        for k in range(80):
            t = k * 0.1
            guard = np.array([0.2 * t, 0.0])
            hidden = 20 <= k < 44  # 2.4 s inside his man's cluster
            # he runs up at 3 m/s more than his man and stops dead beside him: at constant
            # velocity his track would be looked for 7 m on by the time he comes out
            defender = guard + [-0.3 * (20 - k), -0.6] if k < 20 else guard + [0.0, -0.9]
            xy = np.array([guard]) if hidden else np.array([guard, defender])
            out.append({s.track_id for s in tracker.update(frame(k * STEP_NS, xy + rng.normal(0, 0.03, xy.shape)))})
        return out

    kept = run_once(TrackerConfig())
    assert kept[10] == {1, 2} and kept[-1] == {1, 2}, kept[-1]
    assert run_once(TrackerConfig(hidden_max_lost_s=0))[-1] == {1, 3}  # deleted after max_lost_s, a new track
    assert run_once(TrackerConfig(lost_velocity_tau_s=0))[-1] == {1, 3}  # kept, but looked for 7 m on
    assert decayed_time(np.array([0.05, -2.0, 100.0]), 1.0) == pytest.approx([0.04877, -0.86466, 1.0], abs=1e-5)


def refind(oc_reupdate: bool, seed: int) -> tuple[float, set]:
    """One player: 3 s at (5, 0) m/s, hidden 1.5 s while turning to (4, 2) m/s in 0.5 s (4.5 m/s^2)
    and running straight on, then seen again. Returns (|track - true velocity| at the re-find, ids)."""
    rng = np.random.default_rng(seed)
    v = np.zeros((46, 2))
    v[:30] = [5.0, 0.0]
    v[30:35] = np.linspace([5.0, 0.0], [4.0, 2.0], 6)[1:]
    v[35:] = [4.0, 2.0]
    truth = np.cumsum(v * 0.1, axis=0)
    tracker = Tracker(TrackerConfig(oc_reupdate=oc_reupdate))
    ids = set()
    for k in range(46):
        seen = frame(k * STEP_NS, truth[k] + rng.normal(0, 0.1, 2))
        out = tracker.update(Detections.empty(k * STEP_NS) if 30 <= k < 45 else seen)
        ids |= {s.track_id for s in out}
    assert out[0].time_since_update_s == 0.0
    return float(np.linalg.norm(out[0].velocity - v[45])), ids


def test_refound_track_velocity_with_oc_reupdate():
    runs = [(refind(True, seed), refind(False, seed)) for seed in range(10)]
    assert all(a[1] == b[1] == {1} for a, b in runs)  # re-found after 1.5 s either way
    err_oru = np.array([a[0] for a, _ in runs])
    err_plain = np.array([b[0] for _, b in runs])
    # Without the re-update the single real update overshoots the turn (the coasted covariance
    # turns the position jump into too much velocity); along the virtual path it follows the chord.
    assert err_oru.mean() < 0.4, err_oru
    assert err_plain.mean() > 1.3 * err_oru.mean(), (err_plain.mean(), err_oru.mean())
    assert np.sum(err_plain > err_oru) >= 7


def test_a_lost_track_does_not_take_a_player_metres_away():
    # Regression (corner seed 554, 6.1 s): a track lost for 0.7 s in the box took the detection of
    # a player 4.9 m from where it was last seen: at 4 m/s of gate growth a coasted track reached
    # 5.3 m, and its covariance let the chi-square gate pass. A walks at 1 m/s and is hidden from
    # 2 s to 3.5 s; B, untracked behind others until then, shows up 4.5 m ahead of A at 2.7 s.
    def ids_of(cfg):
        tracker, out = Tracker(cfg), {}
        for k in range(45):
            t = k * 0.1
            a = [] if 20 <= k < 35 else [[t, 0.0]]
            b = [[2.7 + 4.5, 0.0]] if k >= 27 else []
            for s in tracker.update(frame(k * STEP_NS, a + b)):
                if s.time_since_update_s == 0.0:
                    out.setdefault(s.track_id, []).append(round(float(s.position[0]) > 5.0))
        return out

    ids = ids_of(TrackerConfig())
    assert len(ids) == 2 and sorted(set(v) for v in ids.values()) == [{0}, {1}], ids  # A re-found, B his own
    ids = ids_of(TrackerConfig(lost_gate_growth_mps=4.0))
    assert any(set(v) == {0, 1} for v in ids.values()), ids  # the test can fail: A's track took B


def test_irregular_timestamps_and_empty_frame():
    rng = np.random.default_rng(5)
    start = rng.uniform(-30, 30, (5, 2))
    vel = rng.uniform(-6, 6, (5, 2))
    # 10 Hz with frames 21-23 missing (a 400 ms step) and a 130 ms step later on.
    stamps = [k * STEP_NS for k in range(21)] + [k * STEP_NS for k in range(24, 40)] + [4_030_000_000, 4_130_000_000]
    stamps += [stamps[-1] + k * STEP_NS for k in range(1, 20)]
    tracker = Tracker(TrackerConfig(report_lost_s=0.5))
    ids, errors = set(), []
    for k, stamp in enumerate(stamps):
        truth = start + vel * stamp * 1e-9
        if k == 45:  # an empty frame (D = 0): every track coasts and is reported as lost
            out = tracker.update(Detections.empty(stamp))
            assert [s.state for s in out] == ["lost"] * 5
            assert all(s.time_since_update_s == pytest.approx(0.1) for s in out)
            continue
        out = tracker.update(frame(stamp, truth + rng.normal(0, 0.05, (5, 2))))
        ids |= {s.track_id for s in out}
        if k > 10:
            assert len(out) == 5 and all(s.state == "confirmed" for s in out)
            for s in out:
                i = np.argmin(np.linalg.norm(truth - s.position[:2], axis=1))
                errors.append((np.linalg.norm(truth[i] - s.position[:2]), np.linalg.norm(vel[i] - s.velocity)))
    assert ids == {1, 2, 3, 4, 5}
    errors = np.array(errors)
    assert errors[:, 0].max() < 0.25 and np.median(errors[:, 1]) < 0.3

    ids_now, pos, cov = tracker.predict(stamps[-1] + 50_000_000)
    assert ids_now.tolist() == [1, 2, 3, 4, 5] and pos.shape == (5, 2) and cov.shape == (5, 2, 2)
    with pytest.raises(ValueError, match="not after"):
        tracker.update(Detections.empty(stamps[-1]))


def test_predict_is_pure_and_matches_next_prior(monkeypatch):
    tracker = Tracker()
    for k in range(5):
        tracker.update(frame(k * STEP_NS, [[0.5 * k, 0.0], [10.0, -0.3 * k]]))
    ids, pos, cov = tracker.predict(5 * STEP_NS)
    again = tracker.predict(5 * STEP_NS)
    assert np.array_equal(pos, again[1]) and np.array_equal(cov, again[2])
    assert ids.tolist() == [1, 2]
    assert np.allclose(pos, [[2.5, 0.0], [10.0, -1.5]], atol=0.05)
    priors, real = [], kalman.update_ground

    def spy(kf, xy, r2):  # the filter's own prior in the next update is what predict() promised
        priors.append((kf.x[:2, 0].copy(), kf.P[:2, :2].copy()))
        real(kf, xy, r2)

    monkeypatch.setattr(kalman, "update_ground", spy)
    tracker.update(frame(5 * STEP_NS, [[2.5, 0.0], [10.0, -1.5]]))
    assert np.allclose([p[0] for p in priors], pos, atol=1e-12)
    assert np.allclose([p[1] for p in priors], cov, atol=1e-12)
    with pytest.raises(ValueError, match="before the last frame"):
        tracker.predict(0)


def test_life_cycle():
    # strong detections only; the weak path (weak_min_hits) is off here and tested below
    cfg = TrackerConfig(weak_min_hits=0)
    tracker = Tracker(cfg)
    # Tentative: not reported before min_hits; a one-frame false positive never is.
    assert tracker.update(frame(0, [[0.0, 0.0], [20.0, 20.0]])) == []
    assert tracker.update(frame(STEP_NS, [[0.0, 0.0]])) == []
    out = tracker.update(frame(2 * STEP_NS, [[0.0, 0.0]]))
    assert [(s.track_id, s.state, s.hits, s.age_frames) for s in out] == [(1, "confirmed", 3, 3)]
    # 3 of 4: one miss in the first frames is forgiven, two are not.
    assert tracker.update(frame(3 * STEP_NS, [[0.0, 0.0], [-20.0, 5.0]]))[0].track_id == 1
    tracker.update(frame(4 * STEP_NS, [[0.0, 0.0]]))
    tracker.update(frame(5 * STEP_NS, [[0.0, 0.0], [-20.0, 5.0]]))
    out = tracker.update(frame(6 * STEP_NS, [[0.0, 0.0], [-20.0, 5.0]]))
    assert [s.track_id for s in out] == [1, 3]
    tracker.update(frame(7 * STEP_NS, [[0.0, 0.0], [30.0, 0.0]]))
    tracker.update(frame(8 * STEP_NS, [[0.0, 0.0]]))
    tracker.update(frame(9 * STEP_NS, [[0.0, 0.0]]))
    assert [t.track_id for t in tracker._tracks] == [1, 3]  # track 4 missed twice in its first frames
    # Lost for 2.0 s without a detection: still the same id; 2.1 s: deleted, a new id.
    t = 9
    for gap_frames, same in ((20, True), (21, False)):
        for _ in range(gap_frames):
            t += 1
            tracker.update(frame(t * STEP_NS, [[-20.0, 5.0]]))
        for _ in range(3):
            t += 1
            out = tracker.update(frame(t * STEP_NS, [[0.0, 0.0], [-20.0, 5.0]]))
        assert (out[0].track_id == 1) == same, gap_frames
    assert [s.track_id for s in out] == [3, 5]  # ids are never reused


def test_a_few_point_player_is_confirmed_on_weak_hits():
    # Regression (corner seed 563): a keeper crouched in his goal mouth gave 2-7 points a frame,
    # confidence 0.23-0.69; three hits of high_thresh in four frames were rare and he went
    # untracked for 16 s. A tentative track started by a strong detection is confirmed after
    # weak_min_hits hits of any confidence within weak_window frames.
    conf = [0.6, 0.3, 0.4, 0.25, 0.6, 0.3, 0.35, 0.45, 0.24, 0.3] * 3
    frames = [frame(k * STEP_NS, [[50.0, -2.4]], conf=np.array([c]), n_points=np.array([4])) for k, c in enumerate(conf)]
    ids, _ = run(Tracker(), frames)
    assert all(len(i) == 0 for i in ids[:7]) and all(len(i) == 1 for i in ids[7:]), ids
    # the test can fail: without the weak path (configs/pipeline/sparse.yaml), no track
    ids, _ = run(Tracker(TrackerConfig(weak_min_hits=0)), frames)
    assert all(len(i) == 0 for i in ids)
    # a weak track seen in fewer than weak_min_hits of its first weak_window frames is dropped
    gappy = [f if k % 10 < 5 else frame(k * STEP_NS, np.zeros((0, 2))) for k, f in enumerate(frames)]
    ids, _ = run(Tracker(), gappy)
    assert all(len(i) == 0 for i in ids)


def test_detections_validation():
    with pytest.raises(ValueError, match="Detections.size"):
        Detections(0, np.zeros((2, 3)), np.zeros((3, 3)), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="confidence"):
        Detections(0, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1), np.array([1.5]))
    with pytest.raises(ValueError, match="position"):
        Detections(0, np.full((1, 3), np.nan), np.zeros((1, 3)), np.zeros(1), np.zeros(1))
    for name in ("intensity", "head_intensity"):
        with pytest.raises(ValueError, match=f"Detections.{name}:"):
            Detections(0, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1), np.ones(1), **{name: np.array([-1.0])})
    d = Detections(3, [], [], [], [])
    assert len(d) == 0 and d.position.shape == (0, 3) and d.n_points.dtype == np.int64
    assert np.isnan(Detections(0, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1), np.ones(1)).head_intensity).all()


# --- Configuration --------------------------------------------------------------------------------

@pytest.mark.parametrize("bad, key", [
    ({"max_lost": 2.0}, "tracker: unknown key 'max_lost'"),
    ({"min_hits": 2.5}, "tracker.min_hits: expected an integer"),
    ({"oc_reupdate": "yes"}, "tracker.oc_reupdate: expected true or false"),
    ({"gate_m": True}, "tracker.gate_m: expected a number"),
    ({"gate_m": "2"}, "tracker.gate_m: expected a number"),
    ({"min_hits": 0}, "tracker.min_hits: expected an integer in [1, "),
    ({"low_thresh": 0.8}, "tracker: low_thresh: must be at most high_thresh"),
    ({"weak_min_hits": 12}, "tracker: weak_window: must be at least weak_min_hits"),
    ({"confidence_weight": -1.0}, "tracker.confidence_weight: expected a number in [0, "),
    ({"birth_min_sep_m": -0.1}, "tracker.birth_min_sep_m: expected a number in [0, "),
    ({"confirm_window": 2}, "tracker: confirm_window: must be at least min_hits"),
    ({"offline_lag_s": 5.0}, "tracker: offline_lag_s: must be at least 2 x offline_window_s"),
    ({"offline_window_max_s": 2.0}, "tracker: offline_window_max_s: must be at least offline_window_s"),
    ({"offline_takeover_m": -1.0}, "tracker.offline_takeover_m: expected a number in [0, "),
    ({"body_sep_m": -0.1}, "tracker.body_sep_m: expected a number in [0, "),
    ({"body_sep_min_points": 2.5}, "tracker.body_sep_min_points: expected an integer"),
    ({"offline_head_sigma": 0.0}, "tracker.offline_head_sigma: expected a number in [0.0001, "),
])
def test_config_errors_name_the_key(bad, key):
    with pytest.raises(ConfigError) as e:
        PipelineConfig.from_overrides({"tracker": bad}, "pipeline.yaml")
    msg = str(e.value)
    assert msg.startswith(f"pipeline.yaml: {key}") and "\n" not in msg, msg
    with pytest.raises(ConfigError, match="expected a mapping"):
        PipelineConfig.from_overrides({"tracker": [1]}, "pipeline.yaml")
    assert PipelineConfig.from_overrides({"tracker": {"max_lost_s": 3}}).tracker.max_lost_s == 3.0  # an int is a float
    with pytest.raises(ConfigError, match="tracker.min_hits"):  # settings built in code are checked too
        TrackerConfig(min_hits=0)


# --- Baseline -------------------------------------------------------------------------------------

def test_dbscan_detections():
    rng = np.random.default_rng(2)
    centres = np.array([[0.0, 0.0], [3.0, 1.0], [-4.0, 2.5]])
    clouds = []
    for c in centres:
        r, a = 0.2 * np.sqrt(rng.random(60)), rng.uniform(0, 2 * np.pi, 60)
        clouds.append(np.column_stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a), np.linspace(0.05, 1.8, 60)]))
    noise = np.array([[10.0, 10.0, 1.0], [-10.0, 7.0, 0.5]])
    det = dbscan_detections(np.vstack(clouds + [noise]), 42)
    assert det.stamp_ns == 42 and len(det) == 3
    order = np.argsort(det.position[:, 0])
    assert np.allclose(det.position[order, :2], centres[np.argsort(centres[:, 0])], atol=0.05)
    assert np.allclose(det.position[:, 2], 1.8) and np.all(det.n_points == 60)
    assert np.all(det.size[:, :2] < 0.41) and np.allclose(det.size[:, 2], 1.75)
    assert len(dbscan_detections(np.zeros((0, 3)), 0)) == 0


def test_baseline_tracker():
    tracker = BaselineTracker()
    out = tracker.update(frame(0, [[0.0, 0.0], [5.0, 0.0]]))
    assert [s.track_id for s in out] == [1, 2] and all(s.state == "confirmed" for s in out)
    out = tracker.update(frame(STEP_NS, [[0.5, 0.0], [5.0, 3.0]]))  # the second moved beyond the gate
    assert [s.track_id for s in out] == [1, 3]
    assert np.allclose(out[0].velocity, [5.0, 0.0]) and out[0].hits == 2
    assert tracker.update(Detections.empty(2 * STEP_NS)) == []
    assert [s.track_id for s in tracker.update(frame(3 * STEP_NS, [[0.5, 0.0]]))] == [4]  # no memory


def test_reported_tracks_name_their_detection():
    """The pipeline colours a cluster's points by the track it fed: `detection` indexes that frame's input."""
    trk = Tracker(TrackerConfig(min_hits=1))
    pos = np.array([[0.0, 0.0, 1.8], [5.0, 0.0, 1.7]])
    for k in range(3):
        det = Detections(k * 100_000_000, pos[::-1] + [0.3 * k, 0, 0], np.ones((2, 3)), np.array([20, 20]), np.ones(2))
        out = trk.update(det)
        for t in out:
            assert np.linalg.norm(det.position[t.detection, :2] - t.position[:2]) < 0.3
