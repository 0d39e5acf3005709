"""The documentation is a front door: it points only inside the repository (but for the credited
libraries and data), names files, commands and options that exist, speaks of the product and not
its making, and the README stays short."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = [README, *sorted((ROOT / "docs").glob("*.md"))]
CONFIGS = sorted((ROOT / "sportcap" / "configs").glob("*/*.yaml"))
CODE = [
    *sorted((ROOT / "sportcap").rglob("*.py")),
    *sorted((ROOT / "tools").glob("*.py")),
    ROOT / ".ci" / "run",
]
README_MAX_BYTES = 10 * 1024
LINK = re.compile(r"\]\(([^)\s]+)\)")  # markdown links and images: [text](target)
# A development diary's phrases: numbered sessions and rounds, numbers as they were, machine
# anecdotes. ("an earlier run" of a command, which batch and the lock speak of, is the product.)
DIARY = re.compile(
    r"\bsessions? [0-9]+\b(?! ?(frames|s\b|seconds|players))|\bsession [0-9]+'s"
    r"|\b(since|until|before) session\b|/tmp script|\bno session was lent"
    r"|\bearlier (round|session|checkpoint|number|version|default|model)s?\b"
    r"|\b(slow|fast) phase\b|\b(loaded|slow|fast) machine\b|\bload average\b"
    r"|\bthis project's machines?\b|\bthe default (before|until)\b"
    r"|\bwe (tried|found|chose|measured|ran|saw|had|used|trained|tuned|picked)\b",
    re.IGNORECASE,
)
# Paths of the repository named in the docs (placeholders like <name>, globs and outputs left out).
REPO_PATH = re.compile(r"(?<![\w./-])((?:sportcap|tools|tests|docs|configs|\.ci)/[\w./-]*[\w/])")
CODE_SPAN = re.compile(r"```[a-z]*\n(.*?)```|^ {4}([^\n]+)$|`([^`\n]+)`", re.DOTALL | re.MULTILINE)
COMMAND = re.compile(r"(?:^|[;&(]\s*)sportcap ([a-z][^;&#\n]*)", re.MULTILINE)
TOOL_COMMAND = re.compile(r"python (tools/\w+\.py)([^`\n|;]*)")


def links(text: str) -> list[str]:
    """The relative targets of a markdown text's links, anchors and queries cut off."""
    out = []
    for target in LINK.findall(text):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL (https:, mailto:) or an anchor in the same file
        out.append(target.split("#")[0].split("?")[0])
    return out


def urls(text: str) -> list[str]:
    return re.findall(r"https?://[^\s)>\]`]+", text)


def test_links_finds_relative_targets_only():
    text = "[a](docs/x.md#part) ![b](img.png) [c](https://example.org/y.md) [d](#top) [e](../z.md)"
    assert links(text) == ["docs/x.md", "img.png", "../z.md"]
    assert urls(text) == ["https://example.org/y.md"]


def test_diary_pattern_tells_history_from_product():
    for line in (
        "session 20's machine took 121 s",
        "(since session 24)",
        "the earlier round's numbers",
        "in a slow phase of the machine",
        "no session was lent one",
        "we tried a larger window",
        "the default before stride 8",
    ):
        assert DIARY.search(line), line
    for line in (
        "skips what an earlier run finished",
        "a 30 s session, 22 players",
        "the session 2 s long",
        "a track born after another ended",
        "earlier or later than the truth's",
    ):
        assert not DIARY.search(line), line


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_link_resolves_inside_the_repository(doc: Path):
    for target in links(doc.read_text()):
        path = (doc.parent / target).resolve()
        assert path.is_relative_to(ROOT), f"{doc.name}: {target} points outside the repository"
        assert path.exists(), f"{doc.name}: {target} does not exist"


def test_readme_is_short_and_links_out_only_in_its_acknowledgements():
    text = README.read_text()
    assert len(text.encode()) <= README_MAX_BYTES, (
        f"README.md is {len(text.encode())} bytes (at most {README_MAX_BYTES})"
    )
    head, _, credits = text.partition("## Acknowledgements")
    assert credits, "README.md has no Acknowledgements section"
    assert not urls(head), (
        f"README.md links outside the repository before its acknowledgements: {urls(head)}"
    )
    assert all(k in credits for k in ("mocap.cs.cmu.edu", "anny", "Sparkle")), (
        "README.md: CMU, anny and Sparkle uncredited"
    )


def test_readme_gives_the_test_command_ci_runs():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    command = ci[ci.index("# The README's test command:") + 1]
    assert f"\n    {command}\n" in README.read_text(), (
        f"README.md does not give .ci/run's {command!r}"
    )


@pytest.mark.parametrize("doc", DOCS[1:], ids=lambda p: p.name)
def test_docs_link_nowhere_outside(doc: Path):
    assert not urls(doc.read_text()), (
        f"{doc.name} links outside the repository: {urls(doc.read_text())}"
    )


