"""The Python API, for notebooks and scripts: run the pipeline and load what it wrote.

    import sportcap

    summary = sportcap.process("session.mcap", "out/run")  # what `sportcap process` does
    sportcap.process("session.mcap", "out/fit", config="fit")  # a named config (or a YAML path)
    sportcap.process("session.mcap", "out/quick", config={"pose": {"enabled": False}})  # overrides
    result = sportcap.load_result("out/run")
    result.tracks    # pandas DataFrame: tracks.csv, one row per confirmed track and frame
    result.bodies    # dict of arrays: bodies.npz (None when the run had no body capture)
    result.players   # pandas DataFrame: players.csv (None when it is absent)
    result.summary   # dict: summary.json

`import sportcap` stays light: torch, rerun and the pipeline load on the first call.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sportcap.errors import InputError


@dataclass(frozen=True, eq=False)
class Result:
    """A complete result folder, loaded. Tables are pandas DataFrames, arrays numpy (layouts in
    docs/formats.md)."""

    folder: Path
    summary: dict
    tracks: Any
    bodies: dict | None
    players: Any | None
    team: Any | None


def process(log: str | os.PathLike, out: str | os.PathLike, config: str | os.PathLike | Mapping | None = None, *,
            venue: str | None = None, calibration: str | os.PathLike | None = None,
            checkpoint: str | os.PathLike | None = None, pose: bool = True, offline: bool = False,
            metadata: list[str | os.PathLike] | None = None, device: str = "cpu", progress: bool = False) -> dict:
    """Run the pipeline on one log into folder `out`, as `sportcap process` does; returns the
    summary (also out/summary.json; its keys in docs/formats.md).

    config: a name in configs/pipeline or a pipeline YAML's path (None: the default), a mapping
    of overrides in the YAML's sections applied to the defaults (e.g. {"pose": {"enabled": False},
    "tracker": {"offline": True}}; `sportcap config show` lists every key), or a
    sportcap.pipeline.PipelineConfig. A bad key or value is a ConfigError naming it. venue,
    calibration, checkpoint, pose, offline, metadata and device override it as the command's
    --venue, --calibration, --checkpoint, --no-pose, --offline, --metadata and --device do.
    """
    from sportcap.device import resolve_device
    from sportcap.pipeline import PipelineConfig
    from sportcap.pipeline import process as run

    if isinstance(config, PipelineConfig):
        cfg = config
    elif isinstance(config, Mapping):
        cfg = PipelineConfig.from_overrides(dict(config), "config")
    else:
        cfg = PipelineConfig.load(config)
    cfg = cfg.with_overrides(venue, None if pose else False, checkpoint)
    if offline:
        cfg = dataclasses.replace(cfg, tracker=dataclasses.replace(cfg.tracker, offline=True))
    return run(log, out, cfg, calibration=None if calibration is None else str(calibration), progress=progress,
               metadata=None if metadata is None else [str(m) for m in metadata], device=resolve_device(device))


def load_result(folder: str | os.PathLike) -> Result:
    """The result in `folder`; InputError when it holds no complete result (no summary.json)."""
    import pandas as pd

    from sportcap.export.bodies import read_bodies

    folder = Path(folder)
    marker = folder / "summary.json"
    if not marker.is_file():
        raise InputError(f"{folder}: not a complete sportcap result (no summary.json)")
    try:
        summary = json.loads(marker.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{marker}: not valid JSON ({e})") from None
    if not (folder / "tracks.csv").is_file():
        raise InputError(f"{folder}: no tracks.csv beside summary.json")

    def table(name: str):
        return pd.read_csv(folder / name) if (folder / name).is_file() else None

    bodies = read_bodies(folder / "bodies.npz") if (folder / "bodies.npz").is_file() else None
    return Result(folder, summary, table("tracks.csv"), bodies, table("players.csv"), table("team.csv"))
