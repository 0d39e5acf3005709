"""Per-track capture (streaming windows through a random-weight Sparkle) and the temporal step."""

import dataclasses

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from sportcap.body.lbs import nearest_rotation, posed_joints, rotation_mean
from sportcap.body.skeleton import PARENTS
from sportcap.motion import library
from sportcap.records import FrameResult
from sportcap.sparkle import checkpoint
from sportcap.sparkle.baseline import BaselineConfig, DirectRegression
from sportcap.sparkle.capture import Capture, CaptureConfig, _pack, track_points
from sportcap.sparkle.estimate import FLIP_WORLD, estimate, unmirror
from sportcap.sparkle.model import ModelConfig, Sparkle
from sportcap.sparkle.smooth import Smoother
from sportcap.sparkle.temporal import bone_lengths, seam_smoother, smooth

SMALL = ModelConfig(point_width=32, gru_width=32, local_width=16, anchor_width=32, heads=2, solver_width=32)


@pytest.fixture(scope="module")
def model(body, tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    checkpoint.write(path, Sparkle(SMALL, body.data), meta={"window": 8})
    m, meta = checkpoint.load(path)
    assert meta["window"] == 8
    return m


def _clip_joints(body, frames=8, step=3):
    """A real running clip at 10 Hz (the library is at 30): frames x 24 x 3 joints."""
    c = next(c for c in library.read() if "run_jog" in c.tags and c.frames >= frames * step)
    idx = np.arange(frames) * step
    f = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    with torch.no_grad():
        out = body(f(c.global_orient[idx]), f(c.body_pose[idx]), f(np.repeat(c.betas[None], frames, 0)), f(c.transl[idx]))
    return out.joints.numpy().astype(np.float64)


def _bones(j):
    return np.linalg.norm(j[..., 1:, :] - j[..., PARENTS[1:], :], axis=-1)


def test_temporal_keeps_bones_constant_and_denoises(body):
    clean = _clip_joints(body)
    noisy = clean + np.random.default_rng(0).normal(0, 0.03, clean.shape)
    conf = np.ones(clean.shape[:2])
    out = smooth(noisy, conf, accel_weight=0.1)
    assert out.shape == clean.shape
    assert np.ptp(_bones(out), axis=0).max() < 1e-9  # every bone one length over the window
    assert np.allclose(_bones(out)[0], bone_lengths(noisy, conf))
    err = lambda j: np.linalg.norm(j - clean, axis=-1).mean()  # noqa: E731
    assert err(out) < 0.9 * err(noisy), (err(out), err(noisy))
    # batched over people: the same per person
    both = smooth(np.stack([noisy, clean]), np.stack([conf, conf]), accel_weight=0.1)
    assert np.allclose(both[0], out)


def test_temporal_fills_an_unseen_joint_from_its_neighbours_in_time(body):
    clean = _clip_joints(body)
    bad = clean.copy()
    bad[4, 20] += [0.6, 0.0, 0.0]  # a wrist 60 cm off in one frame...
    conf = np.ones(clean.shape[:2])
    conf[4, 20] = 0.0  # ...that the network was not sure of
    out = smooth(bad, conf, accel_weight=0.1)
    assert np.linalg.norm(out[4, 20] - clean[4, 20]) < 0.2
    # the bone median ignores the unconfident frame
    assert np.allclose(bone_lengths(bad, conf), bone_lengths(clean, conf), atol=0.02)


def test_track_points_moves_each_point_to_the_frame_time():
    class T:  # its detection's points and a fragment cut off it (the last point)
        track_id, velocity = 7, np.array([2.0, -1.0])

    class Lost:
        track_id, velocity = 8, np.array([0.0, 0.0])

    pts = np.array([[1.0, 1.0, 1.0], [5.0, 5.0, 1.0], [2.0, 2.0, 0.5], [1.5, 1.0, 1.9]], np.float32)
    times = np.array([900_000_000, 0, 1_100_000_000, 1_000_000_000], np.int64)
    at = np.array([[0.0, 0.0], [9.0, 9.0], [-3.0, 4.0], [0.0, 0.0]])
    out = track_points(1_000_000_000, times, pts, np.array([7, -1, 7, 7]), [T(), Lost()], at)
    assert set(out) == {7}
    assert np.allclose(out[7], [[1.2, 0.9, 1.0, 0.0, 0.0], [1.8, 2.1, 0.5, -3.0, 4.0], [1.5, 1.0, 1.9, 0.0, 0.0]],
                       atol=1e-6)


def _frames(n=21, seed=0):
    """(FrameResult, points) of three players: 1 throughout, 2 from frame 5 to 12, 3 from frame 15;
    player 1 has no points in frames 8-9 (reported by the tracker, seen by no sensor)."""
    rng = np.random.default_rng(seed)
    alive = {1: range(0, n), 2: range(5, 13), 3: range(15, n)}
    for f in range(n):
        ids = [t for t, r in alive.items() if f in r]
        pos = np.array([[10.0 * t + 0.3 * f, 5.0, 1.8] for t in ids]).reshape(-1, 3)
        points = {t: (p + rng.normal(0, 0.2, (40 + 10 * t, 3)) * [1, 1, 0.5] - [0, 0, 0.9]).astype(np.float32)
                  for t, p in zip(ids, pos) if not (t == 1 and f in (8, 9))}
        k = len(ids)
        result = FrameResult(frame=f, stamp_ns=f * 100_000_000, moving_points=np.zeros((0, 3), np.float32),
                             point_track=np.zeros(0, np.int32), track_ids=np.array(ids, np.int64), position=pos,
                             velocity=np.zeros((k, 2)), size=np.ones((k, 3)), n_points=np.full(k, 40), confidence=np.ones(k))
        yield result, points


def _run(model, cfg, frames, body=None):
    cap = Capture(model, cfg, body)
    out, most_pending = [], 0
    for i, (r, p) in enumerate(frames):
        out += cap.push(r, p)
        most_pending = max(most_pending, i + 1 - len(out))
    return out + cap.flush(), most_pending, cap


def test_capture_streams_every_frame_once_in_order_with_bounded_delay(model, body):
    central, pending, _ = _run(model, CaptureConfig(window=8, temporal=True, blend=False), _frames())
    assert [r.frame for r in central] == list(range(21))
    assert pending <= 8 - (8 - 4) // 2  # at most T - (T - S) / 2 frames held back
    cfg = CaptureConfig(window=8, temporal=True)
    out, pending, cap = _run(model, cfg, _frames())
    assert [r.frame for r in out] == list(range(21))
    assert pending <= 8 - 1  # blended: a frame leaves when the last window it is in has run
    assert cap.forward_calls == 6  # blocks of 4 frames: one batched forward each
    for r in out:
        k = len(r.track_ids)
        assert r.skeletons.shape == (k, 24, 3) and r.bodies.betas.shape == (k, 10) and r.bodies.body_pose.shape == (k, 69)
        assert np.isfinite(r.skeletons).all()  # every reported track had points in its window
    # the joints land near the player (a random network, but the window is centred on the points)
    r = out[10]
    assert np.all(np.abs(r.skeletons[:, :, 0].mean(1) - r.position[:, 0]) < 5.0)
    # one betas per track: the running mean, the same in every row of a frame's track
    assert np.allclose(out[5].bodies.betas[0], out[2].bodies.betas[0])  # frames 2-5 leave with window 1
    # the skeletons are the emitted SMPL bodies' joints; the network's own are sparkle_joints
    for r in out[::5]:
        b = r.bodies
        with torch.no_grad():
            posed = body(*(torch.from_numpy(np.asarray(x, np.float32)) for x in (b.global_orient, b.body_pose, b.betas, b.transl)))
        assert np.allclose(posed.joints.numpy(), r.skeletons, atol=1e-4)
        assert b.sparkle_joints.shape == r.skeletons.shape and not np.allclose(b.sparkle_joints, r.skeletons, atol=1e-3)


def test_capture_is_deterministic_and_takes_each_frame_from_its_central_window(model):
    cfg = CaptureConfig(window=8, temporal=False, blend=False)
    a, _, _ = _run(model, cfg, _frames())
    b, _, _ = _run(model, cfg, _frames())
    for x, y in zip(a, b):
        assert np.array_equal(x.skeletons, y.skeletons, equal_nan=True)
    # block 1 (frames 4-7) comes from the window of frames 2-9; track 2 is born at frame 5
    frames = list(_frames())
    window = [frames[i][1] for i in range(2, 10)]
    pts, mask = _pack([1, 2], window, 256)
    est = estimate(model, torch.from_numpy(pts), torch.from_numpy(mask), mirror=cfg.mirror)
    for f in (4, 5, 6, 7):
        r = a[f]
        for row, tid in enumerate(r.track_ids.tolist()):
            assert np.allclose(r.bodies.sparkle_joints[row], est.joints[tid - 1, f - 2], atol=1e-5), (f, tid)


def test_the_solver_runs_on_the_temporally_adjusted_skeleton(model):
    # regression: the temporal step used to move the joints after the solver, so the SMPL body
    # kept the unsmoothed pose; now the adjusted joints (and anchors with them) go to the solver
    frames = list(_frames())
    pts, mask = _pack([1, 2], [frames[i][1] for i in range(8)], 256)
    p, m = torch.from_numpy(pts), torch.from_numpy(mask)
    plain = estimate(model, p, m)
    shift = np.array([0.3, -0.2, 0.1])
    moved = estimate(model, p, m, smooth=lambda j, c: j + shift)  # a rigid move: the pose cannot change
    assert np.allclose(moved.joints, plain.joints + shift, atol=1e-5)
    assert np.allclose(moved.anchors, plain.anchors + shift, atol=1e-5)
    assert np.allclose(moved.transl, plain.transl + shift, atol=1e-5)
    assert np.allclose(moved.body_pose, plain.body_pose, atol=1e-4)
    bent = estimate(model, p, m, smooth=lambda j, c: smooth(j, c, accel_weight=10.0))
    assert np.allclose(np.ptp(_bones(bent.joints), axis=1), 0, atol=1e-5)  # the skeleton is the smoothed one
    assert not np.allclose(bent.body_pose, plain.body_pose, atol=1e-3)  # and the pose was solved from it


def test_bf16_perception_gives_nearly_the_float32_bodies(model):
    frames = list(_frames())
    pts, mask = _pack([1, 2], [frames[i][1] for i in range(8)], 256)
    p, m = torch.from_numpy(pts), torch.from_numpy(mask)
    full, half = estimate(model, p, m), estimate(model, p, m, bf16=True)
    assert half.joints.dtype == full.joints.dtype and np.isfinite(half.body_pose).all()
    assert not np.array_equal(half.joints, full.joints)  # it did run in bfloat16
    assert np.abs(half.joints - full.joints).max() < 0.05  # metres: bfloat16 keeps about 3 digits
    assert np.array_equal(estimate(model, p, m, bf16=True).joints, half.joints)  # deterministic


@pytest.fixture(scope="module")
def aligned(body):
    torch.manual_seed(0)
    return Sparkle(dataclasses.replace(SMALL, view_align=True), body.data).eval()


def _turn(x, a):
    c, s = np.cos(a), np.sin(a)
    return x @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T


def test_a_view_aligned_model_turns_with_the_scene(model, aligned):
    """Turning the players and the sensors about the vertical turns a view-aligned model's bodies
    with them (the pose the same); a model without the alignment has no such property."""
    frames = list(_frames())
    window = [frames[i][1] for i in range(8)]
    at = {1: [0.0, -20.0], 2: [40.0, 30.0]}  # each track seen from one sensor
    rows = [{t: np.concatenate([p, np.broadcast_to(at[t], (len(p), 2))], 1).astype(np.float32) for t, p in w.items()} for w in window]
    pts, mask = _pack([1, 2], rows, 256)
    a = 0.7
    turned = np.concatenate([_turn(pts[..., :3], a), _turn(np.pad(pts[..., 3:], [(0, 0)] * 3 + [(0, 1)]), a)[..., :2]], -1).astype(np.float32)
    run = lambda m, x: estimate(m, torch.from_numpy(x[..., :3]), torch.from_numpy(mask), sensor_xy=torch.from_numpy(x[..., 3:]))  # noqa: E731
    base, rot = run(aligned, pts), run(aligned, turned)
    assert np.allclose(rot.joints, _turn(base.joints, a), atol=1e-4) and np.allclose(rot.transl, _turn(base.transl, a), atol=1e-4)
    assert np.allclose(rot.body_pose, base.body_pose, atol=1e-3)
    R = lambda aa: Rotation.from_rotvec(aa.reshape(-1, 3)).as_matrix()  # noqa: E731
    assert np.allclose(R(rot.global_orient), _turn(np.swapaxes(R(base.global_orient), 1, 2), a).swapaxes(1, 2), atol=1e-4)
    plain, plain_rot = run(model, pts), run(model, turned)
    assert not np.allclose(plain_rot.joints, _turn(plain.joints, a), atol=1e-2)
    with pytest.raises(ValueError, match="view-aligned"):
        estimate(aligned, torch.from_numpy(pts[..., :3]), torch.from_numpy(mask))
    # the capture hands the sensor columns through: a stream of such rows runs
    out, _, _ = _run(aligned, CaptureConfig(window=8), [(r, rows[i] if i < 8 else {}) for i, (r, _) in enumerate(frames[:8])])
    assert np.isfinite(out[0].skeletons).all()


def test_a_track_without_points_in_its_window_is_nan(model):
    frames = list(_frames())
    for _, p in frames[:10]:  # track 2 is reported from frame 5 but no sensor saw it before frame 10
        p.pop(2, None)
    for blend in (False, True):
        out, _, _ = _run(model, CaptureConfig(window=8, blend=blend), frames)
        r = out[5]  # in windows 0 (frames -2..5) and 1 (2..9)
        row = r.track_ids.tolist().index(2)
        assert np.isnan(r.skeletons[row]).all() and np.isnan(r.bodies.transl[row]).all()
        assert np.isfinite(np.delete(r.skeletons, row, 0)).all()
    # blended, frame 6 is in window 2 too (frames 6..13), which saw track 2 from frame 10
    assert np.isfinite(out[6].skeletons).all()


def test_pack_samples_big_rows_and_keeps_valid_points_first():
    rng = np.random.default_rng(1)
    window = [{1: rng.normal(size=(500, 3)).astype(np.float32), 2: rng.normal(size=(3, 3)).astype(np.float32)}, {}]
    pts, mask = _pack([1, 2], window, 64)
    assert pts.shape == (2, 2, 64, 3) and mask[0, 0].all() and not mask[0, 1].any()
    assert mask[1, 0].sum() == 3 and mask[1, 0, :3].all()
    assert len(np.unique(pts[0, 0], axis=0)) == 64  # distinct points picked


def test_the_direct_baseline_captures_through_the_same_pipeline(body):
    """The LiveHPS-style baseline runs where Sparkle does (so both are scored on one session): its
    SMPL body is its joints' body, with no anchors or joint confidence (NaN)."""
    torch.manual_seed(0)
    baseline = DirectRegression(BaselineConfig(point_width=32, gru_width=32, head_widths=(32,)), body.data).eval()
    out, _, _ = _run(baseline, CaptureConfig(window=8, temporal=True), _frames())
    assert [r.frame for r in out] == list(range(21))
    r = out[6]  # tracks 1 and 2, both with points
    b = r.bodies
    assert np.isfinite(r.skeletons).all() and np.isfinite(b.body_pose).all() and np.isnan(b.anchors).all()
    assert np.isnan(b.joint_confidence).all()
    with torch.no_grad():
        posed = body(*(torch.from_numpy(np.asarray(x, np.float32)) for x in (b.global_orient, b.body_pose, b.betas, b.transl)))
    # one shape per track (a running mean) moves transl, not the pose: the pelvis stays put
    assert np.allclose(posed.joints[:, 0].numpy(), r.skeletons[:, 0], atol=1e-4)


def test_the_seam_smoother_keeps_steady_motion_and_spreads_a_jump():
    for half in (1, 3):
        M = seam_smoother(half, 0.25)  # 2 fixed, 2 half moved, 2 fixed
        F, s = 2 * half + 4, half + 2  # the seam between frames s - 1 and s
        assert M.shape == (F, F) and np.array_equal(M[[0, 1, F - 2, F - 1]], np.eye(F)[[0, 1, F - 2, F - 1]])
        t = np.arange(float(F))
        for steady in (np.ones(F), t, 0.3 * t**2 - t):  # constant acceleration: nothing to smooth
            assert np.allclose(M @ steady, steady)
        jump = 0.1 * t**2 + (t >= s)  # a step of 1 on steady motion
        out = M @ jump - 0.1 * t**2
        assert np.allclose(out + out[::-1], 1)  # symmetric about the seam
        assert 0 < out[s] - out[s - 1] < 1  # the step shrinks...
        assert np.abs(np.diff(M @ jump, 2)).max() < np.abs(np.diff(jump, 2)).max()  # ...and so does the largest acceleration
    # the weight says how hard: the minimiser of weight * |y''|^2 + |c|^2, checked against a generic solver
    from scipy.optimize import minimize

    y = np.random.default_rng(0).normal(size=10)
    cost = lambda c: 4.0 * np.sum(np.diff(np.r_[y[:2], y[2:8] + c, y[8:]], 2) ** 2) + np.sum(c**2)  # noqa: E731
    c = minimize(cost, np.zeros(6), tol=1e-12).x
    assert np.allclose(seam_smoother(3, 4.0) @ y, np.r_[y[:2], y[2:8] + c, y[8:]], atol=1e-5)


def test_a_turn_through_180_degrees_is_smoothed_as_one_turn():
    """Regression: the rotation vectors about the frame before the seam (angles in [0, 180]) jumped
    from about +180 to -180 degrees where a player turned through it, and the smoother averaged
    the two; unwrapped, a steady spin (40 degrees a frame, 200 from the reference at the end) is
    left as it is."""
    from sportcap.body.lbs import batch_rodrigues, matrix_to_axis_angle, unwrap_rotation_vectors

    R = torch.from_numpy(Rotation.from_euler("z", np.radians(40.0 * np.arange(10))[:, None]).as_matrix())[None, :, None]  # 1 x 10 x 1 x 3 x 3
    ref = R[:, 4:5]
    y = matrix_to_axis_angle(ref.transpose(-1, -2) @ R)
    M = torch.from_numpy(seam_smoother(3, 0.25))
    back = lambda v: ref @ batch_rodrigues(torch.einsum("gf,nfjc->ngjc", M, v).reshape(-1, 3)).reshape(R.shape)  # noqa: E731
    assert torch.allclose(back(unwrap_rotation_vectors(y, 4)), R, atol=1e-9)
    assert not torch.allclose(back(y), R, atol=0.1)
    assert torch.allclose(unwrap_rotation_vectors(y[:, :8], 4), y[:, :8])  # within 180 degrees: nothing to unwrap


def test_the_smoother_moves_the_frames_about_each_seam_and_nothing_else(model, body):
    """Stride = window: each frame's body from one window. The smoother moves the frames about each
    seam (8 and 16: frames 5-10 and 13-18) of the tracks in every frame about it (track 1, seen
    throughout); the rest, and every frame of tracks 2 and 3 (born or gone near a seam), pass as
    they were, in order, each within period + half + 2 frames."""
    plain, _, _ = _run(model, CaptureConfig(window=8, stride=8, temporal=False), _frames(), body)
    smoother = Smoother(8, 0.25, body)
    assert smoother.half == 3 and Smoother(3, 0.25, body).half == 0 and Smoother(8, 0.0, body).half == 0
    out, most_pending = [], 0
    for i, r in enumerate(plain):
        out += smoother.push(r)
        most_pending = max(most_pending, i + 1 - len(out))
    out += smoother.flush()
    assert [r.frame for r in out] == list(range(21)) and most_pending <= 8 + 3 + 2
    moved = set(range(5, 11)) | set(range(13, 19))
    for a, b in zip(plain, out):
        for row, tid in enumerate(a.track_ids.tolist()):
            same = np.allclose(a.skeletons[row], b.skeletons[row]) and np.allclose(a.bodies.transl[row], b.bodies.transl[row])
            assert same == (tid != 1 or a.frame not in moved), (a.frame, tid)
            assert np.array_equal(a.bodies.sparkle_joints[row], b.bodies.sparkle_joints[row]) and np.array_equal(a.bodies.betas[row], b.bodies.betas[row])
        with torch.no_grad():  # the skeletons are the smoothed bodies' joints
            posed = body(*(torch.from_numpy(np.asarray(x, np.float32)) for x in (b.bodies.global_orient, b.bodies.body_pose, b.bodies.betas, b.bodies.transl)))
        assert np.allclose(posed.joints.numpy(), b.skeletons, atol=1e-4)
    accel = lambda frames: np.abs(np.diff(np.stack([r.skeletons[0] for r in frames[3:19]]), 2, axis=0)).sum()  # noqa: E731
    assert accel(out) < 0.8 * accel(plain)  # track 1 about both seams
    for bad in ((0, 0.25), (8, -1.0)):
        with pytest.raises(ValueError, match="smoother: period must be at least 1 and weight not negative"):
            Smoother(*bad, body)
    passed = Smoother(8, 0.0, body)
    assert [passed.push(r) for r in plain[:2]] == [[plain[0]], [plain[1]]]  # weight 0: each frame as it comes


def _rot(aa):
    return Rotation.from_rotvec(np.asarray(aa, np.float64).reshape(-1, 3)).as_matrix()


def test_capture_blends_the_windows_a_frame_is_in_by_its_place_in_each(model):
    cfg = CaptureConfig(window=8, temporal=False)
    out, _, _ = _run(model, cfg, _frames())
    frames = list(_frames())
    # frame 5 is the last of window 0 (frames -2..5, weight 1/8) and the fourth of window 1 (2..9, 7/8)
    win = lambda lo: [frames[i][1] if i >= 0 else {} for i in range(lo, lo + 8)]  # noqa: E731
    ests = []
    for lo in (-2, 2):
        pts, mask = _pack([1, 2], win(lo), 256)
        ests.append(estimate(model, torch.from_numpy(pts), torch.from_numpy(mask), mirror=cfg.mirror))
    r = out[5]
    for row, tid in enumerate(r.track_ids.tolist()):
        want = (ests[0].joints[tid - 1, 7] + 7 * ests[1].joints[tid - 1, 3]) / 8
        assert np.allclose(r.bodies.sparkle_joints[row], want, atol=1e-5), tid
        R = [Rotation.from_rotvec(e.global_orient[tid - 1, p]).as_matrix() for e, p in zip(ests, (7, 3))]
        mean = nearest_rotation(torch.from_numpy(R[0] + 7 * R[1])).numpy()  # their weighted chordal mean
        assert np.allclose(Rotation.from_rotvec(r.bodies.global_orient[row]).as_matrix(), mean, atol=1e-4), tid
    # frame 0 is in window 0 only (no window starts before the log): that window's body
    pts, mask = _pack([1], win(-2), 256)
    first = estimate(model, torch.from_numpy(pts), torch.from_numpy(mask), mirror=cfg.mirror)
    assert np.allclose(out[0].bodies.sparkle_joints[0], first.joints[0, 2], atol=1e-5)


def test_rotation_mean_is_halfway_and_a_rotation():
    z = lambda a: torch.as_tensor(_rot([[0, 0, a]])[0])  # noqa: E731
    assert torch.allclose(rotation_mean(z(0.2), z(1.4)), z(0.8), atol=1e-9)
    rng = np.random.default_rng(0)
    R = torch.as_tensor(Rotation.random(50, random_state=1).as_matrix())
    Q = R @ torch.as_tensor(_rot(rng.normal(0, 0.5, (50, 3))))
    M = rotation_mean(R, Q)
    assert torch.allclose(M.transpose(-1, -2) @ M, torch.eye(3, dtype=M.dtype).expand_as(M), atol=1e-9)
    assert torch.allclose(torch.linalg.det(M), torch.ones(50, dtype=M.dtype))
    assert torch.allclose(rotation_mean(R, R), R, atol=1e-9)
    # equidistant: the geodesic angle to each end is the same
    ang = lambda A, B: torch.arccos(((A.transpose(-1, -2) @ B).diagonal(dim1=-2, dim2=-1).sum(-1) - 1).clamp(-2, 2) / 2)  # noqa: E731
    assert torch.allclose(ang(M, R), ang(M, Q), atol=1e-6)


def test_unmirror_gives_the_mirror_image_of_a_posed_body(body):
    """The mirror pass's map back (left and right swapped, rotations conjugated by the
    reflections) is the mirror image as forward kinematics poses it: the body posed with the
    mapped rotations has the mapped joints (the body model is left-right symmetric to 0.3 mm)."""
    rng = np.random.default_rng(2)
    R = torch.as_tensor(_rot(rng.normal(0, 0.6, (5 * 24, 3))).reshape(5, 1, 24, 3, 3), dtype=torch.float32)
    rest = body.j_template  # 24 x 3, the mean shape
    fk = lambda R: posed_joints(R, rest.expand(5, -1, -1), torch.as_tensor(PARENTS))  # noqa: E731  pelvis at 0
    J = fk(R)
    J_back, R_back = unmirror(J, R)
    assert torch.allclose(fk(R_back), J_back, atol=1e-3)
    assert not torch.allclose(R_back, R, atol=0.1)  # and it is not the identity map
    twice = unmirror(*unmirror(J, R))
    assert torch.allclose(twice[0], J, atol=1e-6) and torch.allclose(twice[1], R, atol=1e-6)


def test_the_mirror_pass_averages_each_window_with_its_mirror_image(model):
    """estimate(mirror=True) is the mean of the window's body and its mirror image's body mapped
    back: the joints' mean, the rotations' chordal mean, the betas' mean."""
    frames = list(_frames())
    pts, mask = _pack([1, 2], [frames[i][1] for i in range(8)], 256)
    p, m = torch.from_numpy(pts), torch.from_numpy(mask)
    both = estimate(model, p, m, mirror=True)
    plain, image = estimate(model, p, m), estimate(model, p @ FLIP_WORLD, m)
    f = lambda e: (torch.as_tensor(e.joints), torch.as_tensor(  # noqa: E731
        _rot(np.concatenate([e.global_orient, e.body_pose], -1)).reshape(*e.joints.shape[:2], 24, 3, 3), dtype=torch.float32))
    (j0, R0), (j1, R1) = f(plain), unmirror(*f(image))
    assert np.allclose(both.joints, ((j0 + j1) / 2).numpy(), atol=1e-5)
    gap = (f(both)[1] - rotation_mean(R0.double(), R1.double()).float()).abs().max()
    assert gap < 2e-3, gap  # float32 through axis-angle and back
    assert np.allclose(both.betas, (plain.betas + image.betas) / 2, atol=1e-5)
    assert not np.allclose(both.joints, plain.joints, atol=1e-3)  # the mirror image is another input


def test_the_fit_moves_the_bodies_towards_their_points_and_not_the_networks_skeleton(model, body):
    from sportcap.sparkle.fit import FitConfig

    with pytest.raises(ValueError, match="body model"):
        Capture(model, CaptureConfig(window=8, fit=FitConfig(iterations=2)))
    plain, _, _ = _run(model, CaptureConfig(window=8), _frames())
    fitted, _, cap = _run(model, CaptureConfig(window=8, fit=FitConfig(iterations=2)), _frames(), body)
    assert [r.frame for r in fitted] == list(range(21)) and cap.forward_calls == 6
    moved = False
    for a, b in zip(plain, fitted):
        assert np.array_equal(a.bodies.sparkle_joints, b.bodies.sparkle_joints, equal_nan=True)  # the network's joints stay
        assert np.array_equal(a.bodies.betas, b.bodies.betas, equal_nan=True)
        assert np.isfinite(b.bodies.body_pose).all() and np.isfinite(b.bodies.transl).all()
        moved |= not np.allclose(a.bodies.body_pose, b.bodies.body_pose) and not np.allclose(a.skeletons, b.skeletons)
    assert moved  # and the skeletons, the bodies' joints, with them


def test_the_fit_poses_the_shape_the_frames_are_emitted_with(model, body, monkeypatch):
    # regression: the fit posed each window's own betas while the frames carry the track's running mean
    import sportcap.sparkle.capture as C
    from sportcap.sparkle.fit import FitConfig

    network, fitted = [], []
    real_estimate, real_fit = C.estimate, C.point_fit.fit
    monkeypatch.setattr(C, "estimate", lambda *a, **k: network.append(real_estimate(*a, **k)) or network[-1])
    monkeypatch.setattr(C.point_fit, "fit", lambda fb, R, betas, *a: fitted.append(betas.numpy().copy()) or real_fit(fb, R, betas, *a))
    _run(model, CaptureConfig(window=8, fit=FitConfig(iterations=1)), _frames(), body)
    # player 1 is in every window, first in each batch: its mean over the windows so far
    seen = np.cumsum([est.betas[0] for est in network], 0) / np.arange(1, len(network) + 1)[:, None]
    assert len(fitted) == len(network) >= 3 and not np.allclose(network[0].betas[0], network[1].betas[0])
    assert np.allclose([b[0] for b in fitted], seen, atol=1e-6)


def test_bench_pose_times_float32_and_bf16(capsys):
    from sportcap.bench import bench_pose

    rows = bench_pose(players=1, window=4, points=16, repeats=1, configs=("cpu",), bf16=True)
    assert [(r["mirror"], r["bf16"]) for r in rows if r["device"] == "cpu"] == [(False, False), (False, True), (True, False), (True, True)]
    assert all(r["ms"] > 0 for r in rows) and "bf16" in capsys.readouterr().out
