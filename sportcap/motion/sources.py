"""Mocap files -> source joint data for SMPL's 24 joints.

`load_source(path)` reads a BVH or DeepMimic file, recognises its rig by joint names, maps every SMPL
joint to a source joint (or fills it from the source skeleton), and returns positions in metres and
segment rotations relative to a reference pose, in a Z-up world: (x, y, z)_zup = (x, -z, y)_src.

Reference pose. A frame 0 that is a T-pose inserted before the motion (arms out sideways, legs down,
and a jump to frame 1 far larger than the motion's own frame-to-frame change) is used as the
reference and dropped. Otherwise the reference is the zero-channel rest pose from the OFFSETs
(DeepMimic: identity rotations), except for the CC rig, whose zero-channel pose is degenerate (every
bone lies along its parent's +Y), so it gets the CC bind T-pose below.
What the CMU data here does (checked frame 0 against frame 1 and the arm direction, every file):
  cgspeed_daz  all files: T-pose frame 0, and frames 1-4 blend from it into the motion (a filter
               run across the T-pose; the blend stays in the output, trim it if it matters)
  makehuman    all files: same as cgspeed_daz (same CMU conversion, more bones)
  iclone_cc    only 007_03..007_12: T-pose frame 0 at the origin; the other 48 files start in the
               motion (at the origin), despite the README
  cgspeed_mb   no T-pose frame (frame 0 is an ordinary motion frame, despite the README); zero-channel
               rest is a T-pose with CMU's legs 20 degrees apart
  cgspeed_max  no T-pose frame; zero-channel rest has arms down and legs 20 degrees apart
  deepmimic    no T-pose frame; identity rest has arms hanging down
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sportcap.body.skeleton import JOINT_NAMES
from sportcap.errors import InputError


class MotionFormatError(InputError):
    """A motion file that cannot be read: the message names the file, the problem and the line."""


# bvh/deepmimic import MotionFormatError from here, so they are imported after it.
from sportcap.motion import bvh, deepmimic  # noqa: E402

FAMILIES = ("iclone_cc", "cgspeed_daz", "cgspeed_max", "cgspeed_mb", "makehuman", "deepmimic")

# (x, y, z)_zup = C @ (x, y, z)_yup
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

HAND_LENGTH = 0.085   # m, wrist to SMPL's hand joint (about the knuckles)
PELVIS_ABOVE_HIPS = 0.011  # metres; the default body model's pelvis joint above its hip midpoint
SPINE3_FRACTION = 0.22  # SMPL's spine3 sits about 22% of the way from spine2 to neck
COLLAR_FRACTION = 0.45  # and its collars about 45% of the way from the clavicle root to the shoulder


@dataclass(frozen=True)
class SourceMotion:
    """One mocap clip as source data for SMPL's 24 joints (JOINT_NAMES order)."""

    name: str               # file stem, e.g. "02_01"
    path: str
    family: str             # one of FAMILIES
    fps: float              # true frame rate
    joints: np.ndarray      # T x 24 x 3 metres, Z-up
    rotations: np.ndarray   # T x 24 x 3 x 3, D_j(t) = G_j(t) @ G_j(ref)^T, Z-up
    ref_joints: np.ndarray  # 24 x 3 reference-pose positions, Z-up metres
    present: np.ndarray     # 24 bool: measured by the source (False: filled)


# Filled joints: a point fixed in the frame of a source node ("host"), placed in the reference pose.
@dataclass(frozen=True)
class Lerp:
    """a + t (b - a), carried by host (default a)."""
    a: str
    b: str
    t: float
    host: str | None = None


@dataclass(frozen=True)
class Ray:
    """start + length * unit(b - a), carried by host."""
    start: str
    a: str
    b: str
    length: float
    host: str


@dataclass(frozen=True)
class Local:
    """A fixed offset (metres, source axes) in host's frame."""
    host: str
    offset: tuple[float, float, float]


Spec = str | Lerp | Ray | Local


