"""sportcap.motion: BVH / DeepMimic readers and their mapping onto SMPL's 24 joints."""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import MOCAP

from sportcap.body.skeleton import JOINT_NAMES
from sportcap.motion import bvh, deepmimic
from sportcap.motion.sources import FAMILIES, MotionFormatError, load_source

DATA = Path(MOCAP)
J = {n: i for i, n in enumerate(JOINT_NAMES)}
# Files whose frame 0 is a T-pose put before the motion (checked by eye and by the frame-0 jump).
TPOSE_FRAME0 = {f"bvh_iclone_cc/007_{k}.bvh" for k in ("03", "04", "05", "06", "07", "08", "10", "11", "12")}
TPOSE_FRAME0 |= {"bvh_cgspeed_daz/10_01.bvh", "bvh_cgspeed_daz/11_01.bvh", "bvh_cgspeed_daz/14_19.bvh",
                 "bvh_makehuman/02_03.bvh", "bvh_makehuman/05_01.bvh"}

needs_data = pytest.mark.skipif(not (DATA / "MANIFEST.tsv").exists(), reason="CMU mocap data not present")


def _manifest():
    with open(DATA / "MANIFEST.tsv", newline="") as f:
        return list(csv.DictReader(f, delimiter="\t"))


@pytest.fixture(scope="module")
def clips():
    return [(row, load_source(DATA / row["path"])) for row in _manifest()]


def _length(x, a, b):
    return np.linalg.norm(x[..., J[a], :] - x[..., J[b], :], axis=-1)


def _forward(x):
    """Facing direction `... x 3` from the hips: (left_hip - right_hip) x up."""
    f = np.cross(x[..., J["left_hip"], :] - x[..., J["right_hip"], :], [0.0, 0.0, 1.0])
    return f / np.linalg.norm(f, axis=-1, keepdims=True)


@needs_data
def test_every_manifest_clip_loads(clips):
    assert len(clips) == 146
    seen = set()
    for row, m in clips:
        folder = row["path"].split("/")[0]
        assert m.family == folder.removeprefix("bvh_"), row["path"]
        seen.add(m.family)
        assert m.name == Path(row["path"]).stem
        dropped = 1 if row["path"] in TPOSE_FRAME0 else 0
        T = int(row["frames"]) - dropped
        assert m.joints.shape == (T, 24, 3) and m.joints.dtype == np.float64, row["path"]
        assert m.rotations.shape == (T, 24, 3, 3) and m.ref_joints.shape == (24, 3)
        assert m.present.shape == (24,) and m.present.dtype == bool
        assert abs(m.fps - float(row["fps"])) < 0.01, (row["path"], m.fps)
        for a in (m.joints, m.rotations, m.ref_joints):
            assert np.isfinite(a).all(), row["path"]
        # Every rig measures the limbs' main joints.
        for n in ("pelvis", "left_hip", "right_knee", "left_ankle", "right_shoulder", "left_elbow"):
            assert m.present[J[n]], (row["path"], n)
    assert seen == set(FAMILIES)


@needs_data
def test_rotations_are_proper_and_carry_the_bones(clips):
    for row, m in clips:
        R = m.rotations
        err = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max()
        assert err < 1e-9, row["path"]
        assert np.allclose(np.linalg.det(R), 1.0, atol=1e-9), row["path"]
        # A child rigidly attached to its joint's segment follows D_j: c(t) - j(t) = D_j(t) (c_ref - j_ref).
        for joint, child in (("left_knee", "left_ankle"), ("right_elbow", "right_wrist"), ("left_ankle", "left_foot")):
            bone = m.joints[:, J[child]] - m.joints[:, J[joint]]
            ref = m.ref_joints[J[child]] - m.ref_joints[J[joint]]
            assert np.allclose(bone, m.rotations[:, J[joint]] @ ref, atol=1e-6), (row["path"], joint)


