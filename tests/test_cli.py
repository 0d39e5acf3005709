"""The command line's start: `sportcap --help`, a command's help and a missing input answer without
importing the pipeline's heavy libraries (tools/bench_cli_start.py times them)."""

import json
import subprocess
import sys

import pytest

HEAVY = ("torch", "rerun", "warp", "numpy", "scipy", "pandas", "mcap", "foxglove", "yaml", "tqdm")

# Runs the command line in a fresh interpreter and prints its exit status and the modules it loaded.
PROBE = """
import json, sys
from sportcap.cli import main
try:
    rc = main(sys.argv[1:])
except SystemExit as e:
    rc = e.code
print(json.dumps({"rc": rc, "modules": sorted(sys.modules)}))
"""


def _probe(*argv):
    r = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, check=True)
    return json.loads(r.stdout.splitlines()[-1]), r.stderr


@pytest.mark.parametrize("argv", [["--help"], ["process", "--help"], ["bench", "pipeline", "--help"]])
def test_help_imports_no_heavy_module(argv):
    out, _ = _probe(*argv)
    assert out["rc"] == 0
    loaded = [m for m in out["modules"] if m.split(".")[0] in HEAVY]
    assert not loaded, f"sportcap {' '.join(argv)} imported {loaded[:10]}"


def test_a_missing_input_answers_before_the_pipeline_loads(tmp_path):
    out, err = _probe("process", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "r"))
    assert out["rc"] == 1
    assert err.strip() == f"sportcap: {tmp_path / 'nope.mcap'}: no such file or folder"
    assert not [m for m in out["modules"] if m.split(".")[0] in HEAVY]
    assert not (tmp_path / "r").exists()


def test_every_command_is_on_the_command_line():
    from sportcap.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert list(sub.choices) == ["demo", "simulate", "config", "process", "convert", "calibrate", "batch", "analytics",
                                 "export", "eval", "eval-pose", "render-frame", "motions", "train", "bench"]
    assert all(callable(p.get_default("func")) for name, p in sub.choices.items() if name not in ("config", "motions", "bench"))