@dataclass(frozen=True)
class Rig:
    family: str
    unit: float                  # metres per file unit
    joints: dict[str, Spec]      # SMPL joint name -> source node name (measured) or fill


def _sided(table: dict[str, Spec], left: dict[str, str], right: dict[str, str]) -> dict[str, Spec]:
    """Expand {"*_knee": "{S}Knee"}-style templates into left_/right_ entries, S from left/right."""
    out: dict[str, Spec] = {}
    for key, spec in table.items():
        if not key.startswith("*"):
            out[key] = spec
            continue
        for side, subs in (("left", left), ("right", right)):
            def fmt(s: str) -> str:
                return s.format(**subs)  # noqa: B023 (used in this pass)
            if isinstance(spec, str):
                s = fmt(spec)
            elif isinstance(spec, Lerp):
                s = Lerp(fmt(spec.a), fmt(spec.b), spec.t, spec.host and fmt(spec.host))
            else:
                s = Ray(fmt(spec.start), fmt(spec.a), fmt(spec.b), spec.length, fmt(spec.host))
            out[side + key[1:]] = s
    return {name: out[name] for name in JOINT_NAMES}


def _trunk(pelvis: str, spine1: str, spine2: str, neck: str, head: str) -> dict[str, Spec]:
    """The centre line of a rig: spine3 (SMPL's chest joint) lies between spine2 and the neck."""
    return {"pelvis": pelvis, "spine1": spine1, "spine2": spine2,
            "spine3": Lerp(spine2, neck, SPINE3_FRACTION), "neck": neck, "head": head}


# SMPL spine1/spine2/spine3 = low back / mid back / chest. Each map picks the source joints nearest
# those heights; hands use a finger-base joint where the rig has one at knuckle distance.
RIGS = (
    Rig("iclone_cc", 0.01, _sided({
        # the pelvis is CC_Base_Hip: CC_Base_Pelvis is rigidly fixed to it in every file
        **_trunk("CC_Base_Hip", "CC_Base_Spine01", "CC_Base_Spine02", "CC_Base_NeckTwist01", "CC_Base_Head"),
        "*_hip": "CC_Base_{S}_Thigh",
        "*_knee": "CC_Base_{S}_Calf",
        "*_ankle": "CC_Base_{S}_Foot",
        "*_foot": "CC_Base_{S}_ToeBase",
        "*_collar": "CC_Base_{S}_Clavicle",
        "*_shoulder": "CC_Base_{S}_Upperarm",
        "*_elbow": "CC_Base_{S}_Forearm",
        "*_wrist": "CC_Base_{S}_Hand",
        "*_hand": "CC_Base_{S}_Mid1",
    }, {"S": "L"}, {"S": "R"})),
    Rig("cgspeed_daz", 0.01, _sided({
        **_trunk("hip", "abdomen", "chest", "neck", "head"),
        "*_hip": "{s}Thigh",
        "*_knee": "{s}Shin",
        "*_ankle": "{s}Foot",
        "*_foot": "{s}Foot/End",  # no toe joint; the foot's End Site is at the toe base
        "*_collar": "{s}Collar",
        "*_shoulder": "{s}Shldr",
        "*_elbow": "{s}ForeArm",
        "*_wrist": "{s}Hand",
        "*_hand": "{s}Mid1",
    }, {"s": "l"}, {"s": "r"})),
    Rig("makehuman", 0.01, _sided({
        **_trunk("hip", "abdomen", "chest", "neck", "head"),
        "*_hip": "{s}hip",
        "*_knee": "{s}knee",
        "*_ankle": "{s}foot",
        "*_foot": "toe3-1.{s}",
        "*_collar": "{s}collar",
        "*_shoulder": "{s}shoulder",
        "*_elbow": "{s}elbow",
        "*_wrist": "{s}hand",
        "*_hand": "finger3-1.{s}",
    }, {"s": "l"}, {"s": "r"})),
    # cgspeed's CMU rigs put the clavicle joint on the spine and the finger joints 4 cm past the
    # wrist, so collars and hands are filled along those segments.
    Rig("cgspeed_max", 0.056444, _sided({
        **_trunk("Hips", "Chest", "Chest2", "Neck", "Head"),
        "*_hip": "{S}Hip",
        "*_knee": "{S}Knee",
        "*_ankle": "{S}Ankle",
        "*_foot": "{S}Toe",
        "*_collar": Lerp("{S}Collar", "{S}Shoulder", COLLAR_FRACTION),
        "*_shoulder": "{S}Shoulder",
        "*_elbow": "{S}Elbow",
        "*_wrist": "{S}Wrist",
        "*_hand": Ray("{S}Wrist", "{s}hand", "{L}Fingers", HAND_LENGTH, "{s}hand"),
    }, {"S": "Left", "s": "l", "L": "L"}, {"S": "Right", "s": "r", "L": "R"})),
    Rig("cgspeed_mb", 0.056444, _sided({
        **_trunk("Hips", "Spine", "Spine1", "Neck1", "Head"),  # "Neck" sits at Spine1, below the shoulders
        "*_hip": "{S}UpLeg",
        "*_knee": "{S}Leg",
        "*_ankle": "{S}Foot",
        "*_foot": "{S}ToeBase",
        "*_collar": Lerp("{S}Shoulder", "{S}Arm", COLLAR_FRACTION),
        "*_shoulder": "{S}Arm",
        "*_elbow": "{S}ForeArm",
        "*_wrist": "{S}Hand",
        "*_hand": Ray("{S}Hand", "{S}FingerBase", "{S}HandIndex1", HAND_LENGTH, "{S}FingerBase"),
    }, {"S": "Left"}, {"S": "Right"})),
)

