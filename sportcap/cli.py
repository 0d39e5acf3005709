"""The `sportcap` command line: the top-level parser, and the one place errors become messages.

The subcommands live in sportcap.commands, by concern; `main` runs one and turns what sportcap
refuses on purpose into a one-line message and an exit status.
"""

from __future__ import annotations

import argparse
import signal
import sys

from sportcap.commands import benchmarks, motions, results, run


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sportcap", description="Multi-LiDAR player tracking and Sparkle body capture.")
    sub = p.add_subparsers(dest="command", required=True)
    for commands in (run, results, motions, benchmarks):  # the order `sportcap --help` lists them in
        commands.add_parsers(sub)
    return p


def main(argv=None) -> int:
    """Run a command; returns the exit status. What sportcap refuses on purpose (a SportcapError:
    a bad input, config or output) and an OSError naming its file (no such file, disk full) are
    one line `sportcap: ...` and status 1; an interrupt is status 128 + the signal (130 for
    Ctrl-C); anything else is a bug and keeps its traceback."""
    from sportcap.errors import SportcapError

    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        return _run(argv)
    except SportcapError as e:
        print(f"sportcap: {_one_line(e)}", file=sys.stderr)
        return 1
    except OSError as e:
        if e.filename is None:
            raise
        print(f"sportcap: {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:  # run_control.Interrupted says which signal; Ctrl-C otherwise
        signum = getattr(e, "signum", signal.SIGINT)
        print(f"sportcap: {e if str(e) else 'interrupted'}", file=sys.stderr)
        return 128 + int(signum)


def _run(argv: list[str]) -> int:
    from sportcap.allocator import keep_freed_memory

    keep_freed_memory()
    if argv[:1] == ["eval"]:  # its own parser (argparse cannot pass "--help" through a subcommand)
        return results.eval_tracks(argparse.Namespace(rest=argv[1:]))
    if argv[:1] == ["eval-pose"]:
        return results.eval_pose(argparse.Namespace(rest=argv[1:]))
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def _one_line(e: Exception) -> str:
    lines = [ln for ln in str(e).splitlines() if ln.strip()] or [type(e).__name__]
    return lines[0] + (f" (and {len(lines) - 1} more: {'; '.join(lines[1:])})" if len(lines) > 1 else "")


if __name__ == "__main__":
    sys.exit(main())
