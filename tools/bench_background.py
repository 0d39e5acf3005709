"""The background model's cost per sweep, against the committed version of the same module, on one
simulated session's sweeps (the same sweeps, alternated, in one process).

    python tools/bench_background.py SESSION/session.mcap [--baseline OLD_BACKGROUND.py] [--sweeps 120]

`--baseline` is a copy of an earlier sportcap/detect/background.py (e.g. `git show
HEAD:sportcap/detect/background.py > old.py`); without it only this version is timed. Prints the
median milliseconds of RangeBackground.apply per sweep and, with a baseline, their ratio.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time

import numpy as np

from sportcap.detect.background import RangeBackground
from sportcap.formats import open_log


def _load(path: str):
    spec = importlib.util.spec_from_file_location("baseline_background", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod.RangeBackground


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("log", help="a recording (a simulated session.mcap)")
    p.add_argument("--baseline", default=None, help="an earlier background.py to time against")
    p.add_argument("--sweeps", type=int, default=120, help="sweeps timed (default 120)")
    args = p.parse_args(argv)
    sweeps = [f for _, f in zip(range(args.sweeps), open_log(args.log).read())]
    models = {"this": RangeBackground()}
    if args.baseline:
        models["baseline"] = _load(args.baseline)()
    ms: dict[str, list[float]] = {k: [] for k in models}
    for f in sweeps:
        for name, bg in models.items():
            t = time.perf_counter()
            bg.apply(f.sensor, f.stamp_ns, f.points, f.ring)
            ms[name].append((time.perf_counter() - t) * 1e3)
    med = {k: float(np.median(v)) for k, v in ms.items()}
    print(
        f"{len(sweeps)} sweeps of {np.mean([len(f.points) for f in sweeps]):.0f} points: "
        + ", ".join(f"{k} {v:.2f} ms a sweep (median)" for k, v in med.items())
        + (f"; ratio {med['this'] / med['baseline']:.2f}" if "baseline" in med else "")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
