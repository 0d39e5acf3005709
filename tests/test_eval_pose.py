"""`sportcap eval-pose`: exact predictions score zero, a known offset scores itself, bad files fail."""

import json

import numpy as np
import pytest
import torch

from sportcap.cli import main
from sportcap.evaluate.pose import clear_views, interpolation
from sportcap.motion import library

T = 20


@pytest.fixture(scope="module")
def truth(body, tmp_path_factory):
    """gt.npz of three players playing library clips at 10 Hz, scene.json with two sensors, and
    the exact joints / vertices of the bodies (P x T x 24 x 3)."""
    out = tmp_path_factory.mktemp("gt")
    clips = [c for c in library.read() if c.frames >= 3 * T][:3]
    rng = np.random.default_rng(0)
    idx = np.arange(T) * 3
    go = np.stack([c.global_orient[idx] for c in clips]).astype(np.float32)
    bp = np.stack([c.body_pose[idx] for c in clips]).astype(np.float32)
    transl = np.stack([c.transl[idx] - c.transl[:1] * [1, 1, 0] + [12.0 * p + 5, 20.0, 0] for p, c in enumerate(clips)]).astype(np.float32)
    betas = rng.normal(0, 0.5, (3, 10)).astype(np.float32)
    with torch.no_grad():
        o = body(torch.from_numpy(go.reshape(-1, 3)), torch.from_numpy(bp.reshape(-1, 69)),
                 torch.from_numpy(np.repeat(betas, T, 0)), torch.from_numpy(transl.reshape(-1, 3)))
    joints = o.joints.numpy().reshape(3, T, 24, 3)
    np.savez(out / "gt.npz", betas=betas, global_orient=go, body_pose=bp, transl=transl, joints=joints,
             timestamps_ns=np.arange(T, dtype=np.int64) * 100_000_000, player_ids=np.arange(1, 4))
    (out / "scene.json").write_text(json.dumps({"sensor_positions": {"a": [0.0, 0.0, 5.0], "b": [60.0, 0.0, 5.0]}}))
    return out, dict(betas=betas, global_orient=go, body_pose=bp, transl=transl, joints=joints)


def _bodies(path, gt, offset=(0.0, 0.0, 0.0), drop_frames=(), sparkle=True):
    """bodies.npz of tracks 12, 7, 9 following players 1, 2, 3 (that order), offset in metres;
    sparkle=False: the layout from before sparkle_joints (the network's skeleton in `joints`)."""
    order = [0, 1, 2]
    off = np.asarray(offset, np.float32)
    joints = gt["joints"][order] + off
    transl = gt["transl"][order] + off
    arrays = dict(track_ids=np.array([7, 9, 12]), timestamps_ns=np.arange(T, dtype=np.int64) * 100_000_000,
                  joints=joints[[1, 2, 0]], anchors=np.zeros((3, T, 32, 3), np.float32),
                  global_orient=gt["global_orient"][[1, 2, 0]], body_pose=gt["body_pose"][[1, 2, 0]],
                  betas=gt["betas"][[1, 2, 0]], transl=transl[[1, 2, 0]], joint_confidence=np.ones((3, T, 24), np.float32))
    if sparkle:
        arrays["sparkle_joints"] = arrays["joints"]
    for name in set(arrays) - {"track_ids", "timestamps_ns", "betas"}:
        arrays[name] = arrays[name].copy()
        arrays[name][:, list(drop_frames)] = np.nan
    path.mkdir(exist_ok=True)
    with open(path / "bodies.npz", "wb") as f:
        np.savez(f, **arrays)
    return path


def _run(capsys, *argv):
    code = main(["eval-pose", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_exact_predictions_score_zero(truth, tmp_path, capsys):
    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt, drop_frames=(3, 4))
    code, out, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--json", "--out", str(tmp_path / "r.md"))
    assert code == 0, err
    s = json.loads(out)
    assert s["matches"] == {"12": 1, "7": 2, "9": 3} and s["player_frames"] == 3 * (T - 2)
    for m in ("j_err_l", "j_err_g", "v_err_l", "v_err_g", "skeleton_j_err_l", "skeleton_j_err_g"):
        assert s["all"][m] < 0.5, (m, s["all"])
    assert s["all"]["ang_err"] < 0.1 and s["all"]["heading_err"] < 0.1 and s["all"]["heading_flip"] == 0
    assert s["all"]["accel_err_l"] < 0.01  # m/s^2, on the frames either side of a gap too (3, 4 dropped)
    assert sum(r["n"] for r in s["by_distance"].values()) == s["player_frames"]
    assert sum(r["n"] for r in s["by_clear_views"].values()) == s["player_frames"]
    assert "J Err(L)" in (tmp_path / "r.md").read_text()


def test_a_global_offset_is_the_global_error_only(truth, tmp_path, capsys):
    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt, offset=(0.06, -0.08, 0.0))  # 100 mm
    code, out, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred / "bodies.npz"), "--json")
    assert code == 0, err
    a = json.loads(out)["all"]
    assert abs(a["j_err_g"] - 100) < 0.5 and abs(a["v_err_g"] - 100) < 0.5 and abs(a["skeleton_j_err_g"] - 100) < 0.5
    assert a["j_err_l"] < 0.5 and a["v_err_l"] < 0.5 and a["skeleton_j_err_l"] < 0.5 and a["ang_err"] < 0.1
    code, out, _ = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred))
    assert code == 0 and "within 30 m of a sensor" in out


