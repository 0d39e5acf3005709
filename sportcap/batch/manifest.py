"""The batch manifest: which logs to run, each with its own ground truth, venue, calibration, config.

A YAML file, paths relative to the file:

    logs:
      - name: s1               # the output folder's name (default: the log's stem)
        log: s1/session.mcap   # required
        gt: s1/gt.npz          # ground truth, for `sportcap eval --manifest` (optional)
        venue: basketball      # a name in configs/venues or a venue YAML (optional)
        calibration: rig.yaml  # sensor poses, instead of the log's /tf (optional)
        config: fit            # a name in configs/pipeline or a pipeline YAML (optional)

or a folder: every `*.mcap` in it or below it, named by its stem. Everything is checked before
anything runs, and every problem is reported at once (each on its own line, naming the manifest
and the entry): unknown keys, missing files, unusable configs and venues, duplicate names.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from sportcap.config import display_path, find_config, parse_yaml, yaml_problem
from sportcap.errors import ConfigError

ENTRY_KEYS = ("name", "log", "gt", "venue", "calibration", "config")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+=-]*")


@dataclass(frozen=True)
class Entry:
    """One log of a manifest. Paths are absolute; venue and config are a shipped name or an
    absolute YAML path (None: the batch's default)."""

    name: str
    log: Path
    gt: Path | None = None
    venue: str | None = None
    calibration: Path | None = None
    config: str | None = None
    where: str = field(default="", compare=False)  # for messages: "logs[2] (s3)", or the log's path


class ManifestError(ConfigError):
    """Every problem of a manifest, one line each."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


def load_manifest(path: str | os.PathLike, check_logs: bool = True) -> list[Entry]:
    """The entries of a manifest YAML or folder (module docstring). check_logs=False skips the
    checks of what only processing needs (log, calibration, config, venue), for scoring results
    where the logs are not at hand. Raises ManifestError with every problem found."""
    path = Path(path)
    if path.is_dir():
        entries, problems = _folder(path), []
    elif path.is_file():
        entries, problems = _yaml(path)
    else:
        raise ManifestError([f"{path}: no such manifest file or folder"])
    if not entries and not problems:
        problems.append(f"{display_path(path)}: lists no logs")
    problems += _duplicates(path, entries)
    cache: dict = {}
    for e in entries:
        problems += _check(path, e, check_logs, cache)
    if problems:
        raise ManifestError(problems)
    return entries


def _folder(folder: Path) -> list[Entry]:
    logs = sorted(p for p in folder.rglob("*.mcap") if p.is_file() and not any(part.startswith(".") for part in p.relative_to(folder).parts))
    return [Entry(name=p.stem, log=p.resolve(), where=str(p.relative_to(folder))) for p in logs]


def _yaml(path: Path) -> tuple[list[Entry], list[str]]:
    src = display_path(path)
    try:
        doc = parse_yaml(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        return [], [f"{src}: cannot read ({e})"]
    except yaml.YAMLError as e:
        return [], [f"{src}: not valid YAML ({yaml_problem(e)})"]
    if not isinstance(doc, dict):
        return [], [f"{src}: expected a mapping with a 'logs' list, got {type(doc).__name__}"]
    problems = [f"{src}: unknown key {k!r} (known: logs)" for k in doc if k != "logs"]
    logs = doc.get("logs")
    if not isinstance(logs, list):
        return [], problems + [f"{src}: logs: expected a list of {{log: PATH, ...}} entries, got {type(logs).__name__}"]
    base, entries = path.parent, []
    for i, item in enumerate(logs):
        where = f"{src}: logs[{i}]"
        if not isinstance(item, dict):
            problems.append(f"{where}: expected a mapping with a 'log' key, got {type(item).__name__}")
            continue
        problems += [f"{where}: unknown key {k!r} (known: {', '.join(ENTRY_KEYS)})" for k in item if k not in ENTRY_KEYS]
        bad = [k for k in ENTRY_KEYS if k in item and not isinstance(item[k], str)]
        problems += [f"{where}.{k}: expected a string, got {type(item[k]).__name__}" for k in bad]
        if "log" not in item:
            problems.append(f"{where}: no 'log' (the log file to process)")
        if bad or "log" not in item:
            continue
        name = item.get("name") or Path(item["log"]).stem
        file = {k: (base / item[k]).resolve() if item.get(k) else None for k in ("log", "gt", "calibration")}
        entries.append(Entry(name=name, log=file["log"], gt=file["gt"], venue=_name_or_file(base, item.get("venue")),
                             calibration=file["calibration"], config=_name_or_file(base, item.get("config")),
                             where=f"logs[{i}] ({name})"))
    return entries, problems


def _name_or_file(base: Path, value: str | None) -> str | None:
    """A config or venue value: a file relative to the manifest when there is one, else as given
    (a shipped name, checked later)."""
    if not value:
        return None
    p = base / value
    return str(p.resolve()) if p.is_file() else value


def _duplicates(path: Path, entries: list[Entry]) -> list[str]:
    seen: dict[str, Entry] = {}
    problems = []
    for e in entries:
        first = seen.setdefault(e.name, e)
        if first is not e:
            problems.append(f"{display_path(path)}: {first.where} and {e.where}: two logs write the same output "
                            f"folder {e.name!r}; give them names")
    return problems


def _check(path: Path, e: Entry, check_logs: bool, cache: dict) -> list[str]:
    where = f"{display_path(path)}: {e.where}"
    problems = []
    if not _NAME.fullmatch(e.name):
        problems.append(f"{where}: the name must be a plain folder name (letters, digits, _ . + = -; not starting with . or -)")
    files = (("gt", e.gt),) + ((("log", e.log), ("calibration", e.calibration)) if check_logs else ())
    problems += [f"{where}: {k}: {display_path(f)}: no such file" for k, f in files if f is not None and not f.is_file()]
    if check_logs:
        problems += _loads(where, e, cache)
    return problems


def _loads(where: str, e: Entry, cache: dict) -> list[str]:
    """The entry's config and venue, loaded as the run will load them: their errors, now (each
    distinct value once)."""
    from sportcap.pipeline import PipelineConfig
    from sportcap.venue import load_venue

    problems = []
    for key, value, load in (("config", e.config, PipelineConfig.load), ("venue", e.venue, load_venue)):
        if value is not None and (key, value) not in cache:
            try:
                load(value)
                cache[key, value] = None
            except ValueError as err:  # ConfigError, and the pipeline config's own checks
                cache[key, value] = str(err)
        if value is not None and cache[key, value]:
            problems.append(f"{where}: {key}: {cache[key, value]}")
    return problems


def resolve_default(kind: str, value: str | None) -> str | None:
    """A batch-wide --config or --venue: an existing file as an absolute path, else a shipped name
    (ConfigError when it is neither)."""
    if value is None:
        return None
    p = Path(value)
    if p.is_file():
        return str(p.resolve())
    find_config(kind, value)
    return value
