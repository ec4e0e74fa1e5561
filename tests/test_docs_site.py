"""The documentation site: it builds without warnings, every internal link resolves, and its pages
render with their navigation in a headless browser.

The site is built once per session into a temporary directory, or taken from
``$CORRIDOR_NMPC_DOCS_HTML`` (``.ci/run`` builds it first, with ``-W``, and points this test at
the build). The browser is Debian's ``chromium``; without it the browser tests skip, except under
CI (``CORRIDOR_NMPC_CI=1``), where a missing browser fails them.
"""

from __future__ import annotations

import html.parser
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parents[1]
ON_CI = os.environ.get("CORRIDOR_NMPC_CI") == "1"
BROWSERS = ("chromium", "chromium-browser", "google-chrome")
#: Flags of a headless run on a machine without a display, a sandbox or a network.
BROWSER_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync")

pytest.importorskip("sphinx", reason="the docs extra: pip install -e '.[docs]'")
pytest.importorskip("myst_parser", reason="the docs extra: pip install -e '.[docs]'")


@pytest.fixture(scope="session")
def site() -> Path:
    given = os.environ.get("CORRIDOR_NMPC_DOCS_HTML")
    if given:
        path = Path(given)
        assert (path / "index.html").is_file(), f"CORRIDOR_NMPC_DOCS_HTML={given}: no built site there"
        return path
    out = Path(tempfile.mkdtemp(prefix="corridor_nmpc_site_")) / "html"
    build = subprocess.run([sys.executable, "-m", "sphinx", "-q", "-W", "--keep-going", "-b", "html",
                            str(ROOT / "docs"), str(out)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-5000:]
    return out


class _Links(html.parser.HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.hrefs: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = dict(attrs)
        if values.get("id"):
            self.ids.add(values["id"])
        if tag == "a" and values.get("name"):
            self.ids.add(values["name"])
        for key in ("href", "src"):
            if tag in ("a", "img", "link", "script") and values.get(key):
                self.hrefs.append(values[key])


def _parse(path: Path) -> _Links:
    parser = _Links()
    parser.feed(path.read_text(errors="replace"))
    return parser


def broken_links(site: Path) -> list[str]:
    """Every internal href or src of every page that does not resolve: a missing file, or a
    ``#fragment`` that is no id of its target page."""
    pages = {p: _parse(p) for p in site.rglob("*.html")}
    broken = []
    for page, links in pages.items():
        for href in links.hrefs:
            url = urlsplit(href)
            if url.scheme or url.netloc or href.startswith(("mailto:", "javascript:", "data:")):
                continue
            target = (page.parent / unquote(url.path)).resolve() if url.path else page
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                broken.append(f"{page.relative_to(site)}: {href} (no such file)")
            elif url.fragment and target.suffix == ".html":
                ids = pages[target].ids if target in pages else _parse(target).ids
                if unquote(url.fragment) not in ids:
                    broken.append(f"{page.relative_to(site)}: {href} (no such anchor)")
    return broken


def test_every_internal_link_resolves(site):
    assert len(list(site.rglob("*.html"))) > 40
    broken = broken_links(site)
    assert not broken, "\n".join(broken[:50])


def test_the_link_check_finds_a_broken_link(tmp_path):
    (tmp_path / "index.html").write_text('<a href="a.html#x">a</a> <a href="gone.html">b</a> <a id="top"></a>'
                                         '<a href="#top">c</a> <a href="https://example.org/">d</a>')
    (tmp_path / "a.html").write_text('<h1 id="y">A</h1>')
    assert broken_links(tmp_path) == ["index.html: a.html#x (no such anchor)",
                                      "index.html: gone.html (no such file)"]


def test_generated_pages_are_there(site):
    for page in ("reference/cli.html", "reference/last-info.html", "reference/variants.html",
                 "reference/metrics.html", "reference/names.html", "reference/scenarios.html",
                 "reference/controllers.html", "reference/api/index.html", "examples/index.html",
                 "paper/tables.html", "rl/results.html", "contributing.html", "changelog.html"):
        assert (site / page).is_file(), page
    cli = (site / "reference/cli.html").read_text()
    for flag in ("--out", "--controllers", "--checkpoint", "--variant"):
        assert flag in cli
    variants = (site / "reference/variants.html").read_text()
    from controllers.variants import VARIANTS

    assert all(name in variants for name in VARIANTS)


# ------------------------------------------------------------------------------------ browser
def browser() -> str:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    message = "no headless browser (apt-get install chromium)"
    if ON_CI:
        pytest.fail(message + "; CI installs it (.ci/run)")
    pytest.skip(message)


def dump_dom(page: Path) -> str:
    """The page's DOM after the browser loaded it and ran its scripts."""
    with tempfile.TemporaryDirectory() as profile:
        run = subprocess.run([browser(), *BROWSER_FLAGS, f"--user-data-dir={profile}", "--dump-dom",
                              page.as_uri()], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    return run.stdout


def screenshot(page: Path, png: Path, size: str = "1280,800") -> None:
    with tempfile.TemporaryDirectory() as profile:
        run = subprocess.run([browser(), *BROWSER_FLAGS, f"--user-data-dir={profile}",
                              f"--window-size={size}", f"--screenshot={png}", page.as_uri()],
                             capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and png.is_file(), run.stderr[-3000:]


def test_landing_page_renders_with_its_navigation(site, tmp_path):
    dom = dump_dom(site / "index.html")
    assert "<h1>corridor-nmpc" in dom
    sidebar = dom[dom.index('class="sidebar-tree"'):]
    for caption in ("Getting started", "User guides", "Explanation", "Results", "Reference", "Examples"):
        assert caption in sidebar, caption
    for href in ("getting-started/install.html", "guides/nmpc.html", "reference/api/index.html",
                 "reference/cli.html", "examples/index.html", "changelog.html"):
        assert f'href="{href}"' in sidebar, href
    screenshot(site / "index.html", tmp_path / "landing.png")
    assert (tmp_path / "landing.png").stat().st_size > 10_000  # a page was drawn, not a blank one


def test_api_page_renders_the_class_and_its_members(site):
    dom = dump_dom(site / "reference" / "api" / "controllers.nmpc.html")
    assert 'class="sidebar-tree"' in dom and 'href="../cli.html"' in dom
    assert 'id="controllers.nmpc.NMPCPolicy"' in dom
    for member in ("from_env", "predict", "reset", "prepare", "pending_inputs", "set_torque_bounds"):
        assert f'id="controllers.nmpc.NMPCPolicy.{member}"' in dom, member
    assert "Dead-time compensation" in dom  # the module docstring, rendered