@pytest.mark.parametrize("skeleton", ["sparkle_joints", "joints"], ids=["layout", "before-sparkle-joints"])
def test_the_skeleton_and_the_smpl_body_are_scored_apart(truth, tmp_path, capsys, skeleton):
    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt, sparkle=skeleton == "sparkle_joints")
    with np.load(pred / "bodies.npz") as f:
        arrays = dict(f)
    arrays[skeleton][:, :, 20, 2] += 0.24  # one wrist of the skeleton 240 mm high; the SMPL parameters exact
    with open(pred / "bodies.npz", "wb") as f:
        np.savez(f, **arrays)
    code, out, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--json")
    assert code == 0, err
    a = json.loads(out)["all"]
    assert a["j_err_g"] < 0.5 and a["j_err_l"] < 0.5 and a["v_err_l"] < 0.5
    assert abs(a["skeleton_j_err_g"] - 10) < 0.5 and abs(a["skeleton_j_err_l"] - 10) < 0.5  # 240 mm / 24 joints


def test_a_body_turned_about_the_vertical_scores_its_heading(truth, tmp_path, capsys):
    from scipy.spatial.transform import Rotation

    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt)
    with np.load(pred / "bodies.npz") as f:
        arrays = dict(f)
    go = arrays["global_orient"]  # tracks 7, 9, 12 = players 2, 3, 1
    for k, yaw in ((0, 180.0), (1, 60.0)):  # player 2 faces backwards, player 3 60 deg off; player 1 exact
        go[k] = (Rotation.from_euler("z", yaw, degrees=True) * Rotation.from_rotvec(go[k])).as_rotvec()
    with open(pred / "bodies.npz", "wb") as f:
        np.savez(f, **arrays)
    code, out, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--json")
    assert code == 0, err
    a = json.loads(out)["all"]
    assert abs(a["heading_err"] - 80.0) < 0.5  # (180 + 60 + 0) / 3
    assert abs(a["heading_flip"] - 100 / 3) < 0.1  # only the backwards one is flipped


@pytest.mark.parametrize("gap", [False, True], ids=["no-gap", "gap-after"])
def test_accel_err_scores_a_one_frame_jump_of_the_root_relative_joints(truth, tmp_path, capsys, gap):
    """A body turned 90 deg about its pelvis in one frame only: its root-relative joints jump by
    D there, so the second differences are D, -2D, D at frames 9, 10, 11 (over 0.1 s squared),
    against zero everywhere else; a jump of the whole body (transl) does not count in (L). With
    frame 11 missing, frames 10 and 12 lack a neighbour and are not scored: D at frame 9 only."""
    from scipy.spatial.transform import Rotation

    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt, drop_frames=(11,) if gap else ())
    with np.load(pred / "bodies.npz") as f:
        arrays = dict(f)
    turn = Rotation.from_euler("z", 90, degrees=True)
    arrays["global_orient"][2, 10] = (turn * Rotation.from_rotvec(arrays["global_orient"][2, 10])).as_rotvec()  # track 12 = player 1
    arrays["transl"][0, 5] += [0.3, 0.0, 0.0]  # track 7's whole body jumps in frame 5
    with open(pred / "bodies.npz", "wb") as f:
        np.savez(f, **arrays)
    code, out, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--json")
    assert code == 0, err
    local = gt["joints"][0, 10] - gt["joints"][0, 10, :1]  # player 1, frame 10, about the pelvis
    jump = np.linalg.norm(turn.apply(local) - local, axis=-1).mean() / 0.1**2  # m/s^2 at frames 9 and 11
    scored, total = (3 * (T - 5), jump) if gap else (3 * (T - 2), 4 * jump)  # the frames with both neighbours
    assert abs(json.loads(out)["all"]["accel_err_l"] - total / scored) < 0.01 * total / scored


