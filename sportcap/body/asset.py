"""The body-model asset: an SMPL-format model plus Sparkle's structure, as one versioned .npz.

`read`/`write` are the only way in or out; `BodyModelData` is plain numpy so that the official
SMPL loader (`smpl_file.read`) and the anny-generated default produce the same thing.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sportcap.atomic import atomic_path, read_npz
from sportcap.body.skeleton import NUM_JOINTS, PARENTS
from sportcap.errors import InputError

FORMAT_VERSION = 1
DEFAULT_ASSET = Path(__file__).parent / "assets" / "sportcap_body_v1.npz"


class BodyModelError(InputError):
    """A body-model file that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class SparkleStructure:
    """Sparkle's surface structure on one mesh (paper sec. 3.1.2 and appendix A.3).

    anchor_vertices: K vertex indices of the surface anchors (K = 32).
    anchor_joints: K joint each anchor is assigned to (the joint that carries its vertex).
    vertex_joints: V joint label of every vertex (for per-point part labels).
    m_j2a: J x K least-squares map; the paper's A_init = J_op M_J2A with points as columns,
        i.e. anchors (K x 3) = m_j2a.T @ joints (J x 3).
    """

    anchor_vertices: np.ndarray
    anchor_joints: np.ndarray
    vertex_joints: np.ndarray
    m_j2a: np.ndarray


@dataclass(frozen=True)
class BodyModelData:
    """An SMPL-format linear-blend-skinning model (numpy, float64 or float32).

    v_template: V x 3 T-pose mean body, SMPL axes (x = subject's left, y up, z forward), metres.
    shapedirs: V x 3 x S shape blend shapes (betas ~ N(0, 1)).
    j_regressor: J x V joint regressor (rest joints = j_regressor @ shaped vertices).
    weights: V x J skinning weights (rows sum to 1).
    faces: F x 3 triangle vertex indices.
    parents: J parent indices.
    posedirs: optional P x (V*3) pose correctives (official SMPL only).
    sparkle: anchors and labels, None until built.
    meta: provenance (source, versions, statistics).
    """

    v_template: np.ndarray
    shapedirs: np.ndarray
    j_regressor: np.ndarray
    weights: np.ndarray
    faces: np.ndarray
    parents: np.ndarray = field(default_factory=lambda: PARENTS.copy())
    posedirs: np.ndarray | None = None
    sparkle: SparkleStructure | None = None
    meta: dict = field(default_factory=dict)

    def with_sparkle(self, sparkle: SparkleStructure, **meta) -> BodyModelData:
        return replace(self, sparkle=sparkle, meta={**self.meta, **meta})


def validate(data: BodyModelData, source: str) -> BodyModelData:
    """Check shapes and values; raise BodyModelError naming `source` on the first problem."""
    V = data.v_template.shape[0]

    def need(ok: bool, what: str):
        if not ok:
            raise BodyModelError(f"{source}: {what}")

    need(data.v_template.ndim == 2 and data.v_template.shape[1] == 3, f"v_template must be V x 3, got {data.v_template.shape}")
    need(data.shapedirs.ndim == 3 and data.shapedirs.shape[:2] == (V, 3), f"shapedirs must be {V} x 3 x S, got {data.shapedirs.shape}")
    need(data.j_regressor.shape == (NUM_JOINTS, V), f"j_regressor must be {NUM_JOINTS} x {V}, got {data.j_regressor.shape}")
    need(data.weights.shape == (V, NUM_JOINTS), f"weights must be {V} x {NUM_JOINTS}, got {data.weights.shape}")
    need(data.faces.ndim == 2 and data.faces.shape[1] == 3, f"faces must be F x 3, got {data.faces.shape}")
    need(int(data.faces.min()) >= 0 and int(data.faces.max()) < V, "faces index vertices that do not exist")
    need(np.array_equal(np.asarray(data.parents), PARENTS), "kinematic tree is not SMPL's 24-joint tree")
    for name in ("v_template", "shapedirs", "j_regressor", "weights"):
        need(bool(np.isfinite(getattr(data, name)).all()), f"{name} has NaN or infinite values")
    need(bool(np.allclose(data.weights.sum(1), 1.0, atol=1e-3)), "skinning weights do not sum to 1 per vertex")
    if data.posedirs is not None:
        need(data.posedirs.shape == ((NUM_JOINTS - 1) * 9, V * 3), f"posedirs must be 207 x {V * 3}, got {data.posedirs.shape}")
    if data.sparkle is not None:
        s = data.sparkle
        K = s.anchor_vertices.shape[0]
        need(s.anchor_joints.shape == (K,) and s.vertex_joints.shape == (V,), "sparkle labels have the wrong shape")
        need(s.m_j2a.shape == (NUM_JOINTS, K), f"m_j2a must be {NUM_JOINTS} x {K}, got {s.m_j2a.shape}")
    return data


def write(path: str | os.PathLike, data: BodyModelData) -> None:
    """Write the asset atomically (temporary name in the same folder, then rename)."""
    path = Path(path)
    arrays = {
        "format_version": np.array(FORMAT_VERSION),
        "v_template": data.v_template.astype(np.float32),
        "shapedirs": data.shapedirs.astype(np.float32),
        "j_regressor": data.j_regressor.astype(np.float32),
        "weights": data.weights.astype(np.float32),
        "faces": data.faces.astype(np.int32),
        "parents": np.asarray(data.parents, dtype=np.int32),
        "meta_json": np.array(json.dumps(data.meta, sort_keys=True)),
    }
    if data.posedirs is not None:
        arrays["posedirs"] = data.posedirs.astype(np.float32)
    if data.sparkle is not None:
        arrays.update(
            anchor_vertices=data.sparkle.anchor_vertices.astype(np.int32),
            anchor_joints=data.sparkle.anchor_joints.astype(np.int32),
            vertex_joints=data.sparkle.vertex_joints.astype(np.int8),
            m_j2a=data.sparkle.m_j2a.astype(np.float32),
        )
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)


def read(path: str | os.PathLike = DEFAULT_ASSET) -> BodyModelData:
    """Read a sportcap body asset (never unpickles: allow_pickle=False)."""
    path = Path(path)
    f = read_npz(path, BodyModelError, "body-model .npz")
    missing = [k for k in ("v_template", "shapedirs", "j_regressor", "weights", "faces") if k not in f]
    if missing:
        raise BodyModelError(f"{path}: missing arrays {', '.join(missing)}")
    version = int(f.get("format_version", -1))
    if version != FORMAT_VERSION:
        raise BodyModelError(f"{path}: format_version {version}, this sportcap reads {FORMAT_VERSION}")
    sparkle = None
    if "anchor_vertices" in f:
        sparkle = SparkleStructure(
            anchor_vertices=f["anchor_vertices"].astype(np.int64),
            anchor_joints=f["anchor_joints"].astype(np.int64),
            vertex_joints=f["vertex_joints"].astype(np.int64),
            m_j2a=f["m_j2a"].astype(np.float64),
        )
    data = BodyModelData(
        v_template=f["v_template"].astype(np.float64),
        shapedirs=f["shapedirs"].astype(np.float64),
        j_regressor=f["j_regressor"].astype(np.float64),
        weights=f["weights"].astype(np.float64),
        faces=f["faces"].astype(np.int64),
        parents=f["parents"].astype(np.int64),
        posedirs=f["posedirs"].astype(np.float64) if "posedirs" in f else None,
        sparkle=sparkle,
        meta=json.loads(str(f["meta_json"])) if "meta_json" in f else {},
    )
    return validate(data, str(path))
