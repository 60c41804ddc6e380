"""Docstrings written as plain text, read as reStructuredText.

The package's docstrings write magnitudes the way the paper does, ``|z|``,
``|τ_i|/τ_max,i``; reStructuredText reads ``|z|`` as a substitution
reference.  This hook escapes every ``|`` outside inline literals and
literal blocks before autodoc parses a docstring, so the source stays
readable as text and the site shows the same characters.  (The docstrings
have no grid tables or line blocks, whose bars this would break.)
"""

from __future__ import annotations

import re

_INLINE_LITERAL = re.compile(r"(``.+?``)")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def escape_bars(lines: list[str]) -> list[str]:
    """``lines`` with each ``|`` outside ``literals`` and ``::`` blocks escaped."""
    out = []
    literal_indent = None          # the indent of the paragraph that opened a literal block
    opened = False                 # the previous text line ended with '::'
    for line in lines:
        if literal_indent is not None:
            if line.strip() and _indent(line) <= literal_indent:
                literal_indent = None
            else:
                out.append(line)
                continue
        if opened and line.strip():
            opened = False
        if line.rstrip().endswith("::"):
            literal_indent, opened = _indent(line), True
        parts = _INLINE_LITERAL.split(line)
        out.append("".join(part if part.startswith("``") else part.replace("|", r"\|") for part in parts))
    return out


def _process(app, what, name, obj, options, lines):
    lines[:] = escape_bars(lines)


def setup(app):
    app.connect("autodoc-process-docstring", _process)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
