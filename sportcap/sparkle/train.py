"""`sportcap train`: simulate the window cache once, then train Sparkle (or the baseline) on it.

Deterministic for a config and seed: batch composition and augmentation come from
rng([seed, step]), so a resumed run draws what an uninterrupted one would have. The learning
rate follows a cosine over the configured steps; validation runs every `val_every` steps on the
held-out trials' windows and at the end. Outputs in DIR: data/ (shards), last.pt (resumable),
model.pt (weights, config and meta: what `sportcap process --checkpoint` loads), log.jsonl.
A run can start from another checkpoint's weights (`init`, e.g. the shipped one, to fine-tune it
on other data): its step count carries on, with a fresh optimiser.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from sportcap.atomic import atomic_path
from sportcap.body.model import BodyModel, load_body_model
from sportcap.config import Choice, ListOf, Number, Optional, display_path, find_config, load_yaml
from sportcap.errors import ConfigError, InputError
from sportcap.sparkle import checkpoint, data
from sportcap.sparkle.baseline import BaselineConfig, DirectRegression
from sportcap.sparkle.baseline import losses as baseline_losses
from sportcap.sparkle.model import (
    LOSS_WEIGHTS,
    ModelConfig,
    Sparkle,
    losses,
    parameter_count,
    total_loss,
)
from sportcap.sparkle.points import trim
from sportcap.sparkle.validate import evaluate

_INT = Number(1, 1e9, integer=True)
_WIDTHS = [Number(1, 1e6, integer=True)]
SCHEMA = {
    "kind": Optional(Choice(("sparkle", "direct")), "sparkle"),
    "model": Optional({k: Optional(bool if isinstance(v.default, bool) else _WIDTHS if isinstance(v.default, tuple) else _INT)
                       for k, v in {**ModelConfig.__dataclass_fields__, **BaselineConfig.__dataclass_fields__}.items()}, {}),
    "data": {
        "window": Optional(_INT, 8), "max_points": Optional(_INT, 512), "frame_rate_hz": Optional(Number(1, 100), 10.0),
        "distance_m": Optional([Number(0.5, 300)], [5.0, 60.0]), "sensor_height_m": Optional([Number(0, 50)], [1.5, 8.0]),
        "sensors": Optional([str], None), "max_occluders": Optional(Number(0, 3, integer=True), 3),
        "max_views": Optional(Number(1, 8, integer=True), 3), "mirror": Optional(bool, True),
        "train_windows": _INT, "val_windows": _INT, "shards": Optional(_INT, 1),
        "rigs": Optional(ListOf({"sensors": str, "venue": str}, min_len=1), None),
        "rig_train_windows": Optional(Number(0, 1e9, integer=True), 0),
        "rig_val_windows": Optional(Number(0, 1e9, integer=True), 0),
        "near_m": Optional(Number(0.5, 300), None),
        "near_train_windows": Optional(Number(0, 1e9, integer=True), 0),
        "near_val_windows": Optional(Number(0, 1e9, integer=True), 0),
        "seed": Optional(Number(0, 2**31, integer=True), 0),  # the simulation's; train.seed the batches'
    },
    "train": {
        "seed": Optional(Number(0, 2**31, integer=True), 0), "batch": Optional(_INT, 16), "lr": Optional(Number(1e-6, 1), 1e-3),
        "steps": _INT, "val_every": Optional(_INT, 500), "checkpoint_every": Optional(_INT, 200),
        "threads": Optional(_INT, 1), "warmup": Optional(Number(0, 1e9, integer=True), 200),
        "smpl_joints_weight": Optional(Number(0, 100), 0.0),  # Sparkle's solver-body joint loss (not the paper's)
    },
}


@dataclass(frozen=True)
class TrainConfig:
    kind: str
    model: dict
    data: dict
    train: dict
    source: str

    @staticmethod
    def load(path: str | os.PathLike, overrides: tuple[tuple[str, str], ...] = ()) -> TrainConfig:
        """The config at path, with dotted-key overrides (("model.heads", "8"), ...; YAML values) applied
        before validation, so a bad override is named like a bad key in the file. A bare name
        (cpu, paper, direct) is the shipped configs/model/<name>.yaml."""
        path = find_config("model", path)
        c = load_yaml(path, SCHEMA, overrides)
        cls = ModelConfig if c["kind"] == "sparkle" else BaselineConfig
        try:
            cls.from_dict(c["model"])
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{display_path(path)}: {e}") from None
        data_cfg = {k: v for k, v in c["data"].items() if v is not None}
        source = " ".join([display_path(path), *(f"--set {k}={v}" for k, v in overrides)])
        return TrainConfig(c["kind"], c["model"], data_cfg, c["train"], source)

    def build_model(self, body_data) -> torch.nn.Module:
        if self.kind == "sparkle":
            return Sparkle(ModelConfig.from_dict(self.model), body_data)
        return DirectRegression(BaselineConfig.from_dict(self.model), body_data)


def shard_seed(seed: int, split: str, i: int, kind: str = "random") -> int:
    return 1000 * seed + (500 if split == "val" else 0) + data.KINDS[kind][1] + i


def _build_shard(job):
    sample_cfg, windows, path = job
    torch.set_num_threads(1)
    data.build(sample_cfg, windows, path)
    return path


def ensure_data(cfg: TrainConfig, data_dir: Path) -> tuple[list[Path], list[Path]]:
    """The cache's shards in data_dir, simulating the missing ones (one process per shard):
    {split}_{i}.npz with random views, {split}_rig_{i}.npz seen by the config's rigs and
    {split}_near_{i}.npz by the rigs with the person near a sensor. A shard already there must
    have been simulated from this config's data section (else DataError)."""
    d, seed = cfg.data, cfg.data.get("seed", 0)
    k = d.get("shards", 1)
    jobs, paths = [], {"train": [], "val": []}
    for kind, split in itertools.product(data.KINDS, ("train", "val")):
        total = d[f"{split}_windows"] if kind == "random" else d.get(f"{kind}_{split}_windows", 0)
        n = min(k if split == "train" else 1, total)
        for i in range(n):
            p = data_dir / f"{split}_{data.KINDS[kind][0]}{i}.npz"
            paths[split].append(p)
            sample_cfg, windows = data.sample_config(d, split, shard_seed(seed, split, i, kind), kind), math.ceil(total / n)
            if p.exists():
                data.check(p, sample_cfg, windows)
            else:
                jobs.append((sample_cfg, windows, p))
    if jobs:
        print(f"simulating {len(jobs)} data shard(s) into {data_dir} ...", flush=True)
        with ProcessPoolExecutor(max_workers=min(len(jobs), os.cpu_count() or 1)) as ex:
            list(ex.map(_build_shard, jobs))
    return paths["train"], paths["val"]


