"""Where a Sparkle training step's time goes, and whether the model can fit a few windows.

    python tools/profile_train_step.py --data CACHE [--config configs/model/cpu.yaml] [--threads 1]
    python tools/profile_train_step.py --data CACHE --overfit 500

Default: the median time of batch / forward / loss / backward / optimiser over 10 steps (after 3
warm-up steps), then the torch.profiler table of 3 steps by operator. With --overfit N: the model,
from scratch, trains N steps on the first 64 windows of the cache's first training shard without
augmentation (learning rate 1e-3), printing its network joints' error on those windows every 250
steps: a model that cannot get near them is broken, one that gets there slowly is short of steps.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from sportcap.body.model import BodyModel, load_body_model
from sportcap.sparkle import data
from sportcap.sparkle.model import LOSS_WEIGHTS, losses, total_loss
from sportcap.sparkle.points import trim
from sportcap.sparkle.train import TrainConfig
from sportcap.sparkle.validate import evaluate


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, type=Path, help="a window cache folder (sportcap train --data)")
    p.add_argument("--config", default="configs/model/cpu.yaml")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--overfit", type=int, default=0, metavar="STEPS", help="train this long on 64 fixed windows instead")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = TrainConfig.load(args.config, (("model.view_align", "true"), ("train.smpl_joints_weight", "0.03")))
    arrays = data.read([args.data / "train_0.npz"])
    if args.overfit:
        arrays = {k: v[:64] for k, v in arrays.items()}
    windows = data.Windows(arrays, augment=not args.overfit)
    body_data = load_body_model().data
    torch.manual_seed(0)
    model = cfg.build_model(body_data)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    weights = LOSS_WEIGHTS | {"smpl_joints": cfg.train["smpl_joints_weight"]}

    def step(s: int) -> np.ndarray:
        model.train()
        rng = np.random.default_rng(s)
        t = [time.perf_counter()]
        b = windows.batch(rng.integers(0, len(windows), cfg.train["batch"]), rng, align=True)
        b["points"], b["mask"], b["part"], b["anchor"] = trim(b["points"], b["mask"], b["part"], b["anchor"])
        t.append(time.perf_counter())
        out = model(b["points"], b["mask"])
        t.append(time.perf_counter())
        loss = total_loss(losses(out, b), weights)
        t.append(time.perf_counter())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t.append(time.perf_counter())
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        t.append(time.perf_counter())
        return np.diff(t)

    if args.overfit:
        body = BodyModel(body_data)
        for s in range(1, args.overfit + 1):
            step(s)
            if s % 250 == 0 or s == args.overfit:
                m = evaluate(model, windows, body, vertices=False)
                print(f"step {s}: network joints J Err(L) {m['sparkle_j_err_l']:.1f} mm, J Err(G) {m['sparkle_j_err_g']:.1f} mm "
                      f"on the 64 training windows", flush=True)
        return 0
    for s in range(3):
        step(s)
    med = np.median([step(s) for s in range(3, 13)], 0)
    print(f"median of 10 steps, {args.threads} thread(s), batch {cfg.train['batch']}: " + ", ".join(
        f"{k} {1000 * v:.0f} ms" for k, v in zip(("batch", "forward", "loss", "backward", "optimiser"), med))
        + f"; {med.sum():.2f} s a step")
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for s in range(13, 16):
            step(s)
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
