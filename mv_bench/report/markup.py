"""Tables and escaping in Markdown and HTML, shared by the report's files and page and the
findings' (:mod:`mv_bench.report.findings_render`): each makes its rows' cells and
renders them with these, so a table is written one way."""
from __future__ import annotations

import html
import os
import re
import urllib.parse


def md_cell(text) -> str:
    """Text safe in a Markdown table cell: backslash-escaped ``\\ | < >``, one line."""
    return re.sub(r"([\\|<>])", r"\\\1", str(text)).replace("\n", " ")


def md_table(header: list, rows: list) -> str:
    """A Markdown pipe table; header and cells plain text (escaped here by :func:`md_cell`)."""
    lines = ["| " + " | ".join(md_cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(md_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def escape(text) -> str:
    """``text`` as HTML text or attribute value (quotes escaped too)."""
    return html.escape(str(text), quote=True)


def href(rel_path: str) -> str:
    """An escaped, URL-quoted relative link (forward slashes)."""
    return escape(urllib.parse.quote(rel_path.replace(os.sep, "/")))


def html_table(header: list, rows: list, numeric=()) -> str:
    """An HTML table; header and cells are HTML already (escape before); column indices
    in ``numeric`` are right-aligned."""
    head = "".join(f"<th>{h}</th>" for h in header)
    body = "".join("<tr>" + "".join(f'<td class="num">{c}</td>' if i in numeric else f"<td>{c}</td>"
                                    for i, c in enumerate(row)) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


__all__ = ["md_cell", "md_table", "escape", "href", "html_table"]