@needs_data
def test_bone_lengths_and_standing_height(clips):
    for row, m in clips:
        x = m.joints
        med = {(a, b): np.median(_length(x, a, b)) for a, b in (
            ("left_hip", "left_knee"), ("right_hip", "right_knee"), ("left_knee", "left_ankle"),
            ("left_shoulder", "left_elbow"), ("right_elbow", "right_wrist"), ("left_wrist", "left_hand"),
            ("left_ankle", "left_foot"), ("left_hip", "right_hip"), ("left_shoulder", "right_shoulder"))}
        ranges = {
            ("left_hip", "left_knee"): (0.35, 0.55), ("right_hip", "right_knee"): (0.35, 0.55),
            ("left_knee", "left_ankle"): (0.33, 0.52), ("left_shoulder", "left_elbow"): (0.20, 0.35),
            ("right_elbow", "right_wrist"): (0.17, 0.30), ("left_wrist", "left_hand"): (0.06, 0.13),
            ("left_ankle", "left_foot"): (0.08, 0.18), ("left_hip", "right_hip"): (0.12, 0.30),
            ("left_shoulder", "right_shoulder"): (0.20, 0.50),
        }
        for bone, (lo, hi) in ranges.items():
            assert lo < med[bone] < hi, (row["path"], bone, med[bone])
        # Rigid source bones keep their length in every frame.
        assert np.ptp(_length(x, "left_knee", "left_ankle")) < 1e-6, row["path"]
        # Stature ~ legs + pelvis-to-head chain + ankle height and skull above the head joint (~0.2 m).
        # cgspeed's CMU rigs give the lowest (their thorax bone has zero length).
        trunk = sum(np.median(_length(x, a, b)) for a, b in (
            ("pelvis", "spine1"), ("spine1", "spine2"), ("spine2", "spine3"), ("spine3", "neck"), ("neck", "head")))
        hips = 0.5 * (x[:, J["left_hip"], 2] + x[:, J["right_hip"], 2])
        height = (med[("left_hip", "left_knee")] + med[("left_knee", "left_ankle")] + trunk
                  + max(np.median(x[:, J["pelvis"], 2] - hips), 0.0) + 0.2)
        assert 1.45 < height < 1.95, (row["path"], height)


@needs_data
def test_left_is_the_subjects_left(clips):
    pooled = []
    for row, m in clips:
        # In the reference pose (a standing pose for every rig) both feet point forward of the hips.
        ref_fwd = _forward(m.ref_joints)
        for side in ("left", "right"):
            toe = m.ref_joints[J[f"{side}_foot"]] - m.ref_joints[J[f"{side}_ankle"]]
            assert toe @ ref_fwd > 0.5 * np.linalg.norm(toe), (row["path"], side)
        # Left joints lie on the left of the body axis, in every frame of the motion.
        lat = np.cross([0.0, 0.0, 1.0], _forward(m.joints))
        for n in ("shoulder", "hip", "collar"):
            d = m.joints[:, J[f"left_{n}"]] - m.joints[:, J[f"right_{n}"]]
            assert ((d * lat).sum(-1) > 0).mean() > 0.95, (row["path"], n)
        toes = [((m.joints[:, J[f"{s}_foot"]] - m.joints[:, J[f"{s}_ankle"]]) * _forward(m.joints)).sum(-1) > 0
                for s in ("left", "right")]
        if "walk" in row["tags"].split(","):
            assert min(t.mean() for t in toes) > 0.8, row["path"]
        pooled.extend(toes)
    assert np.concatenate(pooled).mean() > 0.85


@needs_data
def test_spine_and_head_order_in_reference():
    for path in ("bvh_iclone_cc/001_01.bvh", "bvh_cgspeed_daz/10_01.bvh", "bvh_cgspeed_max/131_01.bvh",
                 "bvh_cgspeed_mb/02_01.bvh", "bvh_makehuman/02_03.bvh", "deepmimic/cmu01-09/02/02_01.txt"):
        z = load_source(DATA / path).ref_joints[:, 2]
        chain = [z[J[n]] for n in ("pelvis", "spine1", "spine2", "spine3", "neck", "head")]
        assert np.all(np.diff(chain) > 0), (path, chain)
        assert z[J["left_ankle"]] < z[J["left_knee"]] < z[J["left_hip"]], path