def _lr(step: int, cfg: dict) -> float:
    warm = cfg["warmup"]
    if step < warm:
        return cfg["lr"] * (step + 1) / warm
    return cfg["lr"] * 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warm) / max(1, cfg["steps"] - warm))))


def _check_same_settings(obj: dict, model: torch.nn.Module, path) -> None:
    """Refuse weights saved with other model settings than this run's. Settings that change no
    weight's shape (view_align, the input frame; the ablation switches) would load and train on
    silently, and the run would relearn what the weights knew."""
    plain = lambda cfg: json.loads(json.dumps(asdict(cfg)))  # tuples as lists, as saved  # noqa: E731
    ours, theirs = plain(model.cfg), plain(type(model.cfg).from_dict(obj["config"]))  # defaults filled in
    differ = [k for k in ours if ours[k] != theirs[k]]
    if differ:
        raise checkpoint.CheckpointError(f"{path}: saved with " + ", ".join(f"model.{k}={json.dumps(theirs[k])}" for k in differ)
                                         + ", this run's config has " + ", ".join(json.dumps(ours[k]) for k in differ)
                                         + " (" + " ".join(f"--set model.{k}={json.dumps(theirs[k])}" for k in differ) + " to go on from it)")


def _git_commit() -> str:
    """HEAD's short hash, "+dirty" when tracked files differ from it ("unknown" outside a checkout)."""
    git = lambda *a: subprocess.run(["git", *a], capture_output=True, text=True, timeout=5,  # noqa: E731
                                    cwd=Path(__file__).parent).stdout.strip()
    try:
        head = git("rev-parse", "--short", "HEAD")
        return (head + ("+dirty" if git("status", "--porcelain", "--untracked-files=no") else "")) if head else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _total_steps(meta: dict) -> int | None:
    """The steps a checkpoint's weights have had over all their runs; None where a checkpoint from
    before this was recorded was itself fine-tuned (its parents' steps are not in its meta)."""
    if meta.get("total_steps") is not None:
        return int(meta["total_steps"])
    return int(meta.get("steps", 0)) if meta.get("init") is None else None


