"""The documentation site's structure: every public module in the API reference, every nav page present.

The build itself (``make docs``: ``mkdocs build --strict``, where a broken link, anchor or cross-reference
fails) runs in CI on its own; these checks are the cheap part that needs no MkDocs.
"""

from __future__ import annotations

import pkgutil
import re
from pathlib import Path

import pytest

import gnncoord

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
REFERENCE = DOCS / "reference"
SPEC = ROOT.parent / "shared" / "SPEC.md"
DIRECTIVE = re.compile(r"^:::\s+(\S+)\s*$", re.M)


def public_modules() -> list[str]:
    """``gnncoord`` and every module under it with no part starting with ``_`` (so no ``__main__``)."""
    names = ["gnncoord"]
    for info in pkgutil.walk_packages(gnncoord.__path__, prefix="gnncoord."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def reference_entries() -> dict[str, list[str]]:
    """Every ``::: name`` directive of docs/reference, with the pages that hold it."""
    entries: dict[str, list[str]] = {}
    for page in sorted(REFERENCE.glob("*.md")):
        for name in DIRECTIVE.findall(page.read_text(encoding="utf-8")):
            entries.setdefault(name, []).append(page.name)
    return entries


def test_every_public_module_is_in_the_api_reference():
    entries = reference_entries()
    missing = [name for name in public_modules() if name not in entries]
    assert not missing, f"add a '::: NAME' entry to a page of docs/reference for: {', '.join(missing)}"


def test_the_api_reference_lists_each_module_once_and_only_real_ones():
    entries = reference_entries()
    twice = {name: pages for name, pages in entries.items() if len(pages) > 1}
    assert not twice, f"listed more than once: {twice}"
    modules = set(public_modules())
    unknown = sorted(name for name in entries if name not in modules)
    assert not unknown, f"docs/reference names modules that do not exist: {', '.join(unknown)}"


def _nav_pages(item) -> list[str]:
    """The page paths of a nav (a list of ``page``, ``{title: page}`` or ``{title: [sections]}``)."""
    if isinstance(item, str):
        return [item]
    if isinstance(item, list):
        return [page for entry in item for page in _nav_pages(entry)]
    if isinstance(item, dict):
        return [page for value in item.values() for page in _nav_pages(value)]
    raise AssertionError(f"mkdocs.yml nav: unexpected entry {item!r}")


def load_config() -> dict:
    yaml = pytest.importorskip("yaml")

    class Loader(yaml.SafeLoader):
        """Safe loading that tolerates MkDocs' ``!!python/name:`` and ``!ENV`` tags (kept as their text)."""

    Loader.add_multi_constructor("tag:yaml.org,2002:python/", lambda loader, suffix, node: f"!!python/{suffix}")
    Loader.add_constructor("!ENV", lambda loader, node: None)
    return yaml.load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"), Loader=Loader)


def test_every_nav_page_exists():
    config = load_config()
    assert config.get("docs_dir", "docs") == "docs"
    pages = _nav_pages(config["nav"])
    assert pages, "mkdocs.yml has an empty nav"
    external = [p for p in pages if "://" in p]
    missing = [p for p in pages if p not in external and not (DOCS / p).is_file()]
    assert not missing, f"mkdocs.yml nav names pages that are not in docs/: {', '.join(missing)}"
    repeated = sorted({p for p in pages if pages.count(p) > 1})
    assert not repeated, f"mkdocs.yml nav lists a page twice: {', '.join(repeated)}"


def test_every_page_is_in_the_nav():
    # the strict build fails on a page left out of the nav too (validation: omitted_files: warn)
    pages = set(_nav_pages(load_config()["nav"]))
    files = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    left_out = sorted(files - pages)
    assert not left_out, f"pages in docs/ missing from the mkdocs.yml nav: {', '.join(left_out)}"


def spec_copy(spec: str) -> str:
    """SPEC.md as docs/problem.md holds it: every heading (outside code fences) one level lower."""
    lines, fenced = [], False
    for line in spec.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        lines.append("#" + line if not fenced and line.startswith("#") else line)
    return "\n".join(lines) + "\n"


@pytest.mark.skipif(not SPEC.is_file(), reason="../shared/SPEC.md (the workspace's source of truth) is not here")
def test_the_problem_page_holds_the_current_spec():
    page = (DOCS / "problem.md").read_text(encoding="utf-8")
    copied = re.search(r"<!-- SPEC copy begins[^>]*-->\n(.*)<!-- SPEC copy ends -->", page, re.S)
    assert copied, "docs/problem.md lost its SPEC copy markers"
    assert copied.group(1) == spec_copy(SPEC.read_text(encoding="utf-8")), (
        "docs/problem.md's copy of SPEC differs from ../shared/SPEC.md: copy it again (headings one level lower)")
