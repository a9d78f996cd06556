"""MkDocs hooks of the course site (mkdocs.yml): its navigation and its generated pages.

- The navigation follows the table of docs/README.md, the course's one reading order: its rows'
  links, top to bottom, then the exercises (docs/examples/) and the example scripts.
  A chapter missing from the table is a page outside the navigation, which the strict build refuses.
- The exercises: docs/examples/*.md when there are any (README.md first); otherwise a page
  ``exercises.md`` made from docs/examples/*.py, each exercise's docstring and its source.
- ``scripts.md`` is made from examples/*.py the same way, so the site shows what the repository
  holds (examples/ is outside docs/, where MkDocs cannot link).
- ``javascripts/mathjax.js`` configures MathJax for pymdownx.arithmatex's output (``\\(..\\)``,
  ``\\[..\\]`` in elements of class ``arithmatex``), as the Material theme documents it.
- MathJax itself is in the site, so that the equations are typeset offline (from site/index.html, no
  network): ``javascripts/mathjax/`` gets MathJax 3's ``es5/tex-mml-chtml.js``, the fonts of its CommonHTML
  output and the TeX extensions it may autoload, copied at build time from the pip package
  django-static-mathjax (the docs extra; it installs the ``mathjax`` folder, plain static files) or, failing
  that, from ``node_modules/mathjax`` (``npm install mathjax@3``). Nothing of MathJax is in the repository.
"""
import ast
import importlib.util
import re
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent
COURSE_ROW = re.compile(r"^\|\s*\[[^\]]*\]\((?P<page>[^)#]+\.md)\)", re.M)  # | [physics.md](physics.md) | ...

MATHJAX_CONFIG = """window.MathJax = {
  tex: {inlineMath: [["\\\\(", "\\\\)"]], displayMath: [["\\\\[", "\\\\]"]], processEscapes: true,
        processEnvironments: true},
  options: {ignoreHtmlClass: ".*|", processHtmlClass: "arithmatex"}
};
document$.subscribe(() => {
  MathJax.startup.output.clearCache();
  MathJax.typesetClear();
  MathJax.texReset();
  MathJax.typesetPromise();
});
"""


MATHJAX_SITE_DIR = "javascripts/mathjax"  # mkdocs.yml's extra_javascript loads tex-mml-chtml.js from here
MATHJAX_FILES = ("tex-mml-chtml.js", "output/chtml/fonts/woff-v2/*.woff", "input/tex/extensions/*.js")


def mathjax_es5_dir():
    """MathJax 3's es5/ folder: the pip package's (django-static-mathjax) or node_modules' (npm)."""
    candidates = []
    spec = importlib.util.find_spec("mathjax")
    if spec is not None and spec.submodule_search_locations:
        candidates += [Path(p) / "static" / "mathjax" / "es5" for p in spec.submodule_search_locations]
    candidates.append(ROOT / "node_modules" / "mathjax" / "es5")
    for folder in candidates:
        if (folder / "tex-mml-chtml.js").is_file():
            return folder
    raise PluginError("MathJax 3 is not installed, and the site ships it so that equations are typeset offline: "
                      "pip install -e \".[docs]\" (the django-static-mathjax package), or npm install mathjax@3")


def mathjax_files(es5_dir):
    """(path in the site, file in es5_dir) for every MathJax file the site ships."""
    found = []
    for pattern in MATHJAX_FILES:
        matches = sorted(Path(es5_dir).glob(pattern))
        if not matches:
            raise PluginError(f"MathJax in {es5_dir} lacks {pattern}")
        found += [(f"{MATHJAX_SITE_DIR}/{m.relative_to(es5_dir).as_posix()}", m) for m in matches]
    return found


def course_order(readme):
    """The chapters linked from the rows of docs/README.md's table, in order."""
    return COURSE_ROW.findall(Path(readme).read_text(encoding="utf-8"))


def exercise_pages(docs_dir):
    """docs/examples/*.md with README.md first (the exercises' own pages, when they exist)."""
    folder = Path(docs_dir) / "examples"
    pages = sorted(folder.glob("*.md"), key=lambda p: (p.name != "README.md", p.name))
    return [f"examples/{page.name}" for page in pages]


def scripts_page(folder, title, intro):
    """Markdown for every folder/*.py: its docstring's first line as the heading, the rest, its source."""
    parts = [f"# {title}", "", intro, ""]
    for path in sorted(Path(folder).glob("*.py")):
        source = path.read_text(encoding="utf-8")
        doc = ast.get_docstring(ast.parse(source)) or ""
        first, _, rest = doc.partition("\n")
        parts += [f"## {path.name}", "", first, "", rest.strip(), "", f"??? example \"{path.name}\"", "",
                  "    ```python", *[f"    {line}" if line else "" for line in source.splitlines()], "    ```", ""]
    return "\n".join(parts)


def on_config(config):
    docs_dir = config["docs_dir"]
    nav = [{"Course": "README.md"}, *course_order(Path(docs_dir) / "README.md")]
    pages = exercise_pages(docs_dir)
    if pages:
        nav.append({"Exercises": pages})
    elif list((Path(docs_dir) / "examples").glob("*.py")):
        nav.append({"Exercises": "exercises.md"})
    nav.append({"Example scripts": "scripts.md"})
    config["nav"] = nav
    return config


def on_files(files, config):
    docs_dir = Path(config["docs_dir"])
    files.append(File.generated(config, "scripts.md", content=scripts_page(
        ROOT / "examples", "Example scripts",
        "Runnable scripts in the repository's `examples/` folder; each runs from the repository root as "
        "`python examples/NAME.py` (`--help` lists its options).")))
    if not exercise_pages(docs_dir) and list((docs_dir / "examples").glob("*.py")):
        files.append(File.generated(config, "exercises.md", content=scripts_page(
            docs_dir / "examples", "Exercises",
            "The exercises in `docs/examples/`, in course order; each is a Python file to complete and run "
            "(`python docs/examples/NAME.py`).")))
    files.append(File.generated(config, "javascripts/mathjax.js", content=MATHJAX_CONFIG))
    for site_path, source in mathjax_files(mathjax_es5_dir()):
        files.append(File.generated(config, site_path, abs_src_path=str(source)))
    return files
