"""What a long command does about what happens while it runs: a stop asked for (Ctrl-C, SIGTERM),
problems its readers report, and Python warnings its libraries raise.

- `StopOnSignal`: SIGINT and SIGTERM set a flag the frame loop checks, so the frames done so far
  are finished and written as a complete result marked interrupted; a second signal raises
  `Interrupted` at once. Installed only where the process still has Python's default handlers
  (a batch worker's or an embedding program's own handlers are left alone).
- `Problems`: the readers' reports (`sportcap.records.Problem`, or plain text notes), counted by
  kind; the first few of each kind are kept as lines, the rest counted, so a log with a thousand
  bad chunks gives a readable stderr and summary.json, and `damaged` says whether any lost data.
- `CountWarnings`: Python warnings (numpy's RuntimeWarnings on huge coordinates) counted by
  category, message and place instead of printed with their source lines.
"""

from __future__ import annotations

import os
import signal
import threading
import warnings
from pathlib import Path
from typing import Self

from sportcap.records import Problem

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A second SIGINT or SIGTERM during a run, or one before any frame was done: nothing is
    written. `signum`: which; the command exits 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum

    def __str__(self) -> str:
        return f"interrupted ({signal.Signals(self.signum).name}); nothing written"


class StopOnSignal:
    """Context manager; `signum` is the first SIGINT / SIGTERM received, else None (module docstring)."""

    def __init__(self):
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            for s in _SIGNALS:
                if signal.getsignal(s) in (signal.default_int_handler, signal.SIG_DFL):
                    self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()

    def _handle(self, signum: int, frame) -> None:
        if self.signum is not None:
            raise Interrupted(signum)
        self.signum = signum

    @property
    def name(self) -> str | None:
        return signal.Signals(self.signum).name if self.signum else None


class Problems:
    """Collects what readers report (module docstring); `add` is their `on_error`. Thread-safe:
    the read-ahead thread reports while the main thread runs."""

    def __init__(self, per_kind: int = 5, notes: int = 20):
        self._limits = {"note": notes}
        self._per_kind = per_kind
        self._lines: dict[str, list[str]] = {}
        self.counts: dict[str, int] = {}
        self.damaged = False
        self._damaging: set[str] = set()
        self._lock = threading.Lock()

    def add(self, problem: Problem | str) -> None:
        kind, damaged = (problem.kind, problem.damaged) if isinstance(problem, Problem) else ("note", False)
        with self._lock:
            self.counts[kind] = self.counts.get(kind, 0) + 1
            kept = self._lines.setdefault(kind, [])
            if len(kept) < self._limits.get(kind, self._per_kind):
                kept.append(str(problem))
            if damaged:
                self.damaged = True
                self._damaging.add(kind)

    def lines(self) -> list[str]:
        """The kept lines, by kind in the order first met, each kind's count of the rest after it."""
        out = []
        for kind, kept in self._lines.items():
            out += kept
            if self.counts[kind] > len(kept):
                out.append(f"... and {self.counts[kind] - len(kept)} more of these ({kind})")
        return out

    def reason(self, file: str | os.PathLike) -> str | None:
        """One line for why nothing could be read from `file`: the first damage, else the first
        report, without the file's name in front (the caller's message starts with it)."""
        firsts = [kept[0] for kind, kept in sorted(self._lines.items(), key=lambda kv: kv[0] not in self._damaging)]
        if not firsts:
            return None
        total = sum(self.counts.values())
        return firsts[0].removeprefix(f"{file}: ") + (f" (and {total - 1} more problem(s))" if total > 1 else "")


class CountWarnings:
    """Context manager counting Python warnings (module docstring). Warnings go through
    warnings.showwarning, which is process-wide: the reading thread's are counted too."""

    def __init__(self):
        self.counts: dict[tuple[str, str, str], int] = {}
        self._saved = None

    def __enter__(self) -> Self:
        self._saved = warnings.catch_warnings()
        self._saved.__enter__()
        warnings.simplefilter("always")  # count every one, not once per place
        warnings.showwarning = self._show
        return self

    def __exit__(self, *exc) -> None:
        self._saved.__exit__(*exc)

    def _show(self, message, category, filename, lineno, file=None, line=None) -> None:
        key = (category.__name__, str(message).splitlines()[0] if str(message) else "", f"{_short(filename)}:{lineno}")
        self.counts[key] = self.counts.get(key, 0) + 1

    def lines(self) -> list[str]:
        return [f"{cat}: {msg} ({where}), {n} time(s)" for (cat, msg, where), n in self.counts.items()]

    def to_json(self) -> list[dict]:
        return [{"category": c, "message": m, "where": w, "count": n} for (c, m, w), n in self.counts.items()]


def _short(filename: str) -> str:
    """A source file as `package/module.py` (numpy/core/..., sportcap/detect/...), not a full path."""
    p = Path(filename)
    for parent in p.parents:
        if (parent / "__init__.py").exists():
            continue
        return os.path.relpath(p, parent)
    return p.name