def _write_bvh_copy(src: Path, dst: Path, edit) -> Path:
    """Copy a BVH with its MOTION rows (list of lists of str) passed through edit(rows)."""
    lines = src.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().startswith("Frame Time"))
    rows = edit([ln.split() for ln in lines[k + 1:] if ln.strip()])
    lines[k - 1] = f"Frames: {len(rows)}"
    dst.write_text("\n".join(lines[:k + 1] + [" ".join(r) for r in rows]) + "\n")
    return dst


@needs_data
def test_reference_frame_gives_identity(tmp_path):
    def assert_is_ref(m, t):
        assert np.allclose(m.rotations[t], np.eye(3), atol=1e-9)
        assert np.allclose(m.joints[t], m.ref_joints, atol=1e-9)

    # T-pose-frame family: a later copy of frame 0 is the reference pose.
    def repeat_frame0(rows):
        rows[2] = list(rows[0])
        return rows
    m = load_source(_write_bvh_copy(DATA / "bvh_cgspeed_daz/10_01.bvh", tmp_path / "daz.bvh", repeat_frame0))
    assert m.joints.shape[0] == 801
    assert_is_ref(m, 1)

    # Zero-channel reference: an all-zero row is the rest pose.
    def zero_row(rows):
        rows[5] = ["0"] * len(rows[5])
        return rows
    assert_is_ref(load_source(_write_bvh_copy(DATA / "bvh_cgspeed_mb/02_01.bvh", tmp_path / "mb.bvh", zero_row)), 5)

    # CC files without a T-pose frame use the CC bind T-pose, which is 007_03's frame 0.
    tpose = (DATA / "bvh_iclone_cc/007_03.bvh").read_text().splitlines()
    tpose = tpose[next(i for i, ln in enumerate(tpose) if ln.startswith("Frame Time")) + 1].split()

    def cc_tpose(rows):
        rows[3] = tpose
        return rows
    m = load_source(_write_bvh_copy(DATA / "bvh_iclone_cc/001_01.bvh", tmp_path / "cc.bvh", cc_tpose))
    assert np.allclose(m.rotations[3], np.eye(3), atol=1e-4)  # the table keeps 3 decimals of a degree
    rel = m.joints[3] - m.joints[3, 0]
    assert np.allclose(rel, m.ref_joints - m.ref_joints[0], atol=1e-4)
    ref_tpose = load_source(DATA / "bvh_iclone_cc/007_03.bvh").ref_joints
    assert np.allclose(m.ref_joints - m.ref_joints[0], ref_tpose - ref_tpose[0], atol=1e-4)

    # DeepMimic: identity joint rotations with the root at the origin.
    dm_dir = tmp_path / "dm"
    shutil.copytree(DATA / "deepmimic/_character", dm_dir / "_character")
    n = 44
    ident = [0.0333, 0, 0, 0, 1, 0, 0, 0] + [1, 0, 0, 0] * 3 + [0] + [1, 0, 0, 0] * 2 + [0]
    ident += [1, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0]
    assert len(ident) == n
    text = (DATA / "deepmimic/cmu01-09/02/02_01.txt").read_text()
    first = next(ln for ln in text.splitlines() if ln.lstrip().startswith("[ "))
    (dm_dir / "ident.txt").write_text(text.replace(first, "[" + ", ".join(map(str, ident)) + "],", 1))
    assert_is_ref(load_source(dm_dir / "ident.txt"), 0)


TINY_BVH = (
    "HIERARCHY\r\n"
    "ROOT Hips\r\n"
    "{\r\n"
    "\tOFFSET 0 100 0\r\n"
    "\tCHANNELS 6 Zrotation Xposition Xrotation Yposition Yrotation Zposition\r\n"
    "\tJOINT Knee\r\n"
    "\t{\r\n"
    "\t\tOFFSET 0 -10 0\r\n"
    "\t\tCHANNELS 3 Xrotation Yrotation Zrotation\r\n"
    "\t\tEnd Site\r\n"
    "\t\t{\r\n"
    "\t\t\tOFFSET 0 -5 0\r\n"
    "\t\t}\r\n"
    "\t}\r\n"
    "}\r\n"
    "MOTION\r\n"
    "Frames: 3\r\n"
    "Frame Time: 0.1\r\n"
    # Z  Xp  X  Yp  Y  Zp | X Y Z
    "0\t1\t0\t2\t0\t3\t0\t0\t0\r\n"
    "90\t1\t0\t2\t0\t3\t0\t0\t90\r\n"
    "90\t0\t90\t0\t0\t0\t0\t0\t0\r\n"
)


