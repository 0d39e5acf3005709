"""The torch device a command runs its network on: the CPU unless asked, a GPU only where there is one.

Nothing in sportcap needs a GPU; `--device cuda` (process, train) moves the network there where
torch finds one, and is a one-line error where it does not.
"""

from __future__ import annotations

from sportcap.errors import ConfigError


def resolve_device(name: str) -> str:
    """`--device NAME` checked against this machine: "cpu", "cuda", "cuda:N" or "mps" as torch
    spells it; ConfigError naming the flag when this machine has no such device."""
    import torch

    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise ConfigError(f"--device {name}: not a torch device (cpu, cuda, cuda:N, mps)") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            why = "this torch is built without CUDA" if torch.version.cuda is None else "torch finds no CUDA GPU here"
            raise ConfigError(f"--device {name}: {why} (torch {torch.__version__}); leave --device out to run on the CPU")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ConfigError(f"--device {name}: this machine has {torch.cuda.device_count()} CUDA GPU(s), numbered from 0")
    elif device.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"--device {name}: no Apple GPU (MPS) here; leave --device out to run on the CPU")
    elif device.type not in ("cpu", "cuda", "mps"):
        raise ConfigError(f"--device {name}: sportcap runs on cpu, cuda or mps, not {device.type}")
    return str(device)


def describe(device: str) -> str:
    """The device with its name, for a command's summary: 'cuda:0 (NVIDIA H100 80GB HBM3)', 'cpu'."""
    import torch

    d = torch.device(device)
    if d.type == "cuda":
        index = d.index if d.index is not None else torch.cuda.current_device()
        return f"cuda:{index} ({torch.cuda.get_device_name(index)})"
    return str(d)