def _lineage_steps(step: int, started_from: dict | None) -> int | None:
    """This run's weights' steps over all runs: a restarted schedule counts from 0 on top of the
    parent's, a carried-on one from the parent's step count."""
    if started_from is None:
        return step
    if started_from.get("total_steps") is None:
        return None
    return started_from["total_steps"] + step - (0 if started_from["restart_schedule"] else started_from["steps"])


def train(cfg: TrainConfig, out: str | os.PathLike, data_dir: str | os.PathLike | None = None, resume: bool = True,
          device: str | None = None, progress: bool = True, init: str | os.PathLike | None = None,
          restart_schedule: bool = False) -> Path:
    """Train to OUT/model.pt; the window cache is data_dir (default OUT/data), shared between runs
    whose `data` sections agree (the baseline trains on Sparkle's cache).

    init: start from that checkpoint's weights and step count, carrying its cosine schedule on; with
    restart_schedule the steps count from 0 (a fresh warm-up and cosine), for weights that must
    relearn part of the task (another anchor set) rather than polish it.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    commit = _git_commit()  # before the cache is built: the tree may move on during a long build
    t = cfg.train
    torch.set_num_threads(t["threads"])
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    train_paths, val_paths = ensure_data(cfg, Path(data_dir) if data_dir else out / "data")
    tr, va = data.Windows(data.read(train_paths), augment=True), data.Windows(data.read(val_paths), augment=False)
    body_data = load_body_model().data
    torch.manual_seed(t["seed"])
    model = cfg.build_model(body_data).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=t["lr"], weight_decay=1e-4)
    step, history, started_from = 0, [], None
    last = out / "last.pt"
    if resume and last.exists():
        obj = checkpoint.read(last, device)
        _check_same_settings(obj, model, last)
        checkpoint.load_weights(model, obj["state_dict"], last)
        opt.load_state_dict(obj["train_state"]["optimizer"])
        step, history = obj["train_state"]["step"], obj["train_state"]["history"]
        started_from = obj["train_state"].get("init")  # a resumed fine-tune keeps its parent in the meta
        print(f"resumed {display_path(last)} at step {step}", flush=True)
    elif init is not None:
        obj = checkpoint.read(init, device)
        if obj["kind"] != ("sparkle" if cfg.kind == "sparkle" else "DirectRegression"):
            raise checkpoint.CheckpointError(f"{init}: a {obj['kind']} checkpoint cannot start a {cfg.kind} run")
        _check_same_settings(obj, model, init)
        adopted = checkpoint.load_weights(model, obj["state_dict"], init, adopt_asset=True)
        if adopted:
            print(f"note: {display_path(init)} was trained with another body asset; fine-tuning onto this one "
                  f"(kept this asset's {', '.join(adopted)})", flush=True)
        started_from = {"checkpoint": display_path(init), "steps": int(obj["meta"].get("steps", 0)),
                        "commit": obj["meta"].get("commit", ""), "restart_schedule": restart_schedule,
                        "total_steps": _total_steps(obj["meta"])}
        if not restart_schedule:
            step, history = started_from["steps"], list(obj["meta"].get("history", []))
            if step >= t["steps"]:
                raise InputError(f"{init}: already trained {step} steps; ask for more (--steps)")
        print(f"starting from {display_path(init)} ({started_from['steps']} steps) at step {step}", flush=True)
    n_params = parameter_count(model)
    print(f"{cfg.kind} model: {n_params:,} parameters; {len(tr)} train / {len(va)} val windows; {t['steps']} steps on {device}", flush=True)
    body = BodyModel(body_data)
    loss_fn = losses if cfg.kind == "sparkle" else baseline_losses
    weights = LOSS_WEIGHTS | {"smpl_joints": t["smpl_joints_weight"]}
    t0, step0, log = time.monotonic(), step, (out / "log.jsonl").open("a")
    while step < t["steps"]:
        model.train()
        rng = np.random.default_rng([t["seed"], step])
        b = tr.batch(rng.integers(0, len(tr), t["batch"]), rng, align=model.cfg.view_align)
        b["points"], b["mask"], b["part"], b["anchor"] = trim(b["points"], b["mask"], b["part"], b["anchor"])
        b = {k: v.to(device) for k, v in b.items()}
        for g in opt.param_groups:
            g["lr"] = _lr(step, t)
        parts = loss_fn(model(b["points"], b["mask"]), b)
        loss = total_loss(parts, weights)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        step += 1
        if step % 50 == 0:
            log.write(json.dumps({"step": step, "loss": float(loss.detach()), **{k: float(v.detach()) for k, v in parts.items()}}) + "\n")
            log.flush()
            if progress:
                rate = (step - step0) / (time.monotonic() - t0)
                print(f"  step {step}/{t['steps']}  loss {float(loss.detach()):.3f}  {rate:.2f} steps/s  {(t['steps'] - step) / rate / 60:.1f} min left", flush=True)
        if step % t["val_every"] == 0 or step == t["steps"]:
            m = evaluate(model, va, body.to(device), vertices=False)
            history.append({"step": step, **m})
            log.write(json.dumps({"step": step, "val": m}) + "\n")
            log.flush()
            print(f"  val @ {step}: network joints J Err(L) {m['sparkle_j_err_l']:.1f} mm, (G) {m['sparkle_j_err_g']:.1f} mm; Ang Err {m['ang_err']:.1f} deg", flush=True)
        if step % t["checkpoint_every"] == 0 or step == t["steps"]:
            checkpoint.write(last, model, {"step": step}, {"optimizer": opt.state_dict(), "step": step, "history": history,
                                                          "init": started_from})
    final = evaluate(model, va, body.to(device)) | {"within_30m": evaluate(model, va, body.to(device), max_distance_m=30.0)}
    meta = {
        "kind": cfg.kind, "config": cfg.source, "parameters": n_params, "steps": step, "window": cfg.data["window"],
        "data_version": data.DATA_VERSION, "data": cfg.data, "train": t, "val": final, "history": history,
        "device": device, "torch": str(torch.__version__), "commit": commit, "body_model": body_data.meta.get("source", ""),
        "train_seconds_this_run": round(time.monotonic() - t0, 1), "init": started_from,
        "total_steps": _lineage_steps(step, started_from),
    }
    path = checkpoint.write(out / "model.pt", model.cpu(), meta)
    with atomic_path(out / "val.json") as tmp:
        tmp.write_text(json.dumps(final, indent=1))
    print(f"wrote {display_path(path)} (val J Err(L) {final['j_err_l']:.1f} mm, J Err(G) {final['j_err_g']:.1f} mm, "
          f"Ang Err {final['ang_err']:.1f} deg; within 30 m: {final['within_30m']['j_err_l']:.1f} / "
          f"{final['within_30m']['j_err_g']:.1f} mm, {final['within_30m']['ang_err']:.1f} deg)", flush=True)
    return path

