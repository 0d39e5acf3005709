"""The `sportcap` subcommands by concern (sportcap.cli builds the command line from them).

Each module's `add_parsers(sub)` adds its commands to the subparsers `sub`, each with its
handler as `func` (args -> exit status). A handler imports what its command needs when it runs,
so that building the parser, and `sportcap --help`, import none of the pipeline (torch, rerun,
warp): tests/test_cli.py checks it.

- `run`: demo, simulate, config show, process, convert, calibrate, batch;
- `results`: analytics, export, eval, eval-pose, render-frame;
- `motions`: motions import / list / render, train;
- `benchmarks`: bench body, samples, motion, pose, fit, pipeline, tracking.
"""

from __future__ import annotations

from pathlib import Path


def refuse_overwriting(outputs, *inputs) -> None:
    """OutputError when one of a command's outputs is one of its inputs (sportcap.atomic.check_not_inputs);
    inputs that are not paths (None, a config name) are left out."""
    from sportcap.atomic import check_not_inputs

    check_not_inputs(outputs, [i for i in inputs if i is not None and Path(i).exists()])
