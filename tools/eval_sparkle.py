"""Sparkle's ablations and the direct-regression baseline on held-out trials (docs/measurements.md's network table).

    python tools/eval_sparkle.py --sparkle RUN/model.pt --baseline BASE/model.pt --data RUN/data \
        [--no-offset M.pt] [--no-sae M.pt] [--no-sss-init M.pt] [--max-distance 30] \
        [--bands 5,10,20,30,45] [--train-check 400] [--by-views] [--by-joint] [--also LABEL=M.pt ...] [--simulate]

Every row runs on the same cached validation windows (CMU trials never trained on, simulated
OS1 sensors, 1-3 views, 0-3 occluders), people within --max-distance of the first sensor.
Each ablation is reported twice where it can be: switched off at inference in the one trained
model (Sparkle.forward's `ablate`: what the stage contributes to this model) and, given the
model, trained without it as the paper's Table 5 is (`sportcap train --config
configs/model/cpu.yaml --set model.pst_offset=false`, `model.sae_refine=false` or
`model.swing_twist_init=false`, same cache and steps). "w/o SSS initialisation" exists only
trained. Prints markdown tables: the rows, then Sparkle and the baseline by distance band and on
the first --train-check training windows (unaugmented: whether a model underfits or overfits).
`--by-views` adds rows by the number of sensors seeing the person (within --max-distance).
`--by-joint` prints Sparkle's J Err(L) per joint (left and right averaged), without and with the
mirror pass. "flipped share" is what the person-frames facing more than 90 deg the wrong way add
to the mean J Err(L).
`--simulate` first simulates the held-out shard `val_0.npz` into --data when it is missing, from
the --sparkle checkpoint's data settings and seed (800 windows, a few minutes on one core), so the
first table can be reproduced without the 42-minute training cache (use --train-check 0 then).
`--also` adds any other model as a row of both tables (e.g. one trained with another input frame:
view-aligned models get view-aligned windows, the others the stored ones).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from sportcap.body.model import load_body_model
from sportcap.body.skeleton import JOINT_NAMES
from sportcap.sparkle import checkpoint, data
from sportcap.sparkle.train import shard_seed
from sportcap.sparkle.validate import evaluate

ROWS = [
    ("Sparkle (ours, cpu model)", "sparkle", frozenset(), False),
    ("  with the mirror pass (test-time average, as `sportcap process` runs it)", "sparkle", frozenset(), True),
    ("  w/o PST offset, switched off (initial joints)", "sparkle", frozenset({"offset"}), False),
    ("  w/o PST offset, retrained", "no_offset", frozenset(), False),
    ("  w/o SAE refinement, switched off (linear anchors J M_J2A)", "sparkle", frozenset({"sae"}), False),
    ("  w/o SAE refinement, retrained", "no_sae", frozenset(), False),
    ("  w/o SSS refinement (swing-twist only, mean shape)", "sparkle", frozenset({"refine"}), False),
    ("  w/o SSS initialisation, retrained (refinement from the identity)", "no_sss_init", frozenset(), False),
    ("Direct regression (LiveHPS-style), same data and steps", "baseline", frozenset(), False),
]
RETRAINED = {"no_offset": "model.pst_offset=false", "no_sae": "model.sae_refine=false", "no_sss_init": "model.swing_twist_init=false"}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sparkle", required=True, type=Path)
    p.add_argument("--baseline", type=Path, default=None)
    for key, setting in RETRAINED.items():
        p.add_argument("--" + key.replace("_", "-"), type=Path, default=None,
                       help=f"a model trained with --set {setting}")
    p.add_argument("--data", required=True, type=Path, help="the runs' window cache folder")
    p.add_argument("--val", default="val_*.npz", help="its held-out shards to score (a glob: val_0.npz random views, val_rig_*.npz rig views)")
    p.add_argument("--max-distance", type=float, default=30.0)
    p.add_argument("--bands", default="5,10,20,30,45", help="distance band edges in metres for the second table")
    p.add_argument("--train-check", type=int, default=400, help="training windows to score as well (0: none)")
    p.add_argument("--by-views", action="store_true", help="second table: also by the number of views")
    p.add_argument("--by-joint", action="store_true", help="a third table: Sparkle's J Err(L) per joint")
    p.add_argument("--also", action="append", default=[], metavar="LABEL=MODEL.pt", help="another model to score (repeatable)")
    p.add_argument("--simulate", action="store_true", help="simulate a missing val_0.npz into --data from the --sparkle checkpoint's data settings")
    p.add_argument("--json", type=Path, default=None, help="also write the rows here")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    try:
        model, meta = checkpoint.load(a.sparkle)
        models = {"sparkle": model}
        if a.simulate and not (a.data / "val_0.npz").exists():
            simulate_val(meta, a.data / "val_0.npz")
        val = data.read(sorted(a.data.glob(a.val)))
        windows = data.Windows(val, augment=False)
        edges = [float(x) for x in a.bands.split(",")]
        train = data.read(sorted(a.data.glob("train_*.npz"))) if a.train_check else None
        for key in ("baseline", *RETRAINED):
            if getattr(a, key):
                models[key] = checkpoint.load(getattr(a, key))[0]
        extra = []
        for item in a.also:
            label, sep, path = item.partition("=")
            if not sep or not label or not path:
                raise ValueError(f"--also {item!r}: expected LABEL=MODEL.pt")
            models[label] = checkpoint.load(path)[0]
            extra.append((label, label, frozenset(), False))
    except (ValueError, OSError) as e:  # bad --bands or --also, a missing or foreign file, no data settings
        print(f"eval_sparkle: {e}", file=sys.stderr)
        return 1
    body = load_body_model()
    rows = []
    for name, which, ablate, mirror in ROWS + extra:
        if which in models:
            m = evaluate(models[which], windows, body, ablate=ablate, max_distance_m=a.max_distance, mirror=mirror)
            rows.append({"row": name.strip(), **m})
    print(f"held-out windows within {a.max_distance:g} m: {rows[0]['person_frames']} person-frames\n")
    print("| model | J Err(L) mm | V Err(L) mm | J Err(G) mm | V Err(G) mm | Ang Err deg | Sparkle joints J Err(L) / (G) mm |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['row']} | {r['j_err_l']:.1f} | {r['v_err_l']:.1f} | {r['j_err_g']:.1f} | {r['v_err_g']:.1f} | {r['ang_err']:.1f} | "
              f"{r['sparkle_j_err_l']:.1f} / {r['sparkle_j_err_g']:.1f} |")
    subsets = [(f"held-out, {lo:g}-{hi:g} m", {k: v[(val["distance"] >= lo) & (val["distance"] < hi)] for k, v in val.items()})
               for lo, hi in zip(edges[:-1], edges[1:])]
    if a.by_views:
        near = val["distance"] <= a.max_distance
        subsets += [(f"held-out, {v} view(s)", {k: x[near & (val["views"] == v)] for k, x in val.items()})
                    for v in sorted(set(val["views"][near].tolist()))]
    if train is not None:
        subsets.append((f"training windows (first {a.train_check})", {k: v[:a.train_check] for k, v in train.items()}))
    print("\n| model | windows | n | J Err(L) mm | J Err(G) mm | Ang Err deg | network joints J Err(L) mm | heading err deg | heading > 90 deg % | flipped share mm |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for which, model in models.items():
        if which in RETRAINED:
            continue
        for label, arrays in subsets:
            m = evaluate(model, data.Windows(arrays, augment=False), body, vertices=True)
            rows.append({"row": f"{which}: {label}", **m})
            if not m["person_frames"]:  # a band with no window in it
                print(f"| {which} | {label} | 0 |" + " n/a |" * 7)
                continue
            print(f"| {which} | {label} | {m['person_frames']} | {m['j_err_l']:.1f} | {m['j_err_g']:.1f} | {m['ang_err']:.1f} | "
                  f"{m['sparkle_j_err_l']:.1f} | {m['heading_err']:.1f} | {m['heading_flip']:.1f} | {m['j_err_l_flipped']:.1f} |")
    if a.by_joint:
        per = [evaluate(models["sparkle"], windows, body, max_distance_m=a.max_distance, per_joint=True, mirror=mirror)
               for mirror in (False, True)]
        rows += [{"row": f"sparkle per joint{', mirror pass' if k else ''}", **m} for k, m in enumerate(per)]
        print(f"\n| joint (left and right averaged), within {a.max_distance:g} m | J Err(L) mm | with the mirror pass |")
        print("|---|---|---|")
        for name in dict.fromkeys(n.removeprefix("left_").removeprefix("right_") for n in JOINT_NAMES):
            keys = [k for k in (f"j_err_l_{name}", f"j_err_l_left_{name}", f"j_err_l_right_{name}") if k in per[0]]
            print(f"| {name} | " + " | ".join(f"{sum(m[k] for k in keys) / len(keys):.1f}" for m in per) + " |")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


def simulate_val(meta: dict, path: Path) -> None:
    """The held-out random-view shard `sportcap train` would simulate from the checkpoint's data."""
    d = meta.get("data")
    if not d or "val_windows" not in d:
        raise ValueError(f"--simulate: the checkpoint records no data settings to simulate {path} from")
    path.parent.mkdir(parents=True, exist_ok=True)
    print(f"simulating {d['val_windows']} held-out windows into {path} ...", flush=True)
    data.build(data.sample_config(d, "val", shard_seed(d.get("seed", 0), "val", 0)), d["val_windows"], path)


if __name__ == "__main__":
    sys.exit(main())