def test_a_tracks_table_beside_the_bodies_breaks_down_by_points(truth, tmp_path, capsys):
    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt, drop_frames=(5,))
    with np.load(pred / "bodies.npz") as f:
        arrays = dict(f)
    arrays["sparkle_joints"][0] += [0.0, 0.1, 0.0]  # track 7 (player 2): its skeleton 100 mm off
    with open(pred / "bodies.npz", "wb") as f:
        np.savez(f, **arrays)
    rows = ["frame,timestamp_ns,track_id,x,y,z,vx,vy,length,width,height,n_points,confidence"]
    for f in range(T):
        for tid, n in ((7, 30), (9, 150), (12, 500), (99, 10)):  # 99: a track bodies.npz does not have
            rows.append(f"{f},{f * 100_000_000},{tid},0,0,0,0,0,1,1,1,{n},1")
    (pred / "tracks.csv").write_text("\n".join(rows) + "\n")
    code, out, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--json")
    assert code == 0, err
    b = json.loads(out)["by_points"]
    assert [r["n"] for r in b.values()] == [0, 0, T - 1, 0, T - 1, T - 1]  # 0-10, 10-25, 25-50, 50-100, 100-200, >=200
    assert abs(b["25-50 points"]["skeleton_j_err_g"] - 100) < 0.5 and b[">=200 points"]["skeleton_j_err_g"] < 0.5
    code, out, _ = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred))
    assert code == 0 and "| 100-200 points on the track |" in out
    (pred / "tracks.csv").write_text("frame,timestamp_ns\n1\n")
    code, _, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred))
    assert code == 1 and "tracks.csv" in err


def test_bad_and_mismatched_files(truth, tmp_path, capsys):
    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt)
    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip")
    for argv, name in ((["--gt", str(junk), "--pred", str(pred)], "junk.npz"),
                       (["--gt", str(folder / "gt.npz"), "--pred", str(junk)], "junk.npz"),
                       (["--gt", str(folder / "gt.npz"), "--pred", str(tmp_path / "nothing")], "nothing"),
                       (["--gt", str(pred / "bodies.npz"), "--pred", str(pred)], "bodies.npz")):
        code, out, err = _run(capsys, *argv)
        assert code == 1 and name in err and err.count("\n") == 1, (argv, err)
    far = tmp_path / "far"
    far.mkdir()
    with np.load(pred / "bodies.npz") as z:
        d = dict(z)
    d["timestamps_ns"] = d["timestamps_ns"] + 10**12  # another clock: nothing in common
    with open(far / "bodies.npz", "wb") as f:
        np.savez(f, **d)
    code, _, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(far))
    assert code == 1 and "no frame matches" in err


def test_interpolation_and_clear_views():
    i, w, inside = interpolation(np.array([0, 100, 200]), np.array([-60, -40, 40, 150, 200, 260]))
    assert i.tolist() == [0, 0, 0, 1, 1, 1] and np.allclose(w, [0, 0, 0.4, 0.5, 1, 1])
    assert inside.tolist() == [False, True, True, True, True, False]
    sensors = np.array([[0.0, 0.0, 5.0], [0.0, 20.0, 5.0]])
    pelvis = np.array([[[10.0, 0.0, 1.0], [5.0, 0.2, 1.0], [10.0, 10.0, 1.0]]])  # player 1 stands in front of player 0
    assert clear_views(pelvis, sensors).tolist() == [[1, 2, 2]]
    pelvis[0, 1] = np.nan  # absent players hide no one
    assert clear_views(pelvis, sensors)[0, 0] == 2


def test_motion_split_keeps_only_that_splits_trials():
    from sportcap.sim.samples import split_of
    from sportcap.sim.session import split_clips

    clips = library.read()
    val, train = split_clips(clips, "val"), split_clips(clips, "train")
    assert val and train and len(val) + len(train) == len(clips)
    assert {split_of(c.trial) for c in val} == {"val"} and not {c.trial for c in val} & {c.trial for c in train}
    assert split_clips(clips, None) is clips
    with pytest.raises(ValueError, match="train or val"):
        split_clips(clips, "test")


