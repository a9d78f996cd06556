"""The course website (mkdocs.yml, mkdocs_hooks.py): `mkdocs build --strict` succeeds, with the
chapters in docs/README.md's order, the exercises and example scripts, the figures and the typeset
equations; and a broken link fails it. Skips only if the docs extra is not installed.
"""
import html
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from extras import require

ROOT = Path(__file__).resolve().parents[1]


def build(config_dir, site_dir):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")  # the theme's notice about its successor
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site_dir)],
                          cwd=config_dir, env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    require("mkdocs", extra="docs")
    require("material", extra="docs")
    require("pymdownx", extra="docs")
    require("mathjax", extra="docs")  # django-static-mathjax: MathJax 3, copied into the site
    site_dir = tmp_path_factory.mktemp("site")
    result = build(ROOT, site_dir)
    assert result.returncode == 0, result.stderr[-3000:]
    return site_dir


def nav_links(index_html):
    return re.findall(r'href="([^"]*)" class="md-nav__link"', index_html)


def test_the_site_builds_strictly_in_course_order(site):
    sys.path.insert(0, str(ROOT))
    try:
        import mkdocs_hooks
    finally:
        sys.path.remove(str(ROOT))
    chapters = mkdocs_hooks.course_order(ROOT / "docs" / "README.md")
    assert chapters[:3] == ["notation.md", "physics.md", "biped.md"] and "training.md" in chapters
    assert sorted(chapters) == sorted(p.name for p in (ROOT / "docs").glob("*.md") if p.name != "README.md")
    links = nav_links((site / "index.html").read_text(encoding="utf-8"))
    expected = [chapter[:-3] + ".html" for chapter in chapters]  # the offline plugin: no directory URLs
    assert [link for link in links if link in expected] == expected
    assert links[-1] == "scripts.html"
    if list((ROOT / "docs" / "examples").glob("*.py")) or list((ROOT / "docs" / "examples").glob("*.md")):
        assert any(link.startswith("exercises.html") or link.startswith("examples/") for link in links)
    scripts = (site / "scripts.html").read_text(encoding="utf-8")
    for script in (ROOT / "examples").glob("*.py"):
        assert script.name in scripts


def test_figures_are_in_the_site(site):
    for chapter in (ROOT / "docs").glob("*.md"):
        for image in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", chapter.read_text(encoding="utf-8")):
            assert (site / image).is_file(), f"{chapter.name}: {image}"
    results = (site / "results.html").read_text(encoding="utf-8")
    assert "<img alt=\"" in results and "curves.png" in results  # the experiment's curves


def test_the_key_equations_of_physics_are_typeset(site):
    page = (site / "physics.html").read_text(encoding="utf-8")
    blocks = re.findall(r'<div class="arithmatex">\\\[(.*?)\\\]</div>', page, re.S)
    assert len(blocks) >= 10
    text = html.unescape("\n".join(blocks))
    for equation in (r"\ddot q_i &= D_i^{-1}", r"\tau_{drive} = k_p", r"v_i \times^* I^0_i v_i", r"S^0_j"):
        assert equation in text, equation
    assert "\\\\\n" in text  # aligned rows keep their line breaks (not eaten as Markdown escapes)
    assert '<script src="javascripts/mathjax/tex-mml-chtml.js">' in page and "javascripts/mathjax.js" in page
    assert (site / "javascripts" / "mathjax.js").read_text().count("arithmatex") == 1
    assert page.count('class="arithmatex"') >= len(blocks) + 2  # and the inline ones of §7


def test_the_site_loads_nothing_from_the_network(site):
    """MathJax, its fonts, the search worker's shim and the theme's fonts are files of the site (offline use);
    tests/test_site_offline.py opens it in a browser with the network off."""
    mathjax = site / "javascripts" / "mathjax"
    assert (mathjax / "tex-mml-chtml.js").stat().st_size > 500_000
    fonts = [font.name for font in (mathjax / "output" / "chtml" / "fonts" / "woff-v2").glob("*.woff")]
    assert "MathJax_Main-Regular.woff" in fonts and "MathJax_Math-Italic.woff" in fonts and len(fonts) >= 20
    assert (mathjax / "input" / "tex" / "extensions" / "boldsymbol.js").is_file()  # what \\boldsymbol autoloads
    assert (site / "javascripts" / "iframe-worker" / "shim.js").is_file()  # the search worker from file://
    assert (site / "search" / "search_index.js").is_file()  # the offline plugin's index, a script
    for page in site.rglob("*.html"):
        text = page.read_text(encoding="utf-8")
        remote = re.findall(r'<(?:script|link)\b[^>]*\b(?:src|href)="((?:https?:)?//[^"]*)"', text)
        assert not remote, f"{page.relative_to(site)} loads {remote}"
        assert "fonts.googleapis" not in text and "unpkg.com" not in text, page.relative_to(site)


def test_a_broken_link_fails_the_strict_build(tmp_path):
    require("mkdocs", extra="docs")
    require("material", extra="docs")
    for name in ("mkdocs.yml", "mkdocs_hooks.py"):
        shutil.copy(ROOT / name, tmp_path / name)
    shutil.copytree(ROOT / "docs", tmp_path / "docs")
    shutil.copytree(ROOT / "examples", tmp_path / "examples", ignore=shutil.ignore_patterns("__pycache__"))
    assert build(tmp_path, tmp_path / "site").returncode == 0
    training = tmp_path / "docs" / "training.md"
    training.write_text(training.read_text(encoding="utf-8") + "\nSee [the lost chapter](lost.md).\n",
                        encoding="utf-8")
    broken = build(tmp_path, tmp_path / "site")
    assert broken.returncode != 0 and "lost.md" in broken.stderr