@pytest.mark.parametrize("path", [*DOCS, *CONFIGS, *CODE], ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_configs_and_code_keep_no_diary(path: Path):
    hits = [
        f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if DIARY.search(line)
    ]
    assert not hits, "\n".join(hits)


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_named_files_exist(doc: Path):
    missing = []
    for path in REPO_PATH.findall(doc.read_text()):
        if not (ROOT / path).exists() and not (ROOT / path.rstrip("/.")).exists():
            missing.append(path)
    assert not missing, f"{doc.name} names files that do not exist: {sorted(set(missing))}"


def _options(parser: argparse.ArgumentParser, words: list[str]) -> tuple[str, set[str]]:
    """The sub-command `words` lead to in `parser`, and every option it takes."""
    name = "sportcap"
    for w in words:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or w not in subs[0].choices:
            break
        parser, name = subs[0].choices[w], f"{name} {w}"
    return name, {o for a in parser._actions for o in a.option_strings}


def _parsers() -> dict[str, argparse.ArgumentParser]:
    from sportcap.cli import build_parser
    from sportcap.evaluate.cli import build_parser as eval_parser
    from sportcap.evaluate.pose import build_parser as pose_parser

    return {"": build_parser(), "eval": eval_parser(), "eval-pose": pose_parser()}


def wrong_commands(text: str) -> list[str]:
    """What the `sportcap ...` command lines of a markdown text's code name that does not exist: a
    command, or an option the command does not take; and a `python tools/X.py --option` that the
    script does not define."""
    parsers = _parsers()
    wrong = []
    code = "\n".join("".join(m) for m in CODE_SPAN.findall(text))
    for line in COMMAND.findall(code):
        words = line.split()
        own = parsers.get(words[0])  # eval and eval-pose parse their own arguments
        name, options = (
            (f"sportcap {words[0]}", _options(own, [])[1]) if own else _options(parsers[""], words)
        )
        if name == "sportcap":
            wrong.append(f"sportcap {words[0]}: no such command")
            continue
        for w in words:
            flag = re.sub(r"[\[\]|(),]", "", w).split("=")[0]
            if re.fullmatch(r"--[a-z][\w-]*", flag) and flag not in options | {"--help"}:
                wrong.append(f"{name} {flag}")
    for tool, rest in TOOL_COMMAND.findall(code):
        source = (ROOT / tool).read_text() if (ROOT / tool).is_file() else ""
        wrong += [f"{tool}: no such script"] if not source else []
        for f in re.findall(r"(?<![\w-])--[a-z][\w-]*", rest):
            key = f[2:].replace("-", "_")  # an option by name, or built from a key
            if source and f'"{f}"' not in source and not re.search(rf"\b{key}\b", source):
                wrong.append(f"{tool} {f}")
    return sorted(set(wrong))


def test_wrong_commands_finds_what_does_not_exist():
    text = """sportcap turns logs into tracks (prose, not a command).

    sportcap process S/session.mcap --out R --offline --config fit
    sportcap eval --gt S/gt.npz --pred R/tracks.csv --hota-scale 2

```bash
sportcap bench tracking --scenarios open corner; sportcap process LOG --out R --fast
```
`sportcap frobnicate --out X`, `sportcap eval-pose --gt G --pred R --gate 1`,
`python tools/fuzz_logs.py --subprocess --nope`
"""
    assert wrong_commands(text) == [
        "sportcap frobnicate: no such command",
        "sportcap process --fast",
        "tools/fuzz_logs.py --nope",
    ]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_commands_named_take_the_options_given(doc: Path):
    wrong = wrong_commands(doc.read_text())
    assert not wrong, f"{doc.name}: " + "; ".join(wrong)


DOTTED = re.compile(r"`(sportcap(?:\.[A-Za-z_]\w*)+)")
# The names of sportcap's MCAP metadata records and JSON schema, not Python.
NOT_PYTHON = {"sportcap.sensors", "sportcap.session", "sportcap.PlayerMotion"}


def unresolved_names(text: str) -> list[str]:
    """The `sportcap.a.b.name` references of a markdown text that name no module, or a name its
    module does not define or import (read from the source, nothing imported)."""
    bad = []
    for ref in sorted(set(DOTTED.findall(text)) - NOT_PYTHON):
        parts = ref.split(".")
        for n in range(len(parts), 0, -1):  # the longest prefix that is a module or package
            base = ROOT.joinpath(*parts[:n])
            source = next(
                (p for p in (base.with_suffix(".py"), base / "__init__.py") if p.is_file()), None
            )
            if source is not None:
                break
        rest = parts[n:]
        name = re.escape(rest[0]) if rest else ""
        # defined, assigned, imported, or listed (in __all__ or an import's parentheses)
        defined = (
            rf"^\s*(def|class) {name}\b|^\s*{name}\s*[:=]|\bimport\b[^\n]*\b{name}\b"
            rf"|^\s+{name},?$|[\"']{name}[\"']"
        )
        if source is None or (rest and not re.search(defined, source.read_text(), re.MULTILINE)):
            bad.append(ref)
    return bad


def test_unresolved_names_reads_the_sources():
    assert (
        unresolved_names("`sportcap.records.FrameResult`, `sportcap.atomic.ResultSet.commit`") == []
    )
    assert unresolved_names("`sportcap.records.NoSuchRecord` and `sportcap.nowhere.thing`") == [
        "sportcap.nowhere.thing",
        "sportcap.records.NoSuchRecord",
    ]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_named_modules_and_functions_exist(doc: Path):
    bad = unresolved_names(doc.read_text())
    assert not bad, f"{doc.name} names what the code does not define: {bad}"
