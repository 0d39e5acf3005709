"""Generate sportcap's default SMPL-format body model from anny (PyPI anny==0.6.2).

    pip install 'anny==0.6.2'
    python tools/build_body_model.py --out sportcap/body/assets/sportcap_body_v1.npz
    python tools/build_body_model.py --check      # regenerate and compare with the committed asset

What it does (anny is only needed here, never at run time):
 1. Sample adult anny bodies over gender, age, muscle, weight, height and proportions, keep those
    1.50-2.05 m tall.
 2. Pose each from anny's A-pose into SMPL's T-pose (arms horizontal, elbows and wrists straight)
    with anny's own skinning, and move it to SMPL axes with the pelvis joint at the origin.
 3. Collapse anny's 104 bones onto SMPL's 24 joints (SMPL_TO_ANNY_BONE below; unmapped bones follow their
    nearest mapped ancestor), summing skinning weights.
 4. Shape space: PCA of the T-posed vertices, 10 components scaled so betas ~ N(0, 1).
 5. Joint regressor: per joint, non-negative weights over nearby vertices, summing to one, fitted by
    least squares to the bone heads over all sampled bodies.
Sparkle's anchors and M_J2A are added afterwards by tools/build_sparkle_structure.py, which needs
the motion library (itself retargeted onto this model).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# One BLAS/OpenMP thread: the greedy anchor picks and the SVDs must not depend on how many threads
# sum in which order, or regenerating on another machine would give another asset.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sportcap.body import asset  # noqa: E402
from sportcap.body.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS  # noqa: E402

ANNY_VERSION = "0.6.2"
TOPOLOGY = "anny-noeyes-notongue"
# anny axes: +X subject's left, -Y forward, +Z up. SMPL axes: +X left, +Y up, +Z forward.
C_ANNY_TO_SMPL = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])

SMPL_TO_ANNY_BONE = {
    "pelvis": "root", "left_hip": "upperleg01.L", "right_hip": "upperleg01.R", "spine1": "spine04",
    "left_knee": "lowerleg01.L", "right_knee": "lowerleg01.R", "spine2": "spine02",
    "left_ankle": "foot.L", "right_ankle": "foot.R", "spine3": "spine01",
    "left_foot": "toe2-1.L", "right_foot": "toe2-1.R", "neck": "neck01",
    "left_collar": "clavicle.L", "right_collar": "clavicle.R", "head": "head",
    "left_shoulder": "upperarm01.L", "right_shoulder": "upperarm01.R",
    "left_elbow": "lowerarm01.L", "right_elbow": "lowerarm01.R",
    "left_wrist": "wrist.L", "right_wrist": "wrist.R",
    "left_hand": "finger3-1.L", "right_hand": "finger3-1.R",
}
# Bones that move with an SMPL joint other than their nearest mapped ancestor.
EXTRA_BONES = {
    **{f"toe{i}-1.{s}": ("left_foot" if s == "L" else "right_foot") for i in range(1, 6) for s in "LR"},
    **{f"finger{i}-1.{s}": ("left_hand" if s == "L" else "right_hand") for i in range(2, 6) for s in "LR"},
}


def bone_to_joint(labels: list[str], parents: list[int]) -> np.ndarray:
    """Each anny bone's SMPL joint: its own mapping, else its nearest mapped ancestor's."""
    direct = {b: JOINT_NAMES.index(j) for j, b in SMPL_TO_ANNY_BONE.items()}
    direct.update({b: JOINT_NAMES.index(j) for b, j in EXTRA_BONES.items()})
    out = np.full(len(labels), -1)
    for i, name in enumerate(labels):  # anny lists parents before children
        out[i] = direct.get(name, out[parents[i]] if parents[i] >= 0 else 0)
    return out


def align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """N x 3, N x 3 -> N x 3 x 3 smallest rotations taking direction a to direction b."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    v = np.cross(a, b)
    c = (a * b).sum(-1)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    return np.eye(3) + K + (K @ K) / (1.0 + c)[..., None, None]


def sample_phenotypes(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "gender": rng.uniform(0.0, 1.0, n),
        "age": rng.uniform(0.62, 0.95, n),
        "muscle": rng.uniform(0.1, 0.9, n),
        "weight": rng.uniform(0.1, 0.85, n),
        "height": rng.uniform(0.15, 0.85, n),
        "proportions": rng.uniform(0.2, 0.8, n),
    }


