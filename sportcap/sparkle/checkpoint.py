"""Checkpoint files: the weights, the model config they fit, and where they came from.

A checkpoint is one torch file of plain containers and tensors, read with weights_only=True (never
unpickled as code). It names the body asset it was trained with, since the network's anchors and
template come from it.
"""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path

import torch

from sportcap.atomic import atomic_path
from sportcap.body.model import load_body_model
from sportcap.sparkle.model import ModelConfig, Sparkle

FORMAT = "sportcap-sparkle-2"  # 2: frame-centred PointNet input (1-weights would run wrong)
DEFAULT_CHECKPOINT = Path(__file__).parent / "assets" / "sparkle_cpu.pt"


class CheckpointError(ValueError):
    pass


def write(path: str | os.PathLike, model: torch.nn.Module, meta: dict, extra: dict | None = None) -> Path:
    """Atomically write weights + config + meta (+ optional training state for resuming)."""
    kind = "sparkle" if isinstance(model, Sparkle) else type(model).__name__  # baseline: "DirectRegression"
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    obj = {"format": FORMAT, "kind": kind, "config": _plain(asdict(model.cfg)), "state_dict": state, "meta": _plain(meta)}
    if extra:
        obj["train_state"] = extra
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return Path(path)


def read(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """The checkpoint's dict; a missing, corrupt or foreign file raises CheckpointError naming it."""
    try:
        obj = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint") from None
    except Exception as e:  # torch raises many types for corrupt or unsafe files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: {str(e).splitlines()[0][:200]})") from None
    found = obj.get("format") if isinstance(obj, dict) else type(obj).__name__
    if found != FORMAT:
        if str(found).startswith("sportcap-sparkle-"):
            raise CheckpointError(f"{path}: made by another sportcap version (format {found}, this one reads {FORMAT}): retrain it")
        raise CheckpointError(f"{path}: not a sportcap Sparkle checkpoint (format {found!r})")
    return obj


def load(path: str | os.PathLike = DEFAULT_CHECKPOINT, device: str | torch.device = "cpu", body_data=None) -> tuple[torch.nn.Module, dict]:
    """(model in eval mode, meta) from a checkpoint file."""
    obj = read(path, device)
    body_data = body_data or load_body_model().data
    if obj["kind"] == "sparkle":
        model = Sparkle(ModelConfig.from_dict(obj["config"]), body_data)
    else:
        from sportcap.sparkle.baseline import BaselineConfig, DirectRegression

        if obj["kind"] != DirectRegression.__name__:
            raise CheckpointError(f"{path}: unknown model kind {obj['kind']!r}")
        model = DirectRegression(BaselineConfig.from_dict(obj["config"]), body_data)
    try:
        model.load_state_dict(obj["state_dict"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit the model config ({str(e).splitlines()[0][:200]})") from None
    return model.to(device).eval(), obj["meta"]


def _plain(x):
    """Tuples to lists, numpy to Python, recursively (weights_only loading accepts plain containers)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if hasattr(x, "tolist") and not isinstance(x, torch.Tensor):  # numpy scalars and arrays
        return x.tolist()
    return x
