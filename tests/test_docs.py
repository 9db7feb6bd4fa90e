"""Documentation that runs: the Python blocks, command lines and scenario files of the pages.

* Every ```` ```python ```` block of ``README.md`` and ``docs/**/*.md`` is executed here (a
  page's blocks in order, in one namespace, in a temporary directory, like a notebook), or by
  the notebook that is the page (``docs/extending.md``: ``notebooks/build_your_own_policy.ipynb``,
  executed by ``tests/test_notebooks.py``, its cells the page's blocks by
  ``tests/test_extending.py``), or is marked illustrative: an HTML comment
  ``<!-- illustrative: why -->`` on the line right before its fence (invisible on the rendered
  page). An illustrative block must still be Python and its imports must import: a renamed
  function breaks the page's test.
* Every ``jaxmtt`` command line of a shell block is accepted by the command-line parser (an
  option renamed or removed breaks it); nothing is run.
* Every scenario file under ``docs/`` passes ``jaxmtt scenario check --strict`` (in this
  process: no JAX is imported by the check).
* Every table of ``docs/results.md`` and ``README.md`` copied from a committed report is marked
  ``<!-- numbers: results/<file>.md -->`` on a line before it, and its numbers are the report's:
  a row is the report's row verbatim, or its first cell names a policy whose report row holds,
  cell for cell, the same leading numbers (a page may drop an interval or a column, not change a
  figure).
"""

from __future__ import annotations

import ast
import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from jaxmtt.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]

#: Pages whose Python blocks run elsewhere, and where.
RUN_ELSEWHERE = {"docs/extending.md": "notebooks/build_your_own_policy.ipynb"}

#: At most this many blocks may be illustrative (each with its reason in the page).
MAX_ILLUSTRATIVE = 5

_MARK = re.compile(r"^<!--\s*illustrative:\s*(?P<why>\S.*?)\s*-->$")
_FENCE = re.compile(r"^(?P<indent>\s*)```(?P<info>[^`]*)$")


@dataclass(frozen=True)
class Block:
    """One fenced block of a page."""

    page: str
    line: int  # of the opening fence, from 1
    lang: str
    source: str
    illustrative: str | None  # the reason, or None


def _pages() -> list[str]:
    docs = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").rglob("*.md"))
    return ["README.md", *docs]


def _blocks(page: str) -> list[Block]:
    lines = (ROOT / page).read_text().splitlines()
    out, i = [], 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if m is None:
            i += 1
            continue
        assert not m["indent"], f"{page}:{i + 1}: an indented fence (write it at column 0)"
        start, lang = i, (m["info"].split() or [""])[0]
        i += 1
        while i < len(lines) and lines[i] != "```":
            i += 1
        assert i < len(lines), f"{page}:{start + 1}: the fence is never closed"
        prev = lines[start - 1] if start else ""
        mark = _MARK.match(prev)
        malformed = prev.startswith("<!--") and "illustrative" in prev and not mark
        assert not malformed, f"{page}:{start}: write the mark <!-- illustrative: why -->"
        source = "\n".join(lines[start + 1 : i]) + "\n"
        out.append(Block(page, start + 1, lang, source, mark["why"] if mark else None))
        i += 1
    return out


def _python(page: str) -> list[Block]:
    return [b for b in _blocks(page) if b.lang == "python"]


def _run_pages() -> list[str]:
    return [
        p
        for p in _pages()
        if p not in RUN_ELSEWHERE and any(b.illustrative is None for b in _python(p))
    ]


def _illustrative() -> list[Block]:
    return [b for p in _pages() for b in _python(p) if b.illustrative]


def test_every_python_block_is_run_or_marked_illustrative():
    pages = _pages()
    assert "docs/extending.md" in pages and "README.md" in pages
    marked = _illustrative()
    assert len(marked) <= MAX_ILLUSTRATIVE, [f"{b.page}:{b.line}" for b in marked]
    for page in pages:
        for b in _blocks(page):
            # a mark belongs to a Python block (a stale mark on another block is an error)
            assert b.illustrative is None or b.lang == "python", f"{b.page}:{b.line}"
    for page, notebook in RUN_ELSEWHERE.items():
        assert _python(page) and (ROOT / notebook).is_file()
        assert not any(b.illustrative for b in _python(page)), page  # all of it runs there
    # every other page with an unmarked Python block is run by the next test
    assert {"README.md", "docs/truth.md", "docs/de.md"} <= set(_run_pages()), _run_pages()


#: What a page's blocks say they compute, checked in the namespace they leave.
_CHECKS = {
    "README.md": lambda ns: (
        ns["res"].ospa_fleet.shape == (ns["sc"].sim.epochs,)
        and bool(np.all(np.isfinite(np.asarray(ns["res"].ospa_fleet))))
    ),
    "docs/truth.md": lambda ns: ns["truths"].pos.shape == (50, 201, 4, 2),
    "docs/de.md": lambda ns: (
        ns["action"].shape == (3, 2) and bool(np.isfinite(float(ns["state"].best_f)))
    ),
}


@pytest.mark.jitted
@pytest.mark.parametrize("page", _run_pages())
def test_the_python_blocks_of_the_page_run(page, tmp_path, monkeypatch, capsys):
    """The page's blocks run as written, in order, in one namespace (like a notebook)."""
    monkeypatch.chdir(tmp_path)  # a block that writes files writes them here
    ns: dict = {"__name__": "__docs__"}
    for b in _python(page):
        if b.illustrative is None:
            exec(compile(b.source, f"{page}:{b.line}", "exec"), ns)  # noqa: S102
    capsys.readouterr()
    check = _CHECKS.get(page)
    assert check is None or check(ns), page


