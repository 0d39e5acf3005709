"""Motion playback (sim.animate): planted feet stay planted, clips keep their own direction of travel."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from sportcap.body.model import load_body_model
from sportcap.motion import library
from sportcap.sim.animate import animate, facing_yaw, foot_skate, select_clips
from sportcap.sim.play import Trajectories
from sportcap.sim.session import features

RATE = 50.0


@pytest.fixture(scope="module")
def model():
    return load_body_model()


@pytest.fixture(scope="module")
def walk(model):
    """The built-in library's steadiest walk of 4 s or more (least spread of its path speed)."""
    clips = [c for c in library.read() if "walk" in c.tags and not c.mirrored and c.duration_s >= 4]
    feats = features(model, clips)
    return min(zip(clips, feats), key=lambda cf: np.std(cf[1].speed) / cf[1].median_speed)[0]


def _joints(model, global_orient, body_pose, betas, pelvis):
    f = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)
    with torch.no_grad():
        return model.posed_joints(f(global_orient), f(body_pose), f(betas), f(pelvis)).numpy()


def _play(model, feats, position, heading):
    """One player along position (S x 2) -> (BodyMotion, S skate m/s, S x 24 x 3 joints)."""
    S = len(position)
    traj = Trajectories(times=np.arange(S) / RATE, position=position[None], heading=heading[None], team=np.zeros(1, int))
    betas = np.zeros((1, 10))
    legs = np.array([feats[0].leg])
    m = animate(traj, feats, betas, legs, seed=0)
    J = _joints(model, m.global_orient, m.body_pose, betas, m.transl)
    return m, foot_skate(J, 1 / RATE)[0], J[0]


def _native_skate(model, clip):
    J = _joints(model, clip.global_orient[None], clip.body_pose[None], clip.betas[None], clip.transl[None])
    return foot_skate(J, 1 / clip.fps)[0]


def test_foot_skate_is_the_lower_foots_ground_speed():
    T = 50
    J = np.zeros((T, 24, 3))
    J[:, 10] = [0.0, 0.0, 0.05]  # planted
    J[:, 11, 0] = np.arange(T) * 0.02  # swinging at 1 m/s, above the planted one
    J[:, 11, 2] = 0.2
    np.testing.assert_allclose(foot_skate(J, 0.02), 0.0, atol=1e-12)
    J[:, 11, 2] = 0.0  # now the moving foot is the lower one: it slides
    np.testing.assert_allclose(foot_skate(J, 0.02), 1.0, atol=1e-9)


def test_a_walk_played_at_its_own_speed_keeps_its_feet_planted(model, walk):
    feats = features(model, [walk])
    t = np.arange(int(8 * RATE)) / RATE
    v = feats[0].median_speed
    _, skate, _ = _play(model, feats, np.stack([v * t, 0 * t], 1), 0 * t)
    captured = np.median(_native_skate(model, walk))
    # the clip's own capture is the floor; the playback before its sway and yaw were kept: 0.36 m/s, 0.2 above it
    assert np.median(skate) < captured + 0.1, (np.median(skate), captured)


def test_a_standing_player_does_not_walk_in_place(model):
    feats = features(model, select_clips(library.read(), "football"))
    S = int(10 * RATE)
    _, skate, _ = _play(model, feats, np.zeros((S, 2)), np.zeros(S))
    # now 0.25 m/s (the library's near-still clips are kicks and dance steps); before: 1.64, walks at full pace and handstands
    assert np.median(skate) < 0.35, np.median(skate)


def test_play_uses_upright_clips_only(model):
    feats = features(model, select_clips(library.read(), "football"))
    down = [f.clip.name for f in feats if not f.upright]
    assert any(n.startswith("85_05") for n in down)  # HandStandKicks, tagged as a kick in the manifest
    assert sum(f.upright for f in feats) > 0.9 * len(feats)


def test_a_clip_stepping_backwards_is_played_stepping_backwards(model, walk):
    # the walk turned about the vertical: the same steps, the body facing against its travel
    turn = Rotation.from_rotvec([0.0, 0.0, np.pi])
    back = library.MotionClip(**{**walk.__dict__, "name": "backwards",
                                 "global_orient": (turn * Rotation.from_rotvec(walk.global_orient)).as_rotvec()})
    feats = features(model, [back])
    t = np.arange(int(8 * RATE)) / RATE
    v = feats[0].median_speed
    m, skate, _ = _play(model, feats, np.stack([v * t, 0 * t], 1), 0 * t)  # the play says: face +x
    facing = facing_yaw(m.global_orient[0, int(RATE):])  # after the first second's turn
    assert np.median(np.abs(np.angle(np.exp(1j * (facing - np.pi))))) < np.radians(20)
    assert np.median(skate[int(RATE):]) < np.median(_native_skate(model, back)) + 0.1


def test_a_start_is_path_not_sway(model, walk):
    # the walk's pelvis accelerating at 3 m/s^2 along x: the path follows it, no sway is left over
    # (a Gaussian low-pass of the path lagged it by a sigma^2 / 2 = 9 cm here, and up to 0.4 m in
    # a quick stop, a 30 m/s^2 jolt in the ground truth)
    t = np.arange(walk.frames) / walk.fps
    transl = walk.transl.copy()
    transl[:, 0], transl[:, 1] = 1.5 * t**2, 0.2 * t
    f = features(model, [library.MotionClip(**{**walk.__dict__, "transl": transl})])[0]
    assert np.abs(f.sway).max() < 1e-6
    np.testing.assert_allclose(f.speed[1:-1], np.hypot(3.0 * t, 0.2)[1:-1], rtol=0.02)
