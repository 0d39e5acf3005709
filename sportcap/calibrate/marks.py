"""A user's marked points: a few returns picked in a sensor's own frame, with their venue coordinates.

MARKS.yaml:

    marks:
      - sensor: os1_west
        point: [12.31, -3.02, -5.40]   # the return, sensor frame, metres
        venue: [-52.5, -3.66, 0.0]     # where it is: venue frame, metres (here a goal post's foot)
    sigma_m: 0.05                      # how well the marks are placed (default 0.05 m)
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import yaml

from sportcap.config import parse_yaml, yaml_problem
from sportcap.errors import ConfigError


@dataclass(frozen=True)
class Mark:
    sensor: str
    point: np.ndarray  # (3,) sensor frame
    venue: np.ndarray  # (3,) venue frame


def read_marks(path: str | os.PathLike) -> tuple[list[Mark], float]:
    """The marks and their sigma (m) from a MARKS.yaml (ConfigError naming the file and key)."""
    try:
        with open(path) as f:
            doc = parse_yaml(f.read()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({yaml_problem(e)})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("marks"), list) or not doc["marks"]:
        raise ConfigError(f"{path}: marks: expected a list of {{sensor, point, venue}}")
    out = []
    for k, m in enumerate(doc["marks"]):
        try:
            p, v = np.asarray(m["point"], float).reshape(3), np.asarray(m["venue"], float).reshape(3)
            out.append(Mark(str(m["sensor"]), p, v))
        except (KeyError, TypeError, ValueError):
            raise ConfigError(f"{path}: marks[{k}]: needs sensor, point [x, y, z] and venue [x, y, z]") from None
        if not (np.isfinite(p).all() and np.isfinite(v).all()):
            raise ConfigError(f"{path}: marks[{k}]: coordinates must be finite")
    sigma = doc.get("sigma_m", 0.05)
    if not isinstance(sigma, (int, float)) or isinstance(sigma, bool) or not sigma > 0:
        raise ConfigError(f"{path}: sigma_m: expected a positive number, got {sigma!r}")
    return out, float(sigma)
