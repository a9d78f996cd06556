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

While a test runs, the student's folder is on ``sys.path`` and what their code prints goes to the
test's ``check.Printed`` (counted, only its end kept): a failed test's feedback ends with the last
20 lines printed, and a test that ran out of time while printing a lot says so, not "an infinite loop?".
"""
import contextlib
import json
import pathlib
import zlib

import numpy as np
import pytest

from edubiped.grading import check
from edubiped.grading.check import GradeFailure, Printed, StudentFunctions, short_exception, load_student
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
    item._grading_printed = Printed()


@contextlib.contextmanager
def _printing_to(item):
    """While a test's setup (the student's import) and call run, what is printed goes to its Printed
    (trylast: inside pytest's own capture, which would otherwise take sys.stdout back), and the
    student's folder is on sys.path (the course says so: one exercise may import another)."""
    check.set_printed(getattr(item, "_grading_printed", None))
    folder = pathlib.Path(item.config.getoption("--student-dir")).resolve()
    with check.on_path(folder), check.printing_captured():
        yield


@pytest.hookimpl(hookwrapper=True, trylast=True)
def pytest_runtest_setup(item):
    with _printing_to(item):
        yield


@pytest.hookimpl(hookwrapper=True, trylast=True)
def pytest_runtest_call(item):
    with _printing_to(item):
        yield
    check.set_printed(None)


def _number(count):
    return f"{count:,}"


def _printed_text(printed):
    """What the feedback says of what the student's code printed: the count and the last lines."""
    if printed is None or printed.chars == 0:
        return ""
    count = printed.line_count
    lines = printed.tail()
    what = f"{_number(count)} line{'s' if count != 1 else ''}"
    if printed.a_lot():
        head = f"Your code printed {what} ({_number(printed.chars)} characters: a lot, and printing takes time)"
    else:
        head = f"Your code printed {what}"
    head += f"; the last {len(lines)}:" if len(lines) < count else ":"
    return "\n".join([head] + ["  | " + line for line in lines])


def _timeout_message(item, printed):
    seconds = item.config.getoption("timeout")
    if printed is not None and printed.a_lot():
        return (f"did not finish within {seconds} s while printing {_number(printed.line_count)} lines: the time "
                "spent printing counts too; print less (or nothing) in the functions the grader calls")
    return f"did not finish within {seconds} s (an infinite loop, or a wait for input?)"


def _feedback(item, excinfo):
    """One readable message for a failed check, whatever raised it."""
    exc = excinfo.value
    exercise = BY_ID[item.module.EXERCISE]
    printed = getattr(item, "_grading_printed", None)
    if isinstance(exc, GradeFailure):
        message = str(exc)
    elif isinstance(exc, NotImplementedError):
        message = f"not done yet: {exc}"
    elif type(exc).__name__ == "Failed" and str(exc).startswith("Timeout"):
        message = _timeout_message(item, printed)
    else:
        student_dir = pathlib.Path(item.config.getoption("--student-dir")).resolve()
        message = short_exception(exc, student_dir / f"{exercise.stem}.py")
        if " at line " not in message.split(":")[0]:
            message += " (while checking what your function returned: look at its type and shape)"
    output = _printed_text(printed)
    return f"{message}\n{output + chr(10) if output else ''}Reread: {reread(exercise)}"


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
                printed = getattr(request.node, "_grading_printed", None)
                why = (f"while printing {printed.line_count:,} lines (print less at the top level)"
                       if printed is not None and printed.a_lot() else "(a loop at the top level?)")
                cache[exercise.id] = GradeFailure(f"importing {exercise.stem}.py did not finish within "
                                                  f"{request.config.getoption('timeout')} s {why}")
            raise
    loaded = cache[exercise.id]
    if isinstance(loaded, GradeFailure):
        raise GradeFailure(str(loaded))
    return StudentFunctions(loaded, exercise)


@pytest.fixture
def rng(request):
    seed = request.config.getoption("--grade-seed")
    return np.random.default_rng([seed, zlib.crc32(request.node.name.encode())])
