"""The documentation site's generated pages (docs/hooks.py), without mkdocs: the markers are in the pages, the
problem-file reference has a row for every field of the field table, and the CLI reference a section for every
subcommand with every flag that ``qftopt NAME --help`` shows."""

from __future__ import annotations

import importlib.util
import re

import pytest
from conftest import ROOT

from qftopt import cli
from qftopt.problem import fields as fl

DOCS = ROOT / "docs"


def _hooks():
    spec = importlib.util.spec_from_file_location("docs_hooks", DOCS / "hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


hooks = _hooks()
PAGES = {"<!-- generated: problem-fields -->": DOCS / "reference" / "problem-file.md",
         "<!-- generated: cli -->": DOCS / "reference" / "cli.md"}


@pytest.mark.parametrize("marker", sorted(PAGES))
def test_each_generated_page_holds_its_marker_and_the_hook_fills_it(marker):
    text = PAGES[marker].read_text(encoding="utf-8")
    assert text.count(marker) == 1
    assert marker in hooks.GENERATORS
    out = hooks.on_page_markdown(text)
    assert marker not in out and len(out) > len(text) + 1000


def test_mkdocs_runs_the_hook_and_every_nav_page_exists():
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    assert re.search(r"^hooks:\n\s+- docs/hooks\.py$", config, re.MULTILINE)
    assert re.search(r"^docs_dir: docs$", config, re.MULTILINE)
    pages = re.findall(r":\s+(\S+\.md)\s*$", config, re.MULTILINE)
    assert len(pages) >= 14
    assert [p for p in pages if not (DOCS / p).is_file()] == []


def _sections(markdown: str) -> dict[str, list[list[str]]]:
    """The table rows (lists of cells, the header and rule left out) under each ``##`` or ``###`` heading."""
    out: dict[str, list[list[str]]] = {}
    title = None
    for line in markdown.splitlines():
        if line.startswith(("## ", "### ")):
            title = line.split(" ", 1)[1].strip()
            out[title] = []
        elif title is not None and line.startswith("| ") and not line.startswith(("| key |", "| --- |")):
            cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            out[title].append(cells)
    return out


def test_every_field_has_its_row_in_its_table():
    page = hooks.problem_fields()
    sections = _sections(page)
    assert not page.startswith("# ")  # the page has its own title
    assert sum(len(rows) for rows in sections.values()) == len(fl.FIELDS)
    for f in fl.FIELDS:
        rows = {r[0]: r for r in sections[fl.TITLES[f.table]]}
        assert f"`{f.key}`" in rows, f.path
        _, kind, default, unit, _, what = rows[f"`{f.key}`"]
        assert (kind, unit) == (f.type, f.unit), f.path
        assert what.startswith(f.description), f.path
        if f.default is fl.REQUIRED:
            assert default.startswith("required"), f.path
        elif isinstance(f.default, fl.Derived):
            assert default == f.default.text, f.path
        elif isinstance(f.default, (int, float)) and not isinstance(f.default, bool):
            assert float(default) == f.default, f.path


def test_the_field_reference_shows_the_defaults_the_issue_names():
    # written out here from the problem-file format (not read from the table): the search box, the damping box,
    # the parameter grid and the check grid's size
    sections = _sections(hooks.problem_fields())
    rows = {r[0]: r for r in sections["[controller]"]}
    assert rows["`box`"][2] == "[0.01, 10000]" and rows["`damping`"][2] == "[0.2, 1]"
    assert {r[0]: r for r in sections["[grid]"]}["`parameter_points`"][2] == "3"
    assert "4000 log-spaced frequencies" in {r[0]: r for r in sections["[grid]"]}["`check`"][2]


def _flags_of_help(text: str) -> set[str]:
    """The flags of ``--help`` output: the option lines ("  -o OUTPUT, --output OUTPUT  help..."), not the help."""
    options = text.split("options:", 1)[1]
    heads = [m.group(1).split("  ")[0] for m in re.finditer(r"^  (-\S.*)$", options, re.MULTILINE)]
    return {f for h in heads for f in re.findall(r"(?<![\w-])(--?[a-z][a-z-]*)", h)} - {"-h", "--help"}


def test_every_subcommand_and_flag_is_in_the_cli_reference(capsys):
    page = hooks.cli_reference()
    headings = re.findall(r"^### qftopt (\S+)$", page, re.MULTILINE)
    assert headings == list(cli.COMMANDS)
    chunks = dict(zip(headings, re.split(r"^### qftopt \S+$", page, flags=re.MULTILINE)[1:]))
    for name in cli.COMMANDS:
        with pytest.raises(SystemExit) as exc:
            cli.main([name, "--help"])
        assert exc.value.code == 0
        flags = _flags_of_help(capsys.readouterr().out)
        assert flags, name
        text = chunks[name]
        assert f"\nqftopt {name} " in text, name  # the usage line
        cells = set(re.findall(r"^\| `([^`]+)` \|", text, re.MULTILINE))
        shown = {f for c in cells for f in re.findall(r"(?<![\w-])(--?[a-z][a-z-]*)", c)}
        assert flags <= shown, (name, flags - shown)
