"""Add Sparkle's structure (anchors, labels, M_J2A) to the body-model asset.

    python tools/build_sparkle_structure.py            # rewrite the default asset in place
    python tools/build_sparkle_structure.py --check    # recompute and compare, exit 1 if different

Poses come from the motion library (real CMU motion, mirrored too), shapes are drawn from the
model's shape space; anchor selection and the M_J2A fit are in sportcap.body.anchors. Needs the
library, which is retargeted onto the same asset (`sportcap motions import`) - anchors do not
influence retargeting, so the order is: body model, motion library, then this.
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
from sportcap.body import anchors, asset  # noqa: E402
from sportcap.body.model import BodyModel  # noqa: E402
from sportcap.motion import library  # noqa: E402


def posed_samples(model: BodyModel, clips, n: int, seed: int):
    """n posed bodies: random library frames (half mirrored) with random shapes, root at origin.

    Returns vertices n x V x 3 and joints n x 24 x 3 (float64).
    """
    rng = np.random.default_rng(seed)
    clips = clips + [library.mirror(c) for c in clips]
    weights = np.array([c.frames for c in clips], dtype=np.float64)
    pick = rng.choice(len(clips), size=n, p=weights / weights.sum())
    pose = np.stack([clips[i].pose()[rng.integers(clips[i].frames)].reshape(-1) for i in pick])
    betas = rng.standard_normal((n, model.num_betas)).clip(-2.5, 2.5)
    with torch.no_grad():
        out = model(torch.as_tensor(pose[:, :3]), torch.as_tensor(pose[:, 3:]), torch.as_tensor(betas))
    root = out.joints[:, :1]
    return (out.vertices - root).numpy(), (out.joints - root).numpy()


def build(data: asset.BodyModelData, clips, n_select: int, n_fit: int, seed: int) -> asset.BodyModelData:
    model = BodyModel(data).double()
    verts, _ = posed_samples(model, clips, n_select, seed)
    rest_j = data.j_regressor @ data.v_template
    picks = anchors.select_anchors(verts, data.v_template, rest_j, data.weights)
    if picks.explained.min() < 1e-6 or picks.margin.min() < 1e-6:  # another CPU could pick otherwise
        raise SystemExit(f"anchor picks are not safe to regenerate: least explained {picks.explained.min():.2g}, "
                         f"least margin {picks.margin.min():.2g} (both must be >= 1e-6)")
    chosen = picks.vertices
    # M_J2A on fresh samples; its error measured on a held-out fifth
    verts, joints = posed_samples(model, clips, n_fit, seed + 1)
    A = verts[:, chosen]
    cut = int(0.8 * n_fit)
    m = anchors.fit_m_j2a(joints[:cut], A[:cut])
    held = np.linalg.norm(np.einsum("jk,njc->nkc", m, joints[cut:]) - A[cut:], axis=-1)
    m = anchors.fit_m_j2a(joints, A)
    structure = anchors.build_structure(data.weights, chosen, m)
    w = data.weights[chosen, structure.anchor_joints]
    return data.with_sparkle(
        structure,
        sparkle_poses=f"{len(clips)} library clips x2 (mirrored), seed {seed}",
        m_j2a_heldout_mean_mm=round(float(held.mean() * 1000), 2),
        anchor_min_rigidity=round(float(w.min()), 3),
        anchor_min_explained=float(f"{picks.explained.min():.3g}"),
        anchor_min_margin=float(f"{picks.margin.min():.3g}"),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--asset", type=Path, default=asset.DEFAULT_ASSET)
    ap.add_argument("--library", type=Path, default=library.DEFAULT_LIBRARY)
    ap.add_argument("--select-samples", type=int, default=1500, help="posed bodies for the anchor PCA")
    ap.add_argument("--fit-samples", type=int, default=4000, help="posed bodies for M_J2A")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--check", action="store_true", help="recompute and compare with the asset")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    data = asset.read(args.asset)
    new = build(data, library.read(args.library), args.select_samples, args.fit_samples, args.seed)
    print({k: new.meta[k] for k in ("m_j2a_heldout_mean_mm", "anchor_min_rigidity", "anchor_min_explained", "anchor_min_margin")})
    print("anchors:", new.sparkle.anchor_vertices.tolist())
    if args.check:
        old = data.sparkle
        same = old is not None and np.array_equal(old.anchor_vertices, new.sparkle.anchor_vertices)
        # M_J2A is ill-conditioned (joints are nearly collinear along limbs): compare what it
        # predicts, not its entries, which move with BLAS summation order
        _, joints = posed_samples(BodyModel(data).double(), library.read(args.library), 500, args.seed + 2)
        diff_mm = 0.0
        if same:
            pred = lambda m: np.einsum("jk,njc->nkc", m, joints)  # noqa: E731
            diff_mm = float(np.linalg.norm(pred(old.m_j2a) - pred(new.sparkle.m_j2a), axis=-1).max() * 1000)
            same = diff_mm < 0.5
        print(f"check {args.asset}: anchors {'same' if same else 'differ'}, M_J2A predictions differ by {diff_mm:.3f} mm at most: {'OK' if same else 'DIFFERENT'}")
        return 0 if same else 1
    asset.write(args.asset, new)
    print(f"wrote {args.asset}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
