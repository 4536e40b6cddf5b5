"""MkDocs hooks of the documentation site (mkdocs.yml ``hooks``): how the docstrings' markup is shown.

- **Sphinx roles as plain code.** The package's docstrings name objects the Sphinx way,
  ``:class:`SolveResult``` or ``:func:`~.base.finish```. Markdown renders the backticks as code and leaves
  the role in front of it; the role is dropped, and a name written ``~a.b.c`` keeps only ``c``, as Sphinx
  shows it.
- **Table-of-contents labels of docstring headings.** A heading inside a docstring whose title holds code
  (``Step restriction (``prune=True``, the default)`` in ``gnncoord.solvers.astar``) reaches the page's table
  of contents with a placeholder of the inner Markdown that the page resolves to other HTML, so the label
  runs on over the rest of the page. Such a label is rebuilt from the heading's own text.
"""

from __future__ import annotations

import html
import re

ROLE = re.compile(r":(?:class|func|meth|data|mod|attr|exc|obj):<code>(~?)([^<]*)</code>")
TAG = re.compile(r"<[^>]+>")


def _plain(match: re.Match) -> str:
    tilde, name = match.groups()
    if tilde:
        name = name.rsplit(".", 1)[-1]
    return f"<code>{name}</code>"


def _heading_text(page_html: str, anchor: str) -> str | None:
    found = re.search(rf'<h[1-6] id="{re.escape(anchor)}"[^>]*>(.*?)</h[1-6]>', page_html, re.S)
    if found is None:
        return None
    inner = re.sub(r'<a class="headerlink".*?</a>', "", found.group(1), flags=re.S)
    return html.escape(html.unescape(TAG.sub("", inner)).strip(), quote=False)


def _repair_toc(items, page_html: str) -> None:
    for item in items:
        if "&para;" in item.title or "\u00b6" in item.title:
            text = _heading_text(page_html, item.id)
            if text:
                item.title = text
        _repair_toc(item.children, page_html)


def on_page_content(html_text: str, page, **_kwargs) -> str:
    html_text = ROLE.sub(_plain, html_text)
    _repair_toc(page.toc, html_text)
    return html_text
