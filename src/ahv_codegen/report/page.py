"""The report's text as blocks, and its two renderings: report.md and index.html.

The HTML page stands alone: the figures by relative path beside it, the style inline, no script,
nothing fetched, so it opens from the folder in any browser without a server. Only the markdown
the blocks use is translated (`code`, **bold**, pipe tables).
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Block:
    """One piece of the report: kind h1, h2, p, table (a markdown pipe table) or figure (text is
    its caption, stem the file name of its PNG and PDF)."""

    kind: str
    text: str
    stem: str = ""
    number: int = 0


def markdown(blocks: list[Block]) -> str:
    """report.md."""
    lines: list[str] = []
    for b in blocks:
        if b.kind == "h1":
            lines += [f"# {b.text}", ""]
        elif b.kind == "h2":
            lines += [f"## {b.text}", ""]
        elif b.kind == "figure":
            lines += [f"![Figure {b.number}]({b.stem}.png)", "",
                      f"{b.text} [PDF]({b.stem}.pdf)", ""]
        else:
            lines += [b.text, ""]
    return "\n".join(lines)


def inline(text: str) -> str:
    """Escaped text with `code` and **bold** as HTML."""
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


def _cells(row: str) -> list[str]:
    return [c.strip() for c in row.strip().strip("|").split("|")]


def table(text: str) -> str:
    """A markdown pipe table (header, separator, rows) as an HTML table."""
    head, _, *rows = text.splitlines()
    th = "".join(f"<th>{inline(c)}</th>" for c in _cells(head))
    body = "".join("<tr>" + "".join(f"<td>{inline(c)}</td>" for c in _cells(r)) + "</tr>\n"
                   for r in rows)
    return f"<table>\n<thead><tr>{th}</tr></thead>\n<tbody>\n{body}</tbody>\n</table>"


STYLE = """body { font-family: sans-serif; max-width: 72rem; margin: 2rem auto; padding: 0 1rem;
  line-height: 1.45; color: #222; }
table { border-collapse: collapse; font-size: 0.85rem; margin: 1rem 0; }
th, td { border: 1px solid #bbb; padding: 0.2rem 0.45rem; text-align: left; }
figure { margin: 1rem 0 2.5rem; }
figure img { max-width: 100%; height: auto; }
figcaption { font-size: 0.9rem; }"""


def html_page(blocks: list[Block]) -> str:
    """index.html: the same blocks, the figures as <img> with relative paths."""
    title = next((b.text for b in blocks if b.kind == "h1"), "report")
    parts = []
    for b in blocks:
        if b.kind in ("h1", "h2"):
            parts.append(f"<{b.kind}>{inline(b.text)}</{b.kind}>")
        elif b.kind == "table":
            parts.append(table(b.text))
        elif b.kind == "figure":
            parts.append(f'<figure id="fig{b.number}">\n<img src="{b.stem}.png" '
                         f'alt="Figure {b.number}">\n<figcaption>{inline(b.text)} '
                         f'<a href="{b.stem}.pdf">PDF</a></figcaption>\n</figure>')
        else:
            parts.append(f"<p>{inline(b.text)}</p>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>\n{STYLE}\n</style>\n</head>\n<body>\n"
            + "\n".join(parts) + "\n</body>\n</html>\n")