# CC3 base rig bind T-pose: local (Z, Y, X) Euler degrees of the joints above every mapped CC joint,
# as in the T-pose frame 0 of bvh_iclone_cc/007_03..007_12 (one CC character for all these files).
CC_BIND_POSE = {
    "Hip": (-0.193, 0.0, 0.0),
    "Pelvis": (0.0, 0.0, 11.770),
    "Waist": (0.193, 0.0, 16.235),
    "Spine01": (0.0, 0.0, -21.250),
    "Spine02": (0.001, -0.002, -5.312),
    "NeckTwist01": (-0.002, -0.003, 21.556),
    "NeckTwist02": (-0.001, -0.001, -1.593),
    "Head": (0.0, 0.004, -9.649),
    "L_Thigh": (179.921, 0.061, 16.602),
    "L_Calf": (-0.063, -0.102, -9.460),
    "L_Foot": (-0.644, -6.130, 81.773),
    "L_ToeBase": (-1.795, 3.168, 18.565),
    "L_Clavicle": (-88.419, 10.865, -14.679),
    "L_Upperarm": (-4.025, 0.557, 15.476),
    "L_Forearm": (1.254, 0.007, 0.155),
    "L_Hand": (-4.491, -0.281, -3.046),
    "L_Mid1": (1.576, -0.141, 3.482),
    "R_Thigh": (-179.474, 0.025, 16.046),
    "R_Calf": (0.028, 0.083, -8.373),
    "R_Foot": (0.605, 6.145, 81.254),
    "R_ToeBase": (1.784, -3.166, 18.570),
    "R_Clavicle": (88.419, -10.866, -14.672),
    "R_Upperarm": (3.963, -0.782, 15.611),
    "R_Forearm": (-1.258, -0.007, 0.139),
    "R_Hand": (4.508, 0.289, -3.205),
    "R_Mid1": (-1.605, 0.137, 3.643),
}

_DM_CORE = ("root", "chest", "neck", "left_hip", "left_knee", "left_ankle", "left_shoulder",
            "left_elbow", "left_wrist", "right_hip", "right_knee", "right_ankle", "right_shoulder",
            "right_elbow", "right_wrist")


