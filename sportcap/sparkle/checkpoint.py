"""Checkpoint files: the weights, the model config they fit, and where they came from.

A checkpoint is one torch file of plain containers and tensors, read with weights_only=True (never
unpickled as code). Its buffers (anchors, M_J2A, rest joints, template) are what the body asset gave
when it was trained; weights are only loaded onto a model built from the same asset, since a network
trained on other anchors would silently predict those.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict
from pathlib import Path

import torch

from sportcap.atomic import atomic_path, library_reason
from sportcap.body.model import load_body_model
from sportcap.errors import InputError
from sportcap.sparkle.model import ModelConfig, Sparkle

FORMAT = "sportcap-sparkle-2"  # 2: frame-centred PointNet input (1-weights would run wrong)
DEFAULT_CHECKPOINT = Path(__file__).parent / "assets" / "sparkle_cpu.pt"


class CheckpointError(InputError):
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
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: {library_reason(e)})") from None
    found = obj.get("format") if isinstance(obj, dict) else type(obj).__name__
    if found != FORMAT:
        if str(found).startswith("sportcap-sparkle-"):
            raise CheckpointError(f"{path}: made by another sportcap version (format {found}, this one reads {FORMAT}): retrain it")
        raise CheckpointError(f"{path}: not a sportcap Sparkle checkpoint (format {found!r})")
    _check_contents(obj, path)
    return obj


MAX_WINDOW = 256  # frames in a pose window (the paper's is 32): more is a damaged or hostile meta
_MAX_SIZE = 8192  # any width, layer or head count in a model config (the paper's widest is 1024)


def _check_contents(obj: dict, path) -> None:
    """Refuse, before anything is built from it, a checkpoint whose meta or config asks for
    absurd sizes (a window of 100,000 frames would allocate 74.5 GiB) or whose weights are not all
    finite: one CheckpointError naming the file and the key."""
    meta, config, state = obj.get("meta"), obj.get("config"), obj.get("state_dict")
    if not isinstance(meta, dict) or not isinstance(config, dict) or not isinstance(state, dict):
        raise CheckpointError(f"{path}: not a sportcap Sparkle checkpoint (meta, config and state_dict must be mappings)")
    window = meta.get("window")
    if "window" in meta and not (isinstance(window, int) and not isinstance(window, bool) and 1 <= window <= MAX_WINDOW):
        raise CheckpointError(f"{path}: meta.window: expected a whole number of frames in [1, {MAX_WINDOW}], got {window!r}")
    for key, value in config.items():
        for v in value if isinstance(value, (list, tuple)) else [value]:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if not math.isfinite(v) or (isinstance(v, int) and not 0 <= v <= _MAX_SIZE):
                raise CheckpointError(f"{path}: config.{key}: {value!r} is not a size a model can have (at most {_MAX_SIZE})")
    for name, t in state.items():
        if not isinstance(t, torch.Tensor):
            raise CheckpointError(f"{path}: state_dict.{name}: not a tensor")
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise CheckpointError(f"{path}: state_dict.{name}: holds NaN or infinite weights (a training run that diverged?)")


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
    load_weights(model, obj["state_dict"], path)
    return model.to(device).eval(), obj["meta"]


def load_weights(model: torch.nn.Module, state: dict, path, adopt_asset: bool = False) -> list[str]:
    """Load a state dict onto a model built from the current body asset.

    Every buffer of our models is derived from the asset, so a buffer that differs from the built
    model's means the weights were trained on another asset (another anchor set): refused, or with
    adopt_asset (fine-tuning onto the new asset) the built model's buffers are kept. Returns the
    names of the buffers that differed.
    """
    saved = set(model.state_dict())  # non-persistent buffers are rebuilt from the asset, never saved
    fixed = {k: b.detach().clone() for k, b in model.named_buffers() if k in saved}
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit the model config ({str(e).splitlines()[0][:200]})") from None
    # 1e-5: the asset's buffers are recomputed at build time, so they may differ by float32 rounding
    differ = [k for k, b in fixed.items() if not torch.allclose(b, state[k].to(b), atol=1e-5)]  # shapes: load_state_dict checked them
    if differ and not adopt_asset:
        raise CheckpointError(f"{path}: trained with another body asset ({', '.join(differ)} differ): "
                              "retrain it, or fine-tune it onto this asset with sportcap train --init")
    with torch.no_grad():
        for k in differ:
            model.get_buffer(k).copy_(fixed[k])
    return differ


def _plain(x):
    """Tuples to lists, numpy to Python, recursively (weights_only loading accepts plain containers)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if hasattr(x, "tolist") and not isinstance(x, torch.Tensor):  # numpy scalars and arrays
        return x.tolist()
    return x