def test_tiny_bvh_forward_kinematics(tmp_path):
    path = tmp_path / "tiny.bvh"
    path.write_bytes(TINY_BVH.encode())
    d = bvh.read(path)
    assert d.names == ("Hips", "Knee", "Knee/End")
    assert d.num_frames == 3 and d.frame_time == pytest.approx(0.1)
    pos, rot = bvh.forward_kinematics(d)
    # Frame 0: no rotation; the position channels replace the root OFFSET.
    assert np.allclose(pos[0], [[1, 2, 3], [1, -8, 3], [1, -13, 3]])
    # Frame 1: root Rz(90) sends the knee offset (0,-10,0) to (10,0,0); the knee's own Rz(90) makes
    # Rz(180), which sends the end offset (0,-5,0) to (0,5,0).
    assert np.allclose(pos[1], [[1, 2, 3], [11, 2, 3], [11, 7, 3]])
    assert np.allclose(rot[1, 2], [[-1, 0, 0], [0, -1, 0], [0, 0, 1]])
    # Frame 2: channels Z then X compose intrinsically, R = Rz(90) @ Rx(90): (0,-10,0) -> (0,0,-10).
    # (The extrinsic order would give (10,0,0).)
    assert np.allclose(pos[2], [[0, 0, 0], [0, 0, -10], [0, 0, -15]])
    expected = bvh.axis_rotation("Z", np.array(90.0)) @ bvh.axis_rotation("X", np.array(90.0))
    assert np.allclose(rot[2, 0], expected)
    # A rig matching no family is refused by load_source, naming the file.
    with pytest.raises(MotionFormatError, match="tiny.bvh.*no known families"):
        load_source(path)


@needs_data
def test_tiny_deepmimic_forward_kinematics(tmp_path):
    shutil.copytree(DATA / "deepmimic/_character", tmp_path / "_character")
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    ident = [1, 0, 0, 0]
    # root at (0, 1, 0) turned 90 degrees about +y; right knee bent by -90 degrees; all else identity.
    frame = [0.05, 0, 1, 0, c, 0, s, 0] + ident * 3 + [-np.pi / 2] + ident * 2 + [0] + ident + [0] + ident * 2 + [0]
    (tmp_path / "tiny.txt").write_text(json.dumps({"Loop": "none", "Frames": [[float(v) for v in frame]]}))
    d = deepmimic.read(tmp_path / "tiny.txt")
    pos, _ = deepmimic.forward_kinematics(d)
    p = {n: pos[0, d.index(n)] for n in ("right_hip", "right_knee", "right_ankle")}
    # Ry(90) sends the hip offset (0, 0, 0.084887) to (0.084887, 0, 0); the thigh hangs straight down;
    # Rz(-90) turns the shank (0, -0.40987, 0) to (-0.40987, 0, 0), which Ry(90) sends to (0, 0, 0.40987).
    assert np.allclose(p["right_hip"], [0.084887, 1, 0])
    assert np.allclose(p["right_knee"], [0.084887, 1 - 0.421546, 0])
    assert np.allclose(p["right_ankle"], [0.084887, 1 - 0.421546, 0.40987])
    m = load_source(tmp_path / "tiny.txt")
    assert m.fps == 20.0 and m.joints.shape == (1, 24, 3)
    assert np.allclose(m.joints[0, J["right_ankle"]], [0.084887, -0.40987, 1 - 0.421546])  # Z-up


@needs_data
def test_user_file_recognised_by_joint_names(tmp_path):
    src = DATA / "bvh_cgspeed_daz/14_19.bvh"
    dst = tmp_path / "my_capture" / "take.bvh"
    dst.parent.mkdir()
    shutil.copy(src, dst)
    m = load_source(dst)  # 2,727 frames
    assert m.family == "cgspeed_daz" and m.name == "take"
    with pytest.raises(MotionFormatError, match="rig is cgspeed_daz, not cgspeed_mb"):
        load_source(dst, family="cgspeed_mb")


