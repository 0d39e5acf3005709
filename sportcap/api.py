"""The Python API, for notebooks and scripts: run the pipeline and load what it wrote.

    import sportcap

    summary = sportcap.process("session.mcap", "out/run")  # what `sportcap process` does
    result = sportcap.load_result("out/run")
    result.tracks    # pandas DataFrame: tracks.csv, one row per confirmed track and frame
    result.bodies    # dict of arrays: bodies.npz (None when the run had no body capture)
    result.players   # pandas DataFrame: players.csv (None when it is absent)
    result.summary   # dict: summary.json

`import sportcap` stays light: torch, rerun and the pipeline load on the first call.
"""

from __future__ import annotations

import json
import os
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


def process(log: str | os.PathLike, out: str | os.PathLike, config: str | os.PathLike | None = None, *,
            venue: str | None = None, calibration: str | os.PathLike | None = None,
            checkpoint: str | os.PathLike | None = None, pose: bool = True, progress: bool = False) -> dict:
    """Run the pipeline on one log into folder `out`, as `sportcap process` does; returns the summary.

    config: a name in configs/pipeline or a YAML path (None: the default); venue, calibration,
    checkpoint and pose override it as the command's --venue, --calibration, --checkpoint and
    --no-pose do.
    """
    from sportcap.pipeline import PipelineConfig
    from sportcap.pipeline import process as run

    cfg = PipelineConfig.load(config).with_overrides(venue, None if pose else False, checkpoint)
    return run(log, out, cfg, calibration=None if calibration is None else str(calibration), progress=progress)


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