def _deepmimic_rig(data: deepmimic.DeepMimicData) -> Rig:
    """DeepMimic humanoid: no spine segments, collars, hands or toes; wrists are fixed joints."""
    missing = [n for n in _DM_CORE if n not in data.names]
    if missing:
        raise MotionFormatError(f"{data.path}: DeepMimic character {data.character_path} lacks joints {missing}")
    table: dict[str, Spec] = {
        "pelvis": "root",
        "spine1": Lerp("root", "chest", 0.45),
        "spine2": "chest",
        "spine3": Lerp("chest", "neck", 0.25),
        "neck": "neck",
    }
    head = data.bodies.get("neck")
    # SMPL's head joint is about halfway from the neck joint to the centre of the head sphere.
    table["head"] = Local("neck", tuple(0.5 * (head["attach"] if head else np.array([0.0, 0.18, 0.0]))))
    for side in ("left", "right"):
        foot = data.bodies.get(f"{side}_ankle")
        if foot is not None and foot["shape"] == "box":
            # Toe base: three quarters along the foot box from the heel, a quarter up from the sole.
            length, height = foot["params"][0], foot["params"][1]
            toe = foot["attach"] + np.array([0.25 * length, -0.25 * height, 0.0])
        else:
            toe = np.array([0.12, -0.04, 0.0])
        wrist = data.offsets[data.index(f"{side}_wrist")]
        table.update({
            f"{side}_hip": f"{side}_hip",
            f"{side}_knee": f"{side}_knee",
            f"{side}_ankle": f"{side}_ankle",
            f"{side}_foot": Local(f"{side}_ankle", tuple(toe)),
            f"{side}_collar": Lerp("neck", f"{side}_shoulder", COLLAR_FRACTION, host="chest"),
            f"{side}_shoulder": f"{side}_shoulder",
            f"{side}_elbow": f"{side}_elbow",
            # The wrist is a fixed joint at forearm length along the forearm: placed, not measured.
            f"{side}_wrist": Local(f"{side}_elbow", tuple(wrist)),
            f"{side}_hand": Ray(f"{side}_wrist", f"{side}_elbow", f"{side}_wrist", HAND_LENGTH, f"{side}_elbow"),
        })
    return Rig("deepmimic", 1.0, {name: table[name] for name in JOINT_NAMES})


def _nodes_of(spec: Spec) -> set[str]:
    if isinstance(spec, str):
        return {spec}
    if isinstance(spec, Lerp):
        return {spec.a, spec.b, spec.host or spec.a}
    if isinstance(spec, Ray):
        return {spec.start, spec.a, spec.b, spec.host}
    return {spec.host}


def _required(rig: Rig) -> set[str]:
    return set().union(*(_nodes_of(s) for s in rig.joints.values()))


def detect_family(names) -> str:
    """The BVH rig family whose joints are all among `names`; MotionFormatError if none or several."""
    have = set(names)
    hits = [r.family for r in RIGS if _required(r) <= have]
    if len(hits) != 1:
        raise MotionFormatError(
            f"rig matches {'no' if not hits else 'several'} known families ({', '.join(hits) or 'none'})")
    return hits[0]


def _rest_motion(data: bvh.BvhData, family: str) -> np.ndarray:
    """One channel row `1 x C` for the reference rest pose: zeros, or the CC bind T-pose."""
    row = np.zeros((1, data.motion.shape[1]))
    if family != "iclone_cc":
        return row
    col = 0
    for name, chans in zip(data.names, data.channels):
        angles = CC_BIND_POSE.get(name.removeprefix("CC_Base_"))
        for c in chans:
            if angles is not None and c.endswith("rotation"):
                row[0, col] = angles["ZYX".index(c[0])]
            col += 1
    return row


