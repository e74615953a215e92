"""The built site (``make docs`` runs this after the build; ``make test`` does not collect it).

Every link between the site's own pages resolves, to the file and to the anchor (no network:
an address with a scheme is not followed), and headless Chromium renders the index, an API
page and a gallery page: their title, the navigation, a code block, an image, and the search
index they search.
"""

from __future__ import annotations

import json
import os
import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

from usm_dyn.viewer.screenshot import rendered_dom

SITE = Path(os.environ.get("USM_DYN_SITE", Path(__file__).resolve().parents[1] / "build" / "docs" / "html"))


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.ids, self.links = set(), []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "a" and a.get("name"):
            self.ids.add(a["name"])
        for key in ("href", "src"):
            if a.get(key) and not (tag == "link" and a.get("rel") in ("canonical",)):
                self.links.append(a[key])


def _parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


@pytest.fixture(scope="module")
def pages() -> dict[Path, _Page]:
    if not (SITE / "index.html").exists():
        pytest.fail(f"no site in {SITE}: run `make docs`")
    return {p: _parse(p) for p in SITE.rglob("*.html")}


def test_every_internal_link_reaches_its_page_and_anchor(pages):
    broken, checked = [], 0
    for path, page in pages.items():
        if "_modules" in path.parts:  # viewcode's source pages link to themselves only
            continue
        for link in page.links:
            parts = urlsplit(link)
            if parts.scheme or link.startswith("//"):
                continue
            target = (path.parent / unquote(parts.path)).resolve() if parts.path else path
            checked += 1
            if not target.exists():
                broken.append(f"{path.relative_to(SITE)}: {link} (no file)")
            elif parts.fragment and target.suffix == ".html":
                ids = pages[target].ids if target in pages else _parse(target).ids
                if unquote(parts.fragment) not in ids:
                    broken.append(f"{path.relative_to(SITE)}: {link} (no anchor)")
    assert checked > 500
    assert broken == []


def test_the_search_index_holds_the_api():
    text = (SITE / "searchindex.js").read_text()
    index = json.loads(text[text.index("(") + 1 : text.rindex(")")])
    objects = {(module, entry[4]) for module, entries in index["objects"].items() for entry in entries}
    for module, name in (("usm_dyn", "load"), ("usm_dyn.controllers", "ClosedLoop"), ("usm_dyn.codegen", "generate")):
        assert (module, name) in objects
    assert "Getting started" in index["titles"]


@pytest.mark.parametrize(
    "page, title, needs",
    [
        ("index.html", "usm-dyn", ("sidebar-tree", 'action="search.html"')),
        ("api/usm_dyn.html", "usm_dyn", ("sidebar-tree", 'id="usm_dyn.load"', 'id="usm_dyn.UsmModel.mass_matrix"')),
        ("auto_examples/plot_02_passive_energy.html", "passive run", ("sidebar-tree", 'class="highlight', "<img")),
    ],
)
def test_chromium_renders_the_page(page, title, needs):
    dom = rendered_dom(SITE / page)
    match = re.search(r"<title>(.*?)</title>", dom, re.S)
    assert match and title in match.group(1), match
    for piece in needs:
        assert piece in dom, piece
    for src in re.findall(r'<img[^>]+src="([^"]+)"', dom):
        if not urlsplit(src).scheme:
            assert (SITE / page).parent.joinpath(unquote(src)).resolve().exists(), src
