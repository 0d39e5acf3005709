"""Draw captured skeletons beside the ground truth for a few players at one frame (the README's picture).

    python tools/plot_bodies.py --session S --result R --frame 100 --out docs/capture.png

Each prediction (bodies.npz) is paired with the ground-truth player nearest its pelvis; both are
drawn about that player's pelvis, from the side and from above.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sportcap.atomic import atomic_path  # noqa: E402
from sportcap.body.skeleton import PARENTS  # noqa: E402
from sportcap.evaluate.pose import interpolation  # noqa: E402
from sportcap.export.bodies import read_bodies  # noqa: E402


def _bones(ax, J, a, b, **kw):
    for j, p in enumerate(PARENTS):
        if p >= 0:
            ax.plot([J[j, a], J[p, a]], [J[j, b], J[p, b]], **kw)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--session", type=Path, required=True)
    p.add_argument("--result", type=Path, required=True)
    p.add_argument("--frame", type=int, default=100, help="index into bodies.npz's timestamps")
    p.add_argument("--players", type=int, default=5)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    bodies = read_bodies(a.result / "bodies.npz")
    with np.load(a.session / "gt.npz", allow_pickle=False) as z:
        gt_j, gt_t = z["joints"], z["timestamps_ns"]
    t = bodies["timestamps_ns"][a.frame]
    i, w, _ = interpolation(gt_t, np.array([t]))  # the same clock: GT at the frame's observation time
    gt_now = (1 - w[0]) * gt_j[:, i[0]] + w[0] * gt_j[:, i[0] + 1]
    pred = bodies["joints"][:, a.frame]
    ok = np.flatnonzero(np.isfinite(pred).all((1, 2)))[: a.players]
    if not len(ok):
        print(f"plot_bodies: {a.result / 'bodies.npz'}: no track at frame {a.frame}", file=sys.stderr)
        return 1
    fig, axes = plt.subplots(2, len(ok), figsize=(2.4 * len(ok), 5.6), squeeze=False)
    for col, k in enumerate(ok):
        P = pred[k]
        G = gt_now[int(np.argmin(np.linalg.norm(gt_now[:, 0] - P[0], axis=1)))]
        c = G[0] * np.array([1, 1, 0])
        for row, (u, v) in enumerate(((0, 2), (0, 1))):
            ax = axes[row, col]
            _bones(ax, G - c, u, v, color="k", lw=2)
            _bones(ax, P - c, u, v, color="tab:red", lw=1.5)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_xlim(-1, 1)
            ax.set_ylim(-0.1, 2.0) if row == 0 else ax.set_ylim(-1, 1)
        axes[0, col].set_title(f"track {int(bodies['track_ids'][k])}", fontsize=9)
    axes[0, 0].set_ylabel("side (x-z)")
    axes[1, 0].set_ylabel("top (x-y)")
    fig.suptitle("Sparkle cpu checkpoint (red) vs ground truth (black), held-out motion", fontsize=10)
    fig.tight_layout()
    with atomic_path(a.out) as tmp:
        fig.savefig(tmp, dpi=110)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
