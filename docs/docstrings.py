"""Docstrings as the site shows them (an ``autodoc-process-docstring`` hook of ``docs/conf.py``).

The project's docstrings are plain prose with ````code```` (CONTRIBUTING.md), not
reStructuredText: ``|e_lat|`` is an absolute value, not a substitution; the env docstrings follow
Gymnasium's layout with Markdown headings (``## Action Space``) and pipe tables. This hook turns
those few constructs into their reStructuredText equivalents, line by line, so that the source
stays plain and the build stays free of warnings; Google-style sections (``Attributes:``,
``Args:``, inherited from Gymnasium) are left to ``sphinx.ext.napoleon``.
"""

from __future__ import annotations

import importlib
import re
from typing import Any

_ROLE = re.compile(r"(:[a-z:]+:`[^`]+`|`[^`]+`_?)")
_TABLE_ROW = re.compile(r"^\s*\|.*\|\s*$")
_TABLE_RULE = re.compile(r"^\s*\|[\s:|-]+\|\s*$")
_HEADING = re.compile(r"^(\s*)#{2,6}\s+(.+?)\s*$")
_FIELD = re.compile(r"^\s*:[a-zA-Z_][^:]*:")


def _escape_prose(text: str) -> str:
    """``|`` outside roles escaped: an absolute value, not a substitution."""
    parts = _ROLE.split(text)
    return "".join(p if i % 2 else p.replace("|", r"\|") for i, p in enumerate(parts))


def _fix_line(line: str, inside: bool) -> tuple[str, bool]:
    """One line of a paragraph: bars escaped outside inline literals, a literal's trailing space
    (``x <= ``, not a literal in reStructuredText) dropped. ``inside``: the line starts inside a
    literal that an earlier line opened; returns the state at its end."""
    parts = line.split("``")
    out = []
    for i, part in enumerate(parts):
        literal = (i % 2 == 1) != inside
        if literal:
            closes = i + 1 < len(parts)
            out.append(part.rstrip() if closes and part.strip() else part)
        else:
            out.append(_escape_prose(part))
    return "``".join(out), inside != (len(parts) % 2 == 0)


def _escape_bars(line: str) -> str:
    return _fix_line(line, False)[0]


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _table(rows: list[str], indent: str) -> list[str]:
    """A Markdown pipe table as a ``list-table`` (first row the header)."""
    body = [r for r in rows if not _TABLE_RULE.match(r)]
    width = max(len(_cells(r)) for r in body)
    out = [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
    for row in body:
        cells = _cells(row) + [""] * (width - len(_cells(row)))
        out.append(f"{indent}   * - {_escape_bars(cells[0]) or '..'}")
        out += [f"{indent}     - {_escape_bars(c) or '..'}" for c in cells[1:]]
    return out + [""]


def plain_to_rst(lines: list[str]) -> list[str]:
    """The docstring's lines with Markdown tables and headings, bare ``|`` and open literals,
    and field lists without their closing blank line turned into reStructuredText."""
    out: list[str] = []
    i = 0
    in_literal_block = False
    literal_indent = 0
    inside = False  # within an inline literal opened on an earlier line of the paragraph
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if not stripped:
            inside = False
        indent = len(line) - len(line.lstrip())
        if in_literal_block and stripped and indent <= literal_indent:
            in_literal_block = False
        if in_literal_block:
            out.append(line)
            i += 1
            continue
        if _TABLE_ROW.match(line) and i + 1 < len(lines) and _TABLE_RULE.match(lines[i + 1]):
            rows = []
            while i < len(lines) and _TABLE_ROW.match(lines[i]):
                rows.append(lines[i])
                i += 1
            if out and out[-1].strip():
                out.append("")
            out += _table(rows, line[:indent])
            continue
        heading = _HEADING.match(line)
        if heading:
            if out and out[-1].strip():
                out.append("")
            out += [f"{heading.group(1)}.. rubric:: {heading.group(2)}", ""]
            i += 1
            continue
        if (out and _FIELD.match(out[-1]) and stripped and not _FIELD.match(line)
                and indent <= len(out[-1]) - len(out[-1].lstrip())):
            out.append("")
        fixed, inside = _fix_line(line, inside)
        out.append(fixed)
        if stripped.endswith("::") and not stripped.startswith(".."):
            in_literal_block, literal_indent = True, indent
        i += 1
    return out


PACKAGES = ("corridor_env", "controllers", "corridor_nmpc")


def _doc_source(name: str, obj: Any) -> str | None:
    """For a method without a docstring of its own: the class (``module.Class``) whose method's
    docstring autodoc inherits, else None."""
    if getattr(obj, "__doc__", "") is not None:
        return None
    modname, _, attr = name.rpartition(".")
    parts = modname.split(".")
    for i in range(len(parts), 0, -1):  # the longest importable prefix is the module
        try:
            target: Any = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for part in parts[i:]:
            target = getattr(target, part, None)
        break
    else:
        return None
    for klass in getattr(target, "__mro__", ())[1:]:
        method = klass.__dict__.get(attr)
        if method is not None and getattr(method, "__doc__", None):
            return f"{klass.__module__}.{klass.__qualname__}"
    return None


def process_docstring(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    source = _doc_source(name, obj) if what == "method" and lines else None
    if source is not None and source.split(".")[0] not in PACKAGES:
        # inherited from a class outside the project (Gymnasium's ``Env.step``): its docstring is
        # written for that project's site; name it instead of rendering it here
        lines[:] = [f"As ``{source}.{name.rpartition('.')[2]}`` (inherited; see its documentation)."]
        return
    lines[:] = plain_to_rst(lines)
    if what in _PROSE_ONLY:
        _kept[(what, name)] = list(lines)


#: Napoleon reads an attribute's first line as ``type: description``; the project's ``#:``
#: comments are prose (``Largest |initial heading error|, rad: one full turn``), so for these
#: the lines before napoleon are put back after it.
_PROSE_ONLY = ("data", "attribute", "property")
_kept: dict[tuple[str, str], list[str]] = {}


def restore_prose(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    kept = _kept.pop((what, name), None)
    if kept is not None:
        lines[:] = kept


def setup(app: Any) -> dict[str, Any]:
    app.connect("autodoc-process-docstring", process_docstring, priority=400)  # before napoleon (500)
    app.connect("autodoc-process-docstring", restore_prose, priority=600)  # after it
    return {"parallel_read_safe": True}