def _bad_bvh(tmp_path, name, edit_text):
    text = (DATA / "bvh_cgspeed_mb/02_01.bvh").read_text()
    path = tmp_path / name
    path.write_text(edit_text(text))
    return path


@needs_data
@pytest.mark.parametrize("name, edit, message", [
    ("truncated_rows.bvh", lambda t: "\n".join(t.splitlines()[:-10]) + "\n", r"truncated: 333 frame rows, header declares 343"),
    ("truncated_row.bvh", lambda t: t.rstrip()[:-40] + "\n", r"\(line \d+\): truncated row"),
    ("unknown_channel.bvh", lambda t: t.replace("Yrotation", "Wrotation", 1), r"\(line 5\): unknown channel name 'Wrotation'"),
    ("nan.bvh", lambda t: t.replace("-13.081670", "nan", 1), r"\(line 188\): NaN or infinite"),
    ("inf.bvh", lambda t: t.replace("-13.081670", "inf", 1), r"\(line 188\): NaN or infinite"),
    ("empty_motion.bvh", lambda t: t[:t.index("MOTION") + 6] + "\n", r"empty MOTION section"),
    ("zero_frames.bvh", lambda t: t[:t.index("Frames:")] + "Frames: 0\nFrame Time: 0.008333\n", r"empty MOTION section"),
    ("not_bvh.bvh", lambda t: "Hello, this is a text file.\n", r"not a BVH"),
    ("garbage.bvh", lambda t: t.replace("-13.081670", "1.2.3", 1), r"\(line 188\): non-numeric value '1.2.3'"),
])
def test_bad_bvh_raises_motion_format_error(tmp_path, name, edit, message):
    path = _bad_bvh(tmp_path, name, edit)
    for reader in (bvh.read, load_source):
        with pytest.raises(MotionFormatError, match=message) as e:
            reader(path)
        assert str(path) in str(e.value) and "\n" not in str(e.value)
        assert isinstance(e.value, ValueError)


def test_not_a_motion_file(tmp_path):
    path = tmp_path / "picture.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    with pytest.raises(MotionFormatError, match="picture.png: not a BVH or DeepMimic"):
        load_source(path)
    with pytest.raises(MotionFormatError, match="picture.png"):
        bvh.read(path)
    with pytest.raises(MotionFormatError, match="picture.png"):
        deepmimic.read(path)


@needs_data
@pytest.mark.parametrize("name, edit, message", [
    ("truncated.txt", lambda t: t[: len(t) // 2], r"truncated\.txt \(line \d+\): truncated"),
    ("short_frame.txt", lambda t: t.replace("0.03333333333333333, ", "", 1), r"\(line 5\): frame 0 has 43 values, expected 44"),
    ("nan.txt", lambda t: t.replace("-1.5268993567046842", "NaN", 1), r"\(line 5\): NaN or infinite value in frame 0"),
    ("no_frames.txt", lambda t: '{"Loop": "none"}', r"no \"Frames\" list"),
])
def test_bad_deepmimic_raises_motion_format_error(tmp_path, name, edit, message):
    shutil.copytree(DATA / "deepmimic/_character", tmp_path / "_character")
    path = tmp_path / name
    path.write_text(edit((DATA / "deepmimic/cmu01-09/02/02_01.txt").read_text()))
    for reader in (deepmimic.read, load_source):
        with pytest.raises(MotionFormatError, match=message) as e:
            reader(path)
        assert str(path) in str(e.value)


@needs_data
def test_deepmimic_without_character_file(tmp_path):
    path = tmp_path / "clip.txt"
    shutil.copy(DATA / "deepmimic/cmu01-09/02/02_01.txt", path)
    with pytest.raises(MotionFormatError, match="clip.txt: no DeepMimic character file"):
        load_source(path)
    m = deepmimic.read(path, character=DATA / "deepmimic/_character/humanoid3d_jumper60kg.txt")
    assert m.num_frames == 85
