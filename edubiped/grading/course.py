"""The instructor's pipeline: what a student gets, and a Gradescope autograder for what they hand in.

* ``handout(out)``: the student's folder: the exercises (``docs/examples/``: the stubs and their
  README), the chapters (``docs/*.md`` and their images) and the example scripts (``examples/*.py``),
  with the clone's layout (so the chapters' links between them still work) and a README of what to
  do. Never the solutions: ``tests/`` is not read, and each exercise copied must still be a stub
  (``raise NotImplementedError`` in it) and equal to no file of ``tests/solutions/``.
* ``autograder(zip_path)``: Gradescope's autograder zip:

  - ``setup.sh``: run once as root to build the image: installs PyTorch's CPU build (the version
    installed here) and then this package from the source folder bundled beside it;
  - ``run_autograder``: run for each submission: ``python3 -m edubiped course run-autograder``,
    which is ``run_autograder(root)`` below;
  - ``autograder.json``: the exercises graded, the time limit per test, which tests are shown only
    after the due date (``hide``: runner.visibility) and the seed (null: a fresh one per submission);
  - ``edubiped/``: the package's source (``physics``, ``curriculum``, ``edubiped``; the graders
    included, the shipped policies' weights left out: grading never loads them) with a
    ``pyproject.toml`` written for it.

  The autograder's folder is ``$EDUBIPED_AUTOGRADER_ROOT`` (default ``/autograder``), its Python
  ``$EDUBIPED_PYTHON`` (default ``python3``), so that a test can run it anywhere.
* ``run_autograder(root)``: copies the submission's ``.py`` files (found anywhere under
  ``root/submission``, regular files only) into a folder of their own, grades them
  (runner.grade: the student's code in the sandbox, as ``nobody`` since Gradescope runs this as
  root) and writes ``root/results/results.json``: ``score``, ``tests`` (``name``, ``score``,
  ``max_score``, ``output``, ``visibility``), ``output`` (the files found and the seed) and
  ``visibility``. When the graders themselves cannot run, the results say so, with score 0.
"""
import json
import os
import pathlib
import random
import shutil
import stat
import tempfile
import zipfile

from edubiped.grading.exercises import BY_ID, EXERCISES

ROOT_VARIABLE = "EDUBIPED_AUTOGRADER_ROOT"
PYTHON_VARIABLE = "EDUBIPED_PYTHON"
PACKAGES = ("physics", "curriculum", "edubiped")
IMAGES = (".png", ".gif", ".jpg", ".jpeg", ".svg")
LEFT_OUT = (".pt",)  # the shipped policies' weights (MBs): grading never loads them


class CourseError(RuntimeError):
    """What the instructor must fix, in one line."""


def find_source(source=None):
    """The clone whose docs/ and examples/ make the handout: ``source``, else the working directory
    or the folder above the package, whichever has docs/examples/."""
    import edubiped

    candidates = [pathlib.Path(source)] if source else [pathlib.Path.cwd(),
                                                        pathlib.Path(edubiped.__file__).resolve().parents[1]]
    for candidate in candidates:
        if (candidate / "docs" / "examples").is_dir():
            return candidate.resolve()
    where = source or " or ".join(str(c) for c in candidates)
    raise CourseError(f"no docs/examples/ in {where}: run this in a clone of edubiped, or give it with --source")


def _normal(text):
    return "\n".join(line.rstrip() for line in text.replace("\r\n", "\n").strip().splitlines())


def _solutions(source):
    folder = source / "tests" / "solutions"
    return {_normal(p.read_text(encoding="utf-8")): p.name for p in folder.glob("*.py")} if folder.is_dir() else {}


def handout_files(source):
    """[(path in the clone, path in the handout)] of what a student gets."""
    docs = source / "docs"
    files = [(p, pathlib.Path("docs") / p.name) for p in sorted(docs.iterdir())
             if p.is_file() and (p.suffix == ".md" or p.suffix.lower() in IMAGES)]
    files += [(p, pathlib.Path("docs") / "examples" / p.name) for p in sorted((docs / "examples").iterdir())
              if p.is_file() and p.suffix in (".py", ".md")]
    files += [(p, pathlib.Path("examples") / p.name) for p in sorted((source / "examples").glob("*.py"))]
    return files


HANDOUT_README = """# edubiped: the course

What is here:

* `docs/`: the chapters, in course order from `docs/README.md` (the map);
* `docs/examples/`: the exercises, one Python file each; `docs/examples/README.md` says how they
  work and what each is worth;
* `examples/`: scripts that run the real thing (the simulator, training, the shipped biped).

Install the package (the CPU build of PyTorch first):

```sh
pip install torch=={torch} && pip install edubiped
```

Work on a copy of the exercises and grade it as often as you like:

```sh
cp -r docs/examples my-answers
edubiped grade 2.4 --path my-answers     # one exercise
edubiped grade --path my-answers         # all of them
```

Hand in the `.py` files of `my-answers/` (Gradescope grades them with the same graders).
"""


