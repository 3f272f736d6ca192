"""Griffe extension for the API pages: qftopt's numpy docstrings as mkdocstrings reads them.

qftopt's docstrings give a parameter as ``name : what it is`` on one line (its type is the signature's
annotation) and cross-reference with Sphinx roles (``:class:`Design```). The numpy parser would read the text
after the colon as a type, and mkdocstrings shows a role as plain text. :func:`rewrite` turns the docstring into
the form the parser reads, before it is parsed: ``name : text`` becomes ``name`` with ``text`` as its
description, and a role becomes a code span.
"""

from __future__ import annotations

import re

from griffe import Extension

ROLE = re.compile(r":(?:class|meth|func|mod|data|attr|obj|exc):`~?([^`]+)`")
ENTRY = re.compile(r"^(\s*)(\*{0,2}[A-Za-z_][\w, ]*?) : (.+)$")
SECTIONS = frozenset({"Parameters", "Other Parameters", "Attributes", "Keyword Arguments"})
MAX_TYPE_WORDS = 4  # "str or Path", "float | None": a longer text after the colon is a description


def _is_type(text: str) -> bool:
    return len(text.split()) <= MAX_TYPE_WORDS and not text.rstrip().endswith((".", ")")) and ";" not in text


def rewrite(text: str) -> str:
    """The docstring ``text`` with one-line ``name : description`` entries split and Sphinx roles as code."""
    lines = text.splitlines()
    out: list[str] = []
    section = None
    for i, line in enumerate(lines):
        underline = lines[i + 1].strip() if i + 1 < len(lines) else ""
        if line.strip() and underline and set(underline) == {"-"}:
            section = line.strip()
        m = ENTRY.match(line)
        if section in SECTIONS and m and not _is_type(m.group(3)):
            indent, name, what = m.groups()
            out += [f"{indent}{name}", f"{indent}    {what}"]
        else:
            out.append(line)
    return ROLE.sub(r"`\1`", "\n".join(out))


class InlineParameters(Extension):
    """Rewrite every docstring of the loaded package with :func:`rewrite`."""

    def on_instance(self, *, node, obj, agent, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = rewrite(obj.docstring.value)