def test_a_fragment_overlapping_its_successor_scores_the_frames_it_alone_covers(truth, tmp_path, capsys):
    """Regression: a track that ended a few frames after its player's next track began was dropped
    whole, so which frames were scored depended on which fragment the Hungarian picked (that is,
    on the bodies' accuracy). Now every frame of the player is scored once."""
    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt)
    with np.load(pred / "bodies.npz") as f:
        arrays = dict(f)
    split = {}
    for name, a in arrays.items():
        if name in ("track_ids", "timestamps_ns"):
            continue
        tail = a[2:3].copy()  # track 12 follows player 1; track 30 takes over at frame 8, 12 ends at 11
        if a.shape[1:2] == (T,):  # per-frame arrays; betas are per track
            a[2, 12:], tail[0, :8] = np.nan, np.nan
        split[name] = np.concatenate([a, tail])
    split["track_ids"] = np.array([7, 9, 12, 30])
    split["timestamps_ns"] = arrays["timestamps_ns"]
    with open(pred / "bodies.npz", "wb") as f:
        np.savez(f, **split)
    code, out, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--json")
    assert code == 0, err
    s = json.loads(out)
    assert s["matched_tracks"] == 4 and s["matches"]["30"] == 1 and s["player_frames"] == 3 * T
    assert s["all"]["j_err_g"] < 0.5


def test_frames_a_track_spends_on_another_player_are_broken_down_apart(truth, tmp_path, capsys):
    """Tracks 7 and 9 swap players 2 and 3 for the last six frames (an identity switch in
    contact): those frames still count against the matched player, and the identity breakdown
    tells them from the frames where body capture alone is measured."""
    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt)
    with np.load(pred / "bodies.npz") as f:
        arrays = dict(f)
    for a in arrays.values():
        if a.ndim >= 2 and a.shape[1] == T:
            a[[0, 1], 14:] = a[[1, 0], 14:]
    with open(pred / "bodies.npz", "wb") as f:
        np.savez(f, **arrays)
    code, out, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--json", "--gate", "5")
    assert code == 0, err
    s = json.loads(out)
    assert s["matches"] == {"7": 2, "9": 3, "12": 1} and s["player_frames"] == 3 * T
    on, off = s["by_identity"]["on its player"], s["by_identity"]["off its player"]
    assert on["n"] == 3 * T - 12 and on["j_err_g"] < 0.5
    assert off["n"] == 12 and off["j_err_g"] > 10_000  # the other player's body, 12 m away
    code, out, err = _run(capsys, "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--gate", "5")
    assert "| track off its player in the frame | 12 |" in out