def handout(out, source=None):
    """Write the student's folder ``out`` (which must not exist or be empty); the files written."""
    source = find_source(source)
    out = pathlib.Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise CourseError(f"{out} exists and is not an empty folder: give a new one")
    solutions = _solutions(source)
    files = handout_files(source)
    for origin, relative in files:
        if "solutions" in origin.relative_to(source).parts:
            raise CourseError(f"{origin} is a solution: it does not go in a handout")
        if origin.suffix == ".py":
            text = origin.read_text(encoding="utf-8")
            if _normal(text) in solutions:
                raise CourseError(f"{origin} is the solution {solutions[_normal(text)]}: put the exercise back")
            if relative.parts[:2] == ("docs", "examples") and "raise NotImplementedError" not in text:
                raise CourseError(f"{origin} is not an exercise any more (no NotImplementedError): put the stub back")
    out.mkdir(parents=True, exist_ok=True)
    for origin, relative in files:
        (out / relative).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(origin, out / relative)
    (out / "README.md").write_text(HANDOUT_README.replace("{torch}", _torch_version()), encoding="utf-8")
    return [relative for _, relative in files] + [pathlib.Path("README.md")]


def _torch_version():
    try:
        import torch

        return torch.__version__.split("+")[0]
    except ImportError:
        return "2.13.0"


SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, to build the autograder's image (Ubuntu with python3).
# It installs PyTorch's CPU build, then edubiped from the source folder beside this file.
set -euxo pipefail
cd "$(dirname "$0")"
export DEBIAN_FRONTEND=noninteractive PIP_BREAK_SYSTEM_PACKAGES=1 PIP_NO_CACHE_DIR=1
if ! python3 -m pip --version >/dev/null 2>&1; then
    apt-get update
    apt-get install -y --no-install-recommends python3 python3-pip
fi
python3 -m pip install --upgrade pip
python3 -m pip install "torch=={torch}" --index-url https://download.pytorch.org/whl/cpu
python3 -m pip install ./edubiped
python3 -m edubiped --version
"""

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Gradescope runs this for each submission, as root: the student's files are in $ROOT/submission,
# the results go to $ROOT/results/results.json (edubiped course run-autograder). The student's
# code runs in a sandbox as the user nobody.
ROOT="${{{root}:-/autograder}}"
PYTHON="${{{python}:-python3}}"
CONFIG="$ROOT/source/autograder.json"
[ -f "$CONFIG" ] || CONFIG="$(cd "$(dirname "$0")" && pwd)/autograder.json"
exec "$PYTHON" -m edubiped course run-autograder --root "$ROOT" --config "$CONFIG"
"""


def _pyproject(version, packages, package_data):
    try:
        from importlib.metadata import PackageNotFoundError, requires

        dependencies = [r for r in (requires("edubiped") or []) if "extra ==" not in r]
    except PackageNotFoundError:
        dependencies = []
    dependencies = dependencies or ["numpy>=1.24", "numba>=0.58", "torch>=2.1", "gymnasium>=1.0", "matplotlib>=3.7",
                                    "click>=8.1", "tqdm>=4.60", "pytest>=7", 'tomli>=2.0; python_version < "3.11"']
    lines = ['[build-system]', 'requires = ["setuptools>=64"]', 'build-backend = "setuptools.build_meta"', '',
             '[project]', 'name = "edubiped"', f'version = "{version}"',
             'description = "edubiped, bundled in a Gradescope autograder"', 'requires-python = ">=3.10"',
             f'dependencies = {json.dumps(dependencies)}', '', '[project.scripts]', 'edubiped = "edubiped.cli:main"',
             '', '[tool.setuptools]', f'packages = {json.dumps(packages)}', '', '[tool.setuptools.package-data]']
    lines += [f'"{package}" = {json.dumps(patterns)}' for package, patterns in sorted(package_data.items())]
    return "\n".join(lines) + "\n"


def bundle_files():
    """{path in the bundle: path here} of the package's source, and its packages and data."""
    import edubiped

    base = pathlib.Path(edubiped.__file__).resolve().parents[1]
    files, packages, data = {}, [], {}
    for top in PACKAGES:
        for folder, dirs, names in os.walk(base / top):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__" and not d.startswith("."))
            here = pathlib.Path(folder)
            if (here / "__init__.py").is_file():
                packages.append(".".join(here.relative_to(base).parts))
            for name in sorted(names):
                path = here / name
                if name.startswith(".") or name.endswith((".pyc", ".pyo")) or path.suffix in LEFT_OUT:
                    continue
                files[path.relative_to(base).as_posix()] = path
                if path.suffix != ".py":
                    owner = here
                    while not (owner / "__init__.py").is_file():
                        owner = owner.parent
                    package = ".".join(owner.relative_to(base).parts)
                    data.setdefault(package, []).append(path.relative_to(owner).as_posix())
    return files, packages, data


