"""The instructor's pipeline (`edubiped course`, edubiped/grading/course.py): the handout holds the
exercises, chapters and examples and no solution; the autograder zip holds setup.sh, run_autograder,
its settings and the package's source (which installs), and no solution; unpacked into a folder
shaped like Gradescope's /autograder (``source/`` the zip, ``submission/`` the student's files) its
run_autograder, run as Gradescope runs it but without setup.sh (the package is installed here:
``EDUBIPED_AUTOGRADER_ROOT`` and ``EDUBIPED_PYTHON`` point it at this folder and this Python),
writes results.json: the stubs score 0, the solutions full marks, a wrong answer part of them.
"""
import json
import os
import pathlib
import shutil
import subprocess
import sys
import zipfile

import pytest

from edubiped.grading import EXERCISES
from edubiped.grading.course import CourseError, autograder, handout

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples"
SOLUTIONS = ROOT / "tests" / "solutions"
TOTAL = 95  # docs/examples/README.md's total (tests/test_grade.py checks it is the graders')


def _normal(text):
    return "\n".join(line.rstrip() for line in text.replace("\r\n", "\n").strip().splitlines())


SOLUTION_TEXTS = {_normal(p.read_text(encoding="utf-8")) for p in SOLUTIONS.glob("*.py")}


def _edubiped(*args, cwd):
    run = subprocess.run([sys.executable, "-m", "edubiped", *args], capture_output=True, text=True, timeout=300,
                         cwd=cwd)
    assert run.returncode == 0, run.stdout + run.stderr
    return run.stdout


@pytest.fixture(scope="module")
def autograder_zip(tmp_path_factory):
    """`edubiped course autograder`'s zip (made here: the command is a line around course.autograder)."""
    folder = tmp_path_factory.mktemp("zip")
    sizes = autograder(folder / "autograder.zip")
    assert sizes["run_autograder"] > 0
    return folder / "autograder.zip"


def test_autograder_command(tmp_path):
    said = _edubiped("course", "autograder", str(tmp_path / "a.zip"), "--exercise", "2.4", "--hide", "none",
                     "--timeout", "5", cwd=tmp_path)
    assert "wrote" in said and "kB" in said
    with zipfile.ZipFile(tmp_path / "a.zip") as archive:
        assert json.loads(archive.read("autograder.json")) | {"edubiped": None} == {
            "exercises": ["2.4"], "timeout": 5.0, "hide": "none", "seed": None, "edubiped": None}


def _run_autograder(zip_path, tmp_path, files):
    """Unpack the zip as Gradescope does, put ``files`` {relative path: text} in submission/, run
    run_autograder; results.json and what it printed."""
    root = tmp_path / "autograder"
    with zipfile.ZipFile(zip_path) as archive:
        archive.extractall(root / "source")
    shutil.copy(root / "source" / "run_autograder", root / "run_autograder")  # Gradescope's layout
    for name, text in files.items():
        (root / "submission" / name).parent.mkdir(parents=True, exist_ok=True)
        (root / "submission" / name).write_text(text, encoding="utf-8")
    environment = dict(os.environ, EDUBIPED_AUTOGRADER_ROOT=str(root), EDUBIPED_PYTHON=sys.executable)
    run = subprocess.run(["bash", str(root / "run_autograder")], capture_output=True, text=True, timeout=600,
                         cwd=tmp_path, env=environment)
    assert run.returncode == 0, run.stdout + run.stderr
    return json.loads((root / "results" / "results.json").read_text(encoding="utf-8")), run.stdout


def _check_format(data):
    """Gradescope's results.json: a score, and tests of name, score, max_score, output, visibility."""
    assert isinstance(data["score"], (int, float)) and isinstance(data["output"], str)
    assert len(data["tests"]) >= 50
    for test in data["tests"]:
        assert {"name", "score", "max_score", "output", "visibility"} <= set(test)
        assert isinstance(test["name"], str) and isinstance(test["output"], str)
        assert 0 <= test["score"] <= test["max_score"]
        assert test["visibility"] in ("visible", "after_due_date")
    assert sum(test["max_score"] for test in data["tests"]) == TOTAL
    assert data["score"] == sum(test["score"] for test in data["tests"])
    # the rule (runner.visibility): the random-input tests after the due date, the pinned ones now,
    # and at least one test of every exercise now
    shown = {test["number"] for test in data["tests"] if test["visibility"] == "visible"}
    assert shown == {exercise.id for exercise in EXERCISES}
    assert any(test["visibility"] == "after_due_date" for test in data["tests"])


def test_zip_holds_the_autograder_and_no_solution(autograder_zip):
    with zipfile.ZipFile(autograder_zip) as archive:
        infos = {info.filename: info for info in archive.infolist()}
        names = set(infos)
        assert {"setup.sh", "run_autograder", "autograder.json", "edubiped/pyproject.toml"} <= names
        for name in ("setup.sh", "run_autograder"):
            assert infos[name].external_attr >> 16 & 0o111, f"{name} is not executable"
        for exercise in EXERCISES:
            assert f"edubiped/edubiped/grading/graders/grade_{exercise.stem}.py" in names
        assert "edubiped/edubiped/grading/sandbox.py" in names
        assert not [n for n in names if "solutions" in n.split("/") or n.startswith("tests/") or n.endswith(".pt")]
        for name in names:
            if name.endswith(".py"):
                assert _normal(archive.read(name).decode("utf-8")) not in SOLUTION_TEXTS, f"{name} is a solution"
        setup = archive.read("setup.sh").decode()
        assert "pip install \"torch==" in setup and "pip install ./edubiped" in setup
        run = archive.read("run_autograder").decode()
        assert "EDUBIPED_AUTOGRADER_ROOT:-/autograder" in run and "course run-autograder" in run
        config = json.loads(archive.read("autograder.json"))
        assert config["exercises"] == [exercise.id for exercise in EXERCISES] and config["hide"] == "seeded"
    assert autograder_zip.stat().st_size < 2 * 2**20


