"""The pytest plugin the graders run under (``pytest -p edubiped.grading.plugin``, started by runner.py).

It gives the graders their fixtures and records every test's points and feedback, one JSON line per
event, flushed at once, in ``--results-file``, so the runner knows how far a run got even when a
student's code kills the process:

    {"event": "collected", "tests": [{"nodeid", "exercise", "name", "points"}, ...]}
    {"event": "start", "nodeid": ...}
    {"event": "result", "nodeid": ..., "passed": true/false, "output": "feedback"}

Fixtures: ``student`` (the student's functions for the grader module's ``EXERCISE``, see
check.StudentFunctions; a file that cannot be imported fails every test of its exercise with the
same one-line reason, imported once), ``rng`` (a NumPy generator seeded by ``--grade-seed`` and the
test's name: the same seed gives the same inputs). Marker: ``@pytest.mark.points(n)``.
"""
import json
import pathlib
import zlib

import numpy as np
import pytest

from edubiped.grading.check import GradeFailure, StudentFunctions, short_exception, load_student
from edubiped.grading.exercises import BY_ID, reread


def pytest_addoption(parser):
    group = parser.getgroup("edubiped grading")
    group.addoption("--student-dir", default=".", help="the folder of the student's exercise files")
    group.addoption("--results-file", default=None, help="where to write the JSON lines of results")
    group.addoption("--grade-seed", type=int, default=0, help="seed of the random inputs")


def _test_name(item):
    doc = (getattr(item.function, "__doc__", None) or "").strip()
    return doc.splitlines()[0] if doc else item.name


def _points(item):
    marker = item.get_closest_marker("points")
    return float(marker.args[0]) if marker else 1.0


class _Recorder:
    def __init__(self, path):
        self.file = open(path, "a", encoding="utf-8") if path else None

    def write(self, **event):
        if self.file:
            self.file.write(json.dumps(event) + "\n")
            self.file.flush()


def pytest_configure(config):
    config.addinivalue_line("markers", "points(n): the points a grading test is worth")
    config._grading_recorder = _Recorder(config.getoption("--results-file"))
    config._grading_students = {}


def pytest_collection_finish(session):
    tests = [{"nodeid": item.nodeid, "exercise": item.module.EXERCISE, "name": _test_name(item),
              "points": _points(item)} for item in session.items]
    session.config._grading_recorder.write(event="collected", tests=tests)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    item.config._grading_recorder.write(event="start", nodeid=item.nodeid)


def _feedback(item, excinfo):
    """One readable message for a failed check, whatever raised it."""
    exc = excinfo.value
    exercise = BY_ID[item.module.EXERCISE]
    if isinstance(exc, GradeFailure):
        message = str(exc)
    elif isinstance(exc, NotImplementedError):
        message = f"not done yet: {exc}"
    elif type(exc).__name__ == "Failed" and str(exc).startswith("Timeout"):
        message = (f"did not finish within {item.config.getoption('timeout')} s (an infinite loop, or a wait "
                   "for input?)")
    else:
        student_dir = pathlib.Path(item.config.getoption("--student-dir")).resolve()
        message = short_exception(exc, student_dir / f"{exercise.stem}.py")
        if " at line " not in message.split(":")[0]:
            message += " (while checking what your function returned: look at its type and shape)"
    return f"{message}\nReread: {reread(exercise)}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if (call.when == "setup" and report.failed) or call.when == "call":
        passed = report.passed
        output = "" if passed else _feedback(item, call.excinfo)
        item.config._grading_recorder.write(event="result", nodeid=item.nodeid, passed=passed, output=output)


@pytest.fixture
def student(request):
    exercise = BY_ID[request.module.EXERCISE]
    cache = request.config._grading_students
    if exercise.id not in cache:
        folder = pathlib.Path(request.config.getoption("--student-dir")).resolve()
        try:
            cache[exercise.id] = load_student(folder, exercise)
        except GradeFailure as failure:
            cache[exercise.id] = failure
        except BaseException as exc:
            if type(exc).__name__ == "Failed":  # pytest-timeout stopped the import
                cache[exercise.id] = GradeFailure(f"importing {exercise.stem}.py did not finish within "
                                                  f"{request.config.getoption('timeout')} s (a loop at the top level?)")
            raise
    loaded = cache[exercise.id]
    if isinstance(loaded, GradeFailure):
        raise GradeFailure(str(loaded))
    return StudentFunctions(loaded, exercise)


@pytest.fixture
def rng(request):
    seed = request.config.getoption("--grade-seed")
    return np.random.default_rng([seed, zlib.crc32(request.node.name.encode())])