def _write(archive, name, text, executable=False):
    info = zipfile.ZipInfo(name, date_time=(2024, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = ((0o755 if executable else 0o644) | stat.S_IFREG) << 16
    archive.writestr(info, text)


def autograder(zip_path, exercises=None, timeout=10.0, hide="seeded", seed=None):
    """Write Gradescope's autograder zip; {name in the zip: bytes}."""
    from edubiped import __version__
    from edubiped.grading.runner import HIDE_RULES

    if hide not in HIDE_RULES:
        raise CourseError(f"hide must be one of {', '.join(HIDE_RULES)}, not {hide!r}")
    chosen = [BY_ID[i].id for i in exercises] if exercises else [e.id for e in EXERCISES]
    config = {"exercises": chosen, "timeout": float(timeout), "hide": hide, "seed": seed, "edubiped": __version__}
    files, packages, data = bundle_files()
    if any("solutions" in name.split("/") for name in files):
        raise CourseError("the package holds a solutions folder: it does not go in an autograder")
    zip_path = pathlib.Path(zip_path)
    zip_path.parent.mkdir(parents=True, exist_ok=True)
    sizes = {}
    partial = zip_path.with_name(zip_path.name + ".partial")
    with zipfile.ZipFile(partial, "w") as archive:
        contents = {"setup.sh": (SETUP_SH.replace("{torch}", _torch_version()), True),
                    "run_autograder": (RUN_AUTOGRADER.format(root=ROOT_VARIABLE, python=PYTHON_VARIABLE), True),
                    "autograder.json": (json.dumps(config, indent=1) + "\n", False),
                    "edubiped/pyproject.toml": (_pyproject(__version__, packages, data), False)}
        for name, (text, executable) in contents.items():
            _write(archive, name, text, executable)
        for name, path in sorted(files.items()):
            _write(archive, f"edubiped/{name}", path.read_bytes())
        sizes = {info.filename: info.file_size for info in archive.infolist()}
    os.replace(partial, zip_path)
    return sizes


def _submitted(submission, into):
    """Copy the .py files found under ``submission`` (the shallowest of each name, regular files
    only) into ``into``; their names."""
    found = {}
    for folder, dirs, names in os.walk(submission, followlinks=False):
        dirs[:] = sorted(d for d in dirs if not d.startswith((".", "__")))
        for name in sorted(names):
            path = pathlib.Path(folder) / name
            if not name.endswith(".py") or name.startswith(".") or not stat.S_ISREG(os.lstat(path).st_mode):
                continue
            depth = len(path.relative_to(submission).parts)
            if name not in found or depth < found[name][0]:
                found[name] = (depth, path)
    for name, (_, path) in found.items():
        shutil.copyfile(path, into / name)
    return sorted(found)


def run_autograder(root=None, config=None):
    """Grade ``root/submission`` and write ``root/results/results.json``; that JSON."""
    from edubiped.files import atomic_write_text
    from edubiped.grading.runner import GradingError, grade, gradescope, score_table

    root = pathlib.Path(root or os.environ.get(ROOT_VARIABLE) or "/autograder")
    settings = {"exercises": None, "timeout": 10.0, "hide": "seeded", "seed": None}
    if config and pathlib.Path(config).is_file():
        settings.update(json.loads(pathlib.Path(config).read_text(encoding="utf-8")))
    chosen = [BY_ID[i] for i in settings["exercises"]] if settings["exercises"] else list(EXERCISES)
    seed = settings["seed"] if settings["seed"] is not None else random.randrange(10**6)
    results_path = root / "results" / "results.json"
    results_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="edubiped-submission-") as folder:
        folder = pathlib.Path(folder)
        names = _submitted(root / "submission", folder) if (root / "submission").is_dir() else []
        expected = [f"{e.stem}.py" for e in chosen]
        missing = [name for name in expected if name not in names]
        summary = (f"Graded {len(chosen) - len(missing)} of {len(chosen)} exercise files found in your submission "
                   f"(random inputs of seed {seed}).")
        if missing:
            summary += f" Not found: {', '.join(missing)} (hand in the files with these names)."
        try:
            results = grade(chosen, folder, timeout=float(settings["timeout"]), seed=seed)
        except GradingError as error:
            data = {"score": 0.0, "output": f"The autograder could not grade this submission (not your fault: tell "
                                            f"the instructor).\n{error}"[:8000], "tests": []}
            atomic_write_text(results_path, json.dumps(data, indent=1, ensure_ascii=False) + "\n")
            print(data["output"])
            return data
    data = gradescope(results, hide=settings["hide"])
    data["output"] = summary + (" Some tests show only after the due date." if any(
        test["visibility"] != "visible" for test in data["tests"]) else "")
    data["visibility"] = "visible"
    data["stdout_visibility"] = "hidden"
    atomic_write_text(results_path, json.dumps(data, indent=1, ensure_ascii=False) + "\n")
    print(summary)
    print(score_table(results))
    return data