def test_bundled_package_installs(autograder_zip, tmp_path):
    """setup.sh's `pip install ./edubiped` works on the bundled source (here without its dependencies)."""
    with zipfile.ZipFile(autograder_zip) as archive:
        archive.extractall(tmp_path / "source")
    run = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                          "--no-index", "--target", str(tmp_path / "site"), str(tmp_path / "source" / "edubiped")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    site = tmp_path / "site"
    for exercise in EXERCISES:
        assert (site / "edubiped" / "grading" / "graders" / f"grade_{exercise.stem}.py").is_file()
    assert (site / "edubiped" / "configs" / "walk.toml").is_file() and (site / "physics" / "reference.py").is_file()


def test_stubs_score_zero(autograder_zip, tmp_path):
    """The untouched exercises, handed in inside a folder of their own: found, graded, 0 of 95."""
    files = {f"my-answers/{p.name}": p.read_text(encoding="utf-8") for p in EXAMPLES.glob("*.py")}
    data, printed = _run_autograder(autograder_zip, tmp_path, files)
    _check_format(data)
    assert data["score"] == 0 and all(test["score"] == 0 for test in data["tests"])
    assert f"Graded {len(EXERCISES)} of {len(EXERCISES)} exercise files" in data["output"]
    assert all("not done yet: Exercise" in test["output"] for test in data["tests"])
    assert f"total: 0 of {TOTAL} points" in printed


def test_solutions_score_full_marks(autograder_zip, tmp_path):
    files = {p.name: p.read_text(encoding="utf-8") for p in SOLUTIONS.glob("*.py")}
    data, printed = _run_autograder(autograder_zip, tmp_path, files)
    _check_format(data)
    failed = [f"{t['name']}: {t['output']}" for t in data["tests"] if t["score"] < t["max_score"]]
    assert not failed and data["score"] == TOTAL, "\n".join(failed)
    assert f"total: {TOTAL} of {TOTAL} points" in printed


def test_wrong_answer_scores_part(autograder_zip, tmp_path):
    """The solutions with ABA's p^A missing I^A c, and no GAE file: points lost there only."""
    files = {p.name: p.read_text(encoding="utf-8") for p in SOLUTIONS.glob("*.py") if p.stem != "ex5_1_gae"}
    assert files["ex2_4_aba.py"].count("pa = pA[i] + Ia @ c[i] + U[i]") == 1
    files["ex2_4_aba.py"] = files["ex2_4_aba.py"].replace("pa = pA[i] + Ia @ c[i] + U[i]", "pa = pA[i] + U[i]")
    data, _ = _run_autograder(autograder_zip, tmp_path, files)
    _check_format(data)
    assert 0 < data["score"] < TOTAL
    lost = {test["number"] for test in data["tests"] if test["score"] < test["max_score"]}
    assert lost == {"2.4", "5.1"}
    aba = [test for test in data["tests"] if test["number"] == "2.4"]
    assert 0 < sum(test["score"] for test in aba) < sum(test["max_score"] for test in aba)
    assert "Not found: ex5_1_gae.py" in data["output"]


def test_handout_has_the_exercises_and_no_solution(tmp_path):
    out = tmp_path / "handout"
    said = _edubiped("course", "handout", str(out), cwd=ROOT)
    assert f"({len(EXERCISES)} exercises)" in said
    files = [p for p in out.rglob("*") if p.is_file()]
    relative = {p.relative_to(out).as_posix() for p in files}
    for exercise in EXERCISES:
        assert f"docs/examples/{exercise.stem}.py" in relative
    assert {"README.md", "docs/README.md", "docs/examples/README.md", "docs/physics.md"} <= relative
    assert {f"examples/{p.name}" for p in (ROOT / "examples").glob("*.py")} <= relative
    assert {f"docs/{p.name}" for p in (ROOT / "docs").glob("*.png")} <= relative
    assert not [r for r in relative if "solutions" in r or r.startswith("tests/")]
    for path in files:
        if path.suffix == ".py":
            assert _normal(path.read_text(encoding="utf-8")) not in SOLUTION_TEXTS, f"{path} is a solution"
    for exercise in EXERCISES:
        assert "raise NotImplementedError" in (out / "docs" / "examples" / f"{exercise.stem}.py").read_text()
    with pytest.raises(CourseError, match="not an empty folder"):
        handout(out)


def test_handout_refuses_a_solution_among_the_exercises(tmp_path):
    """A clone whose docs/examples/ holds a solution (filled in by mistake) makes no handout."""
    clone = tmp_path / "clone"
    shutil.copytree(ROOT / "docs", clone / "docs", ignore=shutil.ignore_patterns("*.png", "*.gif", "javascripts"))
    shutil.copytree(ROOT / "examples", clone / "examples", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(SOLUTIONS, clone / "tests" / "solutions", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(SOLUTIONS / "ex2_4_aba.py", clone / "docs" / "examples" / "ex2_4_aba.py")
    with pytest.raises(CourseError, match="ex2_4_aba.py is the solution"):
        handout(tmp_path / "out", source=clone)
    assert not (tmp_path / "out").exists()