@pytest.mark.parametrize(
    "block", _illustrative(), ids=lambda b: f"{b.page}:{b.line}" if isinstance(b, Block) else b
)
def test_an_illustrative_block_parses_and_its_imports_import(block):
    """Not run (its reason is in the page), but Python, and every name it imports exists."""
    tree = ast.parse(block.source, f"{block.page}:{block.line}")
    imports = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
    assert imports, f"{block.page}:{block.line}: nothing to check"
    exec(compile(ast.Module(imports, []), f"{block.page}:{block.line}", "exec"), {})  # noqa: S102


def _command_lines() -> list[tuple[str, list[str]]]:
    """``(where, argv)`` of every ``jaxmtt`` command in the pages' shell blocks."""
    out = []
    for page in _pages():
        for b in _blocks(page):
            if b.lang not in ("", "bash", "sh", "console"):
                continue
            text = b.source.replace("\\\n", " ")
            for k, line in enumerate(text.splitlines()):
                line = line.removeprefix("$ ").strip()
                for part in re.split(r"&&|\|", line):
                    try:
                        words = shlex.split(part, comments=True)
                    except ValueError:
                        continue
                    if words[:3] == ["python", "-m", "jaxmtt"]:
                        words = words[2:]
                    if words[:1] == ["jaxmtt"] and len(words) > 1:
                        out.append((f"{page}:{b.line}+{k + 1}", words[1:]))
    return out


def test_every_command_line_of_the_pages_parses(capsys):
    lines = _command_lines()
    where = {w.split(":")[0] for w, _ in lines}
    assert {"README.md", "docs/experiments.md", "docs/results.md", "docs/scenario.md"} <= where
    parser = build_parser()
    refused = []
    for w, argv in lines:
        try:
            parser.parse_args(argv)
        except SystemExit:
            refused.append(f"{w}: jaxmtt {shlex.join(argv)}: {capsys.readouterr().err}")
    assert not refused, "\n".join(refused)


_SCENARIO_FILES = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").rglob("*.toml"))


def test_the_docs_have_scenario_files():
    assert len(_SCENARIO_FILES) >= 6, _SCENARIO_FILES


@pytest.mark.parametrize("path", _SCENARIO_FILES)
def test_a_scenario_file_of_the_docs_passes_the_strict_check(path, capsys):
    """``jaxmtt scenario check --strict``: valid, and no warning (a warning is an error)."""
    assert main(["scenario", "check", str(ROOT / path), "--strict"]) == 0, capsys.readouterr().err
    out, err = capsys.readouterr()
    assert "valid" in out and not err, err


_NUMBERS = re.compile(r"<!--\s*numbers:\s*(?P<src>\S+)\s*-->")
_NUM = re.compile(r"-?\d+(?:\.\d+)?")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _table_rows(lines: list[str], start: int) -> list[list[str]]:
    """The body rows of the first Markdown table at or after line ``start``."""
    i = start
    while i < len(lines) and not lines[i].startswith("|"):
        i += 1
    rows = []
    for line in lines[i + 2 :]:  # header and separator
        if not line.startswith("|"):
            break
        rows.append(_cells(line))
    return rows


def _marked_tables() -> list[tuple[str, Path, list[list[str]]]]:
    out = []
    for page in ("README.md", "docs/results.md"):
        lines = (ROOT / page).read_text().splitlines()
        for k, line in enumerate(lines):
            m = _NUMBERS.search(line)
            if m:
                src = (ROOT / page).parent / m.group("src")
                out.append((f"{page}:{k + 1}", src, _table_rows(lines, k + 1)))
    return out


def _nums(cell: str) -> list[float]:
    return [float(x) for x in _NUM.findall(cell.replace("\u2212", "-").replace("**", ""))]


def _policy(cell: str) -> str:
    return re.split(r"[\s(]", cell.replace("**", "").replace("`", "").strip())[0]


def test_results_tables_quote_their_committed_reports():
    tables = _marked_tables()
    assert len(tables) >= 4, [w for w, _, _ in tables]
    problems = []
    for where, src, rows in tables:
        assert src.is_file(), f"{where}: {src} does not exist"
        report = [_cells(x) for x in src.read_text().splitlines() if x.startswith("|")]
        verbatim = {tuple(r) for r in report}
        by_policy: dict[str, list[list[str]]] = {}
        for r in report:
            by_policy.setdefault(_policy(r[0]), []).append(r)
        assert rows, f"{where}: no table after the marker"
        for row in rows:
            if tuple(row) in verbatim:
                continue
            candidates = by_policy.get(_policy(row[0]), [])
            want = [_nums(c) for c in row[1:] if _nums(c)]

            def holds(rep, want=want):
                have = [_nums(c) for c in rep[1:] if _nums(c)]
                it = iter(have)  # the page's cells in the report's order, some dropped
                return all(any(h[: len(w)] == w for h in it) for w in want)

            if not any(holds(rep) for rep in candidates):
                problems.append(f"{where}: row {row!r} is not in {src.name}")
    assert not problems, "\n".join(problems)