def test_pose_oracles_put_each_part_right_in_turn(truth, tmp_path):
    """tools/pose_oracles.py: with the true rotations and shape only the translation's error is
    left; on the true pelvis nothing is."""
    import subprocess
    import sys

    from scipy.spatial.transform import Rotation

    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt, offset=(0.06, -0.08, 0.0))  # 100 mm off
    with np.load(pred / "bodies.npz") as f:
        arrays = dict(f)
    arrays["global_orient"] = (Rotation.from_euler("z", 60, degrees=True)
                               * Rotation.from_rotvec(arrays["global_orient"].reshape(-1, 3))).as_rotvec().reshape(3, T, 3).astype(np.float32)
    arrays["body_pose"][..., 45:48] += 0.5  # a shoulder off
    arrays["betas"] = arrays["betas"] + 1.0  # other proportions
    with open(pred / "bodies.npz", "wb") as f:
        np.savez(f, **arrays)
    cmd = [sys.executable, "tools/pose_oracles.py", "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--json"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    rows = {k: v["all"] for k, v in json.loads(done.stdout).items()}
    assert rows["as captured"]["j_err_l"] > 20 and rows["as captured"]["heading_err"] > 59
    assert rows["true global orientation"]["heading_err"] < 0.1 and rows["true global orientation"]["j_err_l"] > 1
    # the body was only turned about the vertical: facing it back undoes that exactly
    assert rows["true heading"]["heading_err"] < 0.1
    assert abs(rows["true heading"]["ang_err"] - rows["true global orientation"]["ang_err"]) < 0.05
    assert rows["all true rotations"]["ang_err"] < 0.1 and rows["all true rotations"]["j_err_l"] > 1  # the shape is off
    s = rows["all true rotations and shape"]
    assert s["j_err_l"] < 0.5 and s["v_err_l"] < 0.5 and s["ang_err"] < 0.1
    # the exact body on the captured pelvis: every joint and vertex off by the same translation
    assert s["j_err_g"] > 50 and abs(s["j_err_g"] - s["v_err_g"]) < 0.5
    assert rows["true pelvis"]["j_err_g"] < rows["as captured"]["j_err_g"]
    # the true pelvis, then the true rotations and shape (which keep the pelvis): exact
    code = ("import sys, json; sys.path.insert(0, 'tools'); import pose_oracles as o; "
            "from sportcap.body.model import load_body_model; from sportcap.evaluate.pose import read_ground_truth, evaluate_pose, sensor_positions; "
            "from sportcap.export.bodies import read_bodies; "
            f"gt = read_ground_truth({str(folder / 'gt.npz')!r}); pred = read_bodies({str(pred / 'bodies.npz')!r}); b = load_body_model(); "
            "q = o.oracle_bodies(gt, o.oracle_bodies(gt, pred, {7: 2, 9: 3, 12: 1}, b)['true pelvis'], {7: 2, 9: 3, 12: 1}, b)['all true rotations and shape']; "
            f"print(json.dumps(evaluate_pose(gt, q, sensor_positions({str(folder / 'gt.npz')!r}), body_model=b)['all']))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    exact = json.loads(done.stdout.strip().splitlines()[-1])
    assert exact["j_err_g"] < 0.5 and exact["v_err_g"] < 0.5 and exact["j_err_l"] < 0.5


def _study_rows(out: str) -> dict[str, list[float]]:
    """smooth_study's score rows: {name: [J Err(L), J Err(G), Ang Err, Accel Err(L)]}."""
    return {line[:16].strip(): [float(x) for x in line[16:].split()] for line in out.splitlines() if line[:16].strip().startswith(("as run", "weight"))}


def test_smooth_study_scores_a_run_smoothed_offline(truth, tmp_path):
    """tools/smooth_study.py: the exact bodies score 0 as run; with per-frame noise on every
    rotation (what the network leaves), the smoothed bodies jitter less than the noisy ones."""
    import subprocess
    import sys

    folder, gt = truth
    pred = _bodies(tmp_path / "pred", gt)
    cmd = [sys.executable, "tools/smooth_study.py", "--gt", str(folder / "gt.npz"), "--pred", str(pred), "--weights", "0.25"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    rows = _study_rows(done.stdout)
    assert max(rows["as run"]) < 0.5 and set(rows) == {"as run", "weight 0.25"}
    with np.load(pred / "bodies.npz") as f:
        arrays = dict(f)
    rng = np.random.default_rng(1)
    arrays["body_pose"] = arrays["body_pose"] + rng.normal(0, 0.1, arrays["body_pose"].shape).astype(np.float32)
    with open(pred / "bodies.npz", "wb") as f:
        np.savez(f, **arrays)
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    rows = _study_rows(done.stdout)
    assert rows["weight 0.25"][3] < 0.9 * rows["as run"][3], rows  # Accel Err(L)
    assert "seams with a joint more than 150 deg" in done.stdout


def test_body_cue_spread_bone_lengths_and_windows():
    """tools/body_cue_spread.py: bone lengths from joints (left and right averaged) and the medians
    of w-frame windows, NaN frames left out."""
    from conftest import load_tool

    tool = load_tool("body_cue_spread")
    joints = np.zeros((1, 1, 24, 3))
    joints[..., 4, 2], joints[..., 5, 2] = -0.40, -0.44  # knees below hips at the origin: femurs 0.40 and 0.44 m
    assert np.isclose(tool.bone_lengths(joints)["femur"][0, 0], 0.42)
    v = np.array([[1.0, 2.0, 3.0, 10.0, np.nan, 30.0, 7.0]])
    assert np.allclose(tool.window_medians(v, 3), [[2.0, 20.0]])  # the 7th frame is in no whole window


def test_contact_cues_heading_spells_and_decisions():
    """tools/contact_cues.py: the hips' facing direction, the spells of contact between players, and
    a spell decided right by a cue that stays with each player and wrong by one they trade."""
    from conftest import load_tool

    tool = load_tool("contact_cues")
    joints = np.zeros((1, 1, 24, 3))
    joints[..., 1, :2], joints[..., 2, :2] = (0.0, 0.1), (0.0, -0.1)  # left hip at +y: facing +x
    assert np.isclose(tool.heading(joints)[0, 0], 0.0)
    xy = np.zeros((2, 10, 2))
    xy[1, :, 0] = [2, 2, 0.5, 0.4, 0.5, 2, 2, 0.3, 2, 2]
    assert tool.spells(xy, 0.6) == [(0, 1, 2, 4), (0, 1, 7, 7)]
    kept = np.zeros((2, 10, 1))
    kept[1] = 1.0  # each player keeps his value through the spell at frames 4-5
    assert tool.decide(kept, 0, 1, 4, 5, 2) < 0
    traded = kept.copy()
    traded[:, 6:] = traded[::-1, 6:]
    assert tool.decide(traded, 0, 1, 4, 5, 2) > 0
    assert tool.decide(kept, 0, 1, 1, 5, 2) is None  # the window before is cut by the log's start
    assert abs(tool.decide(np.ones((2, 10, 1)), 0, 1, 4, 5, 2)) < tool.TIE  # alike: a tie, neither way
