"""MkDocs hook: the generated parts of the documentation, rendered from the code at build time.

A page holds a marker such as ``<!-- generated: problem-fields -->`` on a line of its own; :func:`on_page_markdown`
replaces it with the text of its generator (:data:`GENERATORS`). The problem-file reference comes from the field
table that the parser validates with (:func:`qftopt.problem.fields.reference_markdown`), the CLI reference from the
argparse parser the command runs (:func:`qftopt.cli.build_parser`), so neither can drift from the code.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

WIDTH = 100  # columns of the usage lines, fixed so that the page does not depend on the terminal of the build


def problem_fields() -> str:
    """The problem-file reference: one table per TOML table, from :data:`qftopt.problem.fields.FIELDS`.

    The page has its own title, so the generated title line is dropped, and the tables' ``##`` headings go one
    level down, under the page's "Every field".
    """
    from qftopt.problem.fields import reference_markdown

    lines = reference_markdown().splitlines()
    if lines and lines[0].startswith("# "):
        lines = lines[1:]
    return "\n".join("#" + line if line.startswith("## ") else line for line in lines).strip() + "\n"


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _sentence(text: str) -> str:
    """``text`` on one line, capitalised, with a full stop."""
    text = " ".join(text.split())
    if not text:
        return ""
    first = text.split()[0]
    if first.isalpha() and first.islower():  # not a literal such as gain_at:W or specs[i]
        text = text[0].upper() + text[1:]
    return text if text.endswith(".") else text + "."


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction | None:
    return next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)


def _option_rows(parser: argparse.ArgumentParser) -> list[str]:
    """One table row per argument: the flags with their metavar, and the help with its default expanded."""
    formatter = argparse.HelpFormatter(parser.prog, width=WIDTH)
    rows = []
    for action in parser._actions:
        if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
            continue
        if action.option_strings:
            name = ", ".join(action.option_strings)
            if action.nargs != 0:  # a flag that takes a value: its metavar, not the {a,b,...} of its choices
                metavar = action.metavar or action.dest.upper()
                name += " " + (metavar if action.nargs is None else formatter._format_args(action, metavar))
        else:
            name = action.metavar or action.dest
        text = _sentence(formatter._expand_help(action)) if action.help else ""
        if action.choices:
            text += " One of: " + ", ".join(f"`{c}`" for c in action.choices) + "."
        rows.append(f"| `{name}` | {_cell(text)} |")
    return rows


def _usage(parser: argparse.ArgumentParser) -> str:
    """The usage lines without the ``usage: `` prefix, the continuation lines moved left to match."""
    cut = len("usage: ")
    first, *rest = parser.format_usage().strip().splitlines()
    return "\n".join([first[cut:], *(line[cut:] if line[:cut].isspace() else line for line in rest)])


def cli_reference() -> str:
    """Every subcommand of ``qftopt``: its one-line help, its usage and a table of its arguments."""
    from qftopt.cli import build_parser

    sub = _subparsers(build_parser())
    if sub is None:
        return ""
    helps = {a.dest: a.help or "" for a in sub._choices_actions}
    out = []
    for name, parser in sub.choices.items():
        parser.formatter_class = lambda prog: argparse.HelpFormatter(prog, width=WIDTH)
        out += [f"### qftopt {name}", "", _sentence(helps.get(name, "")), "", "```text", _usage(parser), "```", "",
                "| argument | meaning |", "| --- | --- |", *_option_rows(parser), ""]
    return "\n".join(out)


GENERATORS: dict[str, Callable[[], str]] = {
    "<!-- generated: problem-fields -->": problem_fields,
    "<!-- generated: cli -->": cli_reference,
}


def on_page_markdown(markdown: str, page=None, config=None, files=None) -> str:
    """Replace every marker of :data:`GENERATORS` in a page's markdown with its generated text."""
    for marker, make in GENERATORS.items():
        if marker in markdown:
            markdown = markdown.replace(marker, make())
    return markdown