def _fill(spec: Spec, idx: dict[str, int], ref_p: np.ndarray, ref_r: np.ndarray, unit: float):
    """(host node index, offset in the host's frame) for a filled joint, from the reference pose."""
    if isinstance(spec, Local):
        return idx[spec.host], np.asarray(spec.offset) / unit
    if isinstance(spec, Lerp):
        a, b = ref_p[idx[spec.a]], ref_p[idx[spec.b]]
        point, host = a + spec.t * (b - a), idx[spec.host or spec.a]
    else:
        d = ref_p[idx[spec.b]] - ref_p[idx[spec.a]]
        norm = np.linalg.norm(d)
        if norm < 1e-9:
            raise MotionFormatError(f"zero-length segment {spec.a} -> {spec.b}")
        point, host = ref_p[idx[spec.start]] + (spec.length / unit) * d / norm, idx[spec.host]
    return host, ref_r[host].T @ (point - ref_p[host])


def _map(rig: Rig, names, pos, rot, ref_p, ref_r):
    """SMPL joints from source nodes. pos `T x N x 3`, rot `T x N x 3 x 3` (file units, Y-up), and the
    reference pose ref_p `N x 3`, ref_r `N x 3 x 3` -> (joints `T x 24 x 3`, rotations `T x 24 x 3 x 3`,
    ref joints `24 x 3`, ref rotations `24 x 3 x 3`, present `24`), still in file units and Y-up."""
    idx = {n: i for i, n in enumerate(names)}
    T = pos.shape[0]
    joints = np.empty((T, 24, 3))
    rots = np.empty((T, 24, 3, 3))
    ref_j = np.empty((24, 3))
    ref_g = np.empty((24, 3, 3))
    present = np.zeros(24, dtype=bool)
    for j, name in enumerate(JOINT_NAMES):
        spec = rig.joints[name]
        if isinstance(spec, str):
            n = idx[spec]
            joints[:, j], rots[:, j], ref_j[j], ref_g[j] = pos[:, n], rot[:, n], ref_p[n], ref_r[n]
            present[j] = True
        else:
            host, off = _fill(spec, idx, ref_p, ref_r, rig.unit)
            joints[:, j] = pos[:, host] + rot[:, host] @ off
            rots[:, j], ref_g[j] = rot[:, host], ref_r[host]
            ref_j[j] = ref_p[host] + ref_r[host] @ off
    return joints, rots, ref_j, ref_g, present


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def is_tpose_frame0(joints: np.ndarray) -> bool:
    """Whether frame 0 of `T x 24 x 3` joints (metres, Y-up) is a T-pose set before the motion: both arms
    within 30 degrees of sideways, both legs within 30 degrees of down, and the pose change to frame 1
    above 5 cm and four times the median frame-to-frame change after it."""
    if joints.shape[0] < 3:
        return False
    J = {n: i for i, n in enumerate(JOINT_NAMES)}
    f0 = joints[0]
    up = np.array([0.0, 1.0, 0.0])
    lateral = f0[J["left_hip"]] - f0[J["right_hip"]]
    lateral = _unit(lateral - (lateral @ up) * up)
    cos30 = np.cos(np.radians(30))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        arm = _unit(f0[J[f"{side}_wrist"]] - f0[J[f"{side}_shoulder"]])
        leg = _unit(f0[J[f"{side}_ankle"]] - f0[J[f"{side}_hip"]])
        if sign * arm @ lateral < cos30 or -leg @ up < cos30:
            return False
    rel = joints - joints[:, :1]
    jump = np.abs(np.diff(rel, axis=0)).max(axis=(1, 2))
    return bool(jump[0] > max(0.05, 4.0 * np.median(jump[1:])))


def _fps(frame_time: float) -> float:
    """Headers print the frame time to ~6 digits: snap rates within 1e-4 of an integer."""
    fps = 1.0 / frame_time
    return float(round(fps)) if abs(fps - round(fps)) < 1e-4 * fps else fps