def tpose_bodies(model, pheno: dict[str, np.ndarray], b2j: np.ndarray, batch: int = 200):
    """Anny bodies in SMPL's T-pose: vertices N x V x 3 and SMPL joints N x 24 x 3 (anny axes)."""
    labels = list(model.bone_labels)
    idx = {n: labels.index(b) for n, b in SMPL_TO_ANNY_BONE.items()}
    n = len(next(iter(pheno.values())))
    verts, joints = [], []
    for s in range(0, n, batch):
        kw = {k: torch.as_tensor(v[s : s + batch], dtype=torch.float64) for k, v in pheno.items()}
        m = len(kw["gender"])
        with torch.no_grad():
            rest = model(phenotype_kwargs=kw)
        heads = rest["rest_bone_heads"].numpy()
        delta = np.tile(np.eye(4), (m, len(labels), 1, 1))
        for side, out_dir in (("left", [1.0, 0, 0]), ("right", [-1.0, 0, 0])):
            chain = [f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist", f"{side}_hand"]
            target = np.tile(out_dir, (m, 1))
            G = np.tile(np.eye(3), (m, 1, 1))  # world rotation accumulated down the arm
            for a, b in zip(chain[:-1], chain[1:]):
                d = heads[:, idx[b]] - heads[:, idx[a]]
                R_world = align((G @ d[..., None])[..., 0], target) @ G
                local = np.swapaxes(G, 1, 2) @ R_world  # local-ref: rotation relative to the parent's
                delta[:, idx[a], :3, :3] = local
                G = R_world
        with torch.no_grad():
            out = model(pose_parameters=torch.as_tensor(delta), phenotype_kwargs=kw)
        verts.append(out["vertices"].numpy())
        joints.append(out["bone_poses"][:, [idx[j] for j in JOINT_NAMES], :3, 3].numpy())
    return np.concatenate(verts), np.concatenate(joints)


def fit_regressor(verts: np.ndarray, joints: np.ndarray, k: int = 400, ridge: float = 1e-3) -> tuple[np.ndarray, float]:
    """Joint regressor (24 x V): per joint, weights over its k nearest vertices, summing to one.

    Ridge least squares with the sum-to-one constraint solved exactly (KKT system), so a rigid
    translation of the mesh moves the joints with it. Non-negative weights (SMPL's choice) cannot
    reach anny's knee and spine heads, which sit off the convex hull of nearby vertices (20-40 mm
    errors); signed weights fit them to about 1 mm. Returns the regressor and its RMS error in mm.
    """
    N, V, _ = verts.shape
    reg = np.zeros((NUM_JOINTS, V))
    mean_v, mean_j = verts.mean(0), joints.mean(0)
    for j in range(NUM_JOINTS):
        cand = np.argsort(np.linalg.norm(mean_v - mean_j[j], axis=1))[:k]
        A = verts[:, cand, :].transpose(0, 2, 1).reshape(-1, k)  # (N*3) x k
        y = joints[:, j, :].reshape(-1)
        kkt = np.block([[A.T @ A + ridge * np.eye(k), np.ones((k, 1))], [np.ones((1, k)), np.zeros((1, 1))]])
        reg[j, cand] = np.linalg.solve(kkt, np.concatenate([A.T @ y, [1.0]]))[:k]
    err = np.einsum("jv,nvk->njk", reg, verts) - joints
    return reg, float(np.sqrt((err**2).sum(-1).mean()) * 1000)


def build(n_bodies: int, seed: int) -> asset.BodyModelData:
    import anny  # optional dependency, only for this tool

    rng = np.random.default_rng(seed)
    model = anny.Anny(topology=TOPOLOGY).double()
    labels, parents = list(model.bone_labels), list(model.bone_parents)
    b2j = bone_to_joint(labels, parents)

    # 1-2. sample, T-pose, to SMPL axes, pelvis at the origin; keep adults 1.50-2.05 m
    pheno = sample_phenotypes(int(n_bodies * 1.6), rng)
    verts, joints = tpose_bodies(model, pheno, b2j)
    verts, joints = verts @ C_ANNY_TO_SMPL.T, joints @ C_ANNY_TO_SMPL.T
    height = verts[..., 1].max(1) - verts[..., 1].min(1)
    keep = np.flatnonzero((height >= 1.50) & (height <= 2.05))[:n_bodies]
    verts, joints, height = verts[keep], joints[keep], height[keep]
    offset = joints[:, :1, :].copy()
    verts, joints = verts - offset, joints - offset
    # mirroring motions assumes a left-right symmetric body: record how close anny's mesh is
    mirror_v = _mirror_vertex_map(verts.mean(0))

    # 3. skinning weights on 24 joints
    dense = np.zeros((verts.shape[1], len(labels)))
    np.put_along_axis(dense, model.vertex_bone_indices.numpy(), model.vertex_bone_weights.double().numpy(), axis=1)
    weights = np.zeros((verts.shape[1], NUM_JOINTS))
    np.add.at(weights.T, b2j, dense.T)
    weights /= weights.sum(1, keepdims=True)

    # 4. PCA shape space
    mean = verts.mean(0)
    X = (verts - mean).reshape(len(verts), -1)
    U, S, Vt = np.linalg.svd(X, full_matrices=False)
    std = S / np.sqrt(len(verts) - 1)
    shapedirs = (Vt[:10] * std[:10, None]).reshape(10, -1, 3).transpose(1, 2, 0)
    explained = float((S[:10] ** 2).sum() / (S**2).sum())
    betas = (U[:, :10] * S[:10]) / std[:10]
    recon = mean + np.einsum("vks,ns->nvk", shapedirs, betas)
    recon_mm = float(np.linalg.norm(recon - verts, axis=-1).mean() * 1000)
    # signs fixed so regeneration on any machine agrees: positive beta_0 = taller; for the
    # others, the largest displacement of the component points along +axis
    for s in range(10):
        flat = shapedirs[..., s].reshape(-1)
        flip = np.corrcoef(betas[:, s], height)[0, 1] < 0 if s == 0 else flat[np.abs(flat).argmax()] < 0
        if flip:
            shapedirs[..., s] *= -1

    # 5. joint regressor: error measured on bodies held out of the fit, then refitted on all
    n_fit = int(0.8 * len(verts))
    reg, _ = fit_regressor(verts[:n_fit], joints[:n_fit])
    held = np.einsum("jv,nvk->njk", reg, verts[n_fit:]) - joints[n_fit:]
    reg_rms = float(np.sqrt((held**2).sum(-1).mean()) * 1000)
    reg, _ = fit_regressor(verts, joints)

    faces = model.get_triangular_faces().numpy().astype(np.int64)
    meta = {
        "source": f"anny=={ANNY_VERSION} topology={TOPOLOGY}",
        "bodies": int(len(verts)),
        "seed": seed,
        "height_range_m": [round(float(height.min()), 3), round(float(height.max()), 3)],
        "pca_explained_variance_10": round(explained, 5),
        "pca_mean_reconstruction_mm": round(recon_mm, 2),
        "regressor_heldout_rms_mm": round(reg_rms, 2),
        "mirror_vertex_max_error_mm": round(float(mirror_v[1]) * 1000, 3),
    }
    data = asset.BodyModelData(
        v_template=mean, shapedirs=shapedirs, j_regressor=reg, weights=weights, faces=faces,
        parents=PARENTS.copy(), meta=meta,
    )
    return asset.validate(data, "generated model")


def _mirror_vertex_map(v: np.ndarray) -> tuple[np.ndarray, float]:
    """Vertex index of each vertex's mirror image (x -> -x) and the worst mismatch in metres."""
    from scipy.spatial import cKDTree

    d, i = cKDTree(v).query(v * np.array([-1.0, 1.0, 1.0]))
    return i, float(d.max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=asset.DEFAULT_ASSET, help="asset to write")
    ap.add_argument("--bodies", type=int, default=1200, help="number of adult bodies in the PCA")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--check", action="store_true", help="regenerate and compare with --out instead of writing")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    data = build(args.bodies, args.seed)
    print({k: v for k, v in data.meta.items()})
    if args.check:
        ref = asset.read(args.out)
        v_err = np.abs(ref.v_template - data.v_template).max()
        s_err = np.abs(ref.shapedirs - data.shapedirs).max()
        w_err = np.abs(ref.weights - data.weights).max()
        r_err = np.abs(ref.j_regressor - data.j_regressor).max()
        ok = max(v_err, s_err) < 1e-5 and max(w_err, r_err) < 1e-5 and np.array_equal(ref.faces, data.faces)
        print(f"check {args.out}: template {v_err:.2e} m, shapedirs {s_err:.2e}, weights {w_err:.2e}, regressor {r_err:.2e}: {'OK' if ok else 'DIFFERENT'}")
        return 0 if ok else 1
    if args.out.exists():
        old = asset.read(args.out)
        if old.sparkle is not None:
            print("note: the Sparkle structure was dropped; rerun tools/build_sparkle_structure.py")
    asset.write(args.out, data)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