def _sniff(path: str) -> str:
    """'bvh' or 'deepmimic' from the first non-blank text of the file."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096).decode("utf-8-sig", errors="replace").lstrip()
    except OSError as e:
        raise MotionFormatError(f"{path}: cannot read file: {e.strerror}") from None
    if head.startswith("HIERARCHY"):
        return "bvh"
    if head.startswith("{"):
        return "deepmimic"
    raise MotionFormatError(f"{path}: not a BVH or DeepMimic motion file")


def _source_pose(path: str, family: str | None):
    """(rig, node names, pos, rot, rest pos, rest rot, fps) in file units, Y-up."""
    kind = "deepmimic" if family == "deepmimic" else "bvh" if family else _sniff(path)
    if kind == "deepmimic":
        dm = deepmimic.read(path)
        rig = _deepmimic_rig(dm)
        pos, rot = deepmimic.forward_kinematics(dm)
        rest_p, rest_r = deepmimic.rest_pose(dm)
        dt = dm.frame_times[dm.frame_times > 0]
        if dt.size == 0:
            raise MotionFormatError(f"{path}: no positive frame durations")
        return rig, dm.names, pos, rot, rest_p, rest_r, _fps(float(np.median(dt)))
    data = bvh.read(path)
    try:
        fam = detect_family(data.names)
    except MotionFormatError as e:
        raise MotionFormatError(f"{path}: {e}") from None
    if family is not None and family != fam:
        raise MotionFormatError(f"{path}: rig is {fam}, not {family}")
    rig = next(r for r in RIGS if r.family == fam)
    pos, rot = bvh.forward_kinematics(data)
    rest_p, rest_r = bvh.forward_kinematics(dataclasses.replace(data, motion=_rest_motion(data, fam)))
    # MocapNET's MakeHuman export always writes 0.04 s; the CMU data behind it is 120 Hz.
    fps = 120.0 if fam == "makehuman" and abs(data.frame_time - 0.04) < 1e-9 else _fps(data.frame_time)
    return rig, data.names, pos, rot, rest_p[0], rest_r[0], fps


def load_source(path: str | os.PathLike, family: str | None = None) -> SourceMotion:
    """Read a BVH or DeepMimic file into SMPL-24 source joint data (see the module docstring).

    family: one of FAMILIES to insist on a rig; default: recognised from the joint names.
    Raises MotionFormatError for unreadable or unrecognised files."""
    path = os.fspath(path)
    if family is not None and family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    rig, names, pos, rot, rest_p, rest_r, fps = _source_pose(path, family)

    try:
        joints, rots, ref_j, ref_g, present = _map(rig, names, pos, rot, rest_p, rest_r)
        if is_tpose_frame0(joints * rig.unit):
            joints, rots, ref_j, ref_g, present = _map(rig, names, pos, rot, pos[0], rot[0])
            joints, rots = joints[1:], rots[1:]
    except MotionFormatError as e:
        raise MotionFormatError(f"{path}: {e}") from None

    C = Y_UP_TO_Z_UP
    rel = C @ (rots @ np.swapaxes(ref_g, -1, -2)) @ C.T  # C G(t) G(ref)^T C^T
    joints, ref_j = joints @ C.T * rig.unit, ref_j @ C.T * rig.unit
    # Rigs root the body in different places (CMU at the lower back, 10 cm above the hips; Daz
    # below them). SMPL's pelvis joint sits just above the hip-joint midpoint: put it there, carried
    # by the root segment's rotation, so every family means the same point.
    up = np.array([0.0, 0.0, PELVIS_ABOVE_HIPS])
    joints[:, 0] = 0.5 * (joints[:, 1] + joints[:, 2]) + rel[:, 0] @ up
    ref_j[0] = 0.5 * (ref_j[1] + ref_j[2]) + up
    return SourceMotion(
        name=Path(path).stem,
        path=path,
        family=rig.family,
        fps=fps,
        joints=np.ascontiguousarray(joints),
        rotations=np.ascontiguousarray(rel),
        ref_joints=ref_j,
        present=present,
    )
