"""The pytest plugin the graders run under (``pytest -p edubiped.grading.plugin``, started by runner.py).

It gives the graders their fixtures and records every test's points and feedback, one JSON line per
event, flushed at once, in ``--results-file``, so the runner knows how far a run got:

    {"event": "collected", "tests": [{"nodeid", "exercise", "name", "points", "seeded"}, ...]}
    {"event": "start", "nodeid": ...}
    {"event": "result", "nodeid": ..., "passed": true/false, "output": "feedback"}
    {"event": "error", "message": ...}   (the sandbox could not start: not the student's fault)

Each line carries a sequence number and is signed (HMAC-SHA256) with the key the runner gave this
process in ``EDUBIPED_GRADING_KEY``, which it takes out of its environment at once; the runner reads
only lines it signed in order. The student's code never runs in this process: it runs in the
sandbox (sandbox.py, a process of its own, unprivileged where this one is root), which gets neither
the key nor this process's open files, and this process makes itself non-dumpable (Linux), so that
another process of the same user cannot read its memory or environment either. What the student's
code returns comes here as data (remote.py); the verdicts are this process's.

Fixtures: ``student`` (a remote.Student: the student's functions for the grader module's
``EXERCISE``; a file that cannot be imported fails every test of its exercise with the same one-line
reason, imported once), ``rng`` (a NumPy generator seeded by ``--grade-seed`` and the test's name:
the same seed gives the same inputs). Marker: ``@pytest.mark.points(n)``.

Each test's student code may take ``--grade-timeout`` seconds (remote.TestContext); what it prints
is counted in the sandbox and its end comes back: a failed test's feedback ends with the last 20
lines printed, and a test that ran out of time while printing a lot says so, not "an infinite loop?".
A test whose code had to be killed (a loop the timer cannot interrupt, a crash) fails, and the rest
of its exercise is not run; the next exercise gets a new sandbox.

With ``--plot-dir``, a grader module's ``plot(student, path)`` (2.4, 2.5, 2.6) draws the student's
result against the reference when the first of its tests fails, and every failed test's feedback
names the PNG ("Plot: <path>"), or says why it could not be drawn.
"""
import json
import os
import pathlib
import zlib

import numpy as np
import pytest

from edubiped.grading import remote
from edubiped.grading.check import GradeFailure
from edubiped.grading.exercises import BY_ID, BY_STEM, reread
from edubiped.grading.runner import KEY_VARIABLE, sign

STOPPED = "not run: an earlier test of this exercise stopped the process that runs your code"
_KEY = os.environ.pop(KEY_VARIABLE, "").encode("ascii", "replace")


def _undumpable():
    """PR_SET_DUMPABLE 0: /proc/<pid>/environ, mem and fd of this process become root's to read."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(4, 0, 0, 0, 0)
    except (OSError, AttributeError):
        pass


_undumpable()


def pytest_addoption(parser):
    group = parser.getgroup("edubiped grading")
    group.addoption("--student-dir", default=".", help="the folder of the student's exercise files")
    group.addoption("--results-file", default=None, help="where to write the JSON lines of results")
    group.addoption("--grade-seed", type=int, default=0, help="seed of the random inputs")
    group.addoption("--grade-timeout", type=float, default=10.0, help="seconds of the student's code per test")
    group.addoption("--grace", type=float, default=5.0, help="seconds past a test's limit before its code is killed")
    group.addoption("--sandbox-user", default="nobody", help="who the student's code runs as when this is root")
    group.addoption("--plot-dir", default=None, help="where the graders that can draw the student's result "
                                                     "against the reference (a plot() of theirs) put the PNG")


def _test_name(item):
    doc = (getattr(item.function, "__doc__", None) or "").strip()
    return doc.splitlines()[0] if doc else item.name


def _points(item):
    marker = item.get_closest_marker("points")
    return float(marker.args[0]) if marker else 1.0


class _Recorder:
    def __init__(self, path, key):
        self.file = open(path, "a", encoding="utf-8") if path else None
        self.key = key
        self.sequence = 0

    def write(self, **event):
        if self.file:
            self.sequence += 1
            body = json.dumps(dict(event, seq=self.sequence), ensure_ascii=True)
            # a line of its own even after bytes someone else appended without a newline
            self.file.write(f"\n{sign(self.key, body)} {body}\n")
            self.file.flush()


def _modules_of(dotted_names):
    """The modules to import for dotted names of functions and methods ('curriculum.lessons.Curriculum.scale')."""
    modules = []
    for dotted in dotted_names:
        parts = dotted.split(".")[:-1]
        while parts and parts[-1][:1].isupper():
            parts.pop()
        if parts:
            modules.append(".".join(parts))
    return modules


class _Grading:
    """This run's sandbox and what it has loaded: {exercise id: (sandbox generation, file number) or
    the GradeFailure of its import}, and the exercises whose rest is not run."""

    def __init__(self, config):
        self.folder = pathlib.Path(config.getoption("--student-dir")).resolve()
        self.timeout = config.getoption("--grade-timeout")
        self.grace = config.getoption("--grace")
        self.user = config.getoption("--sandbox-user")
        self.workspace = self.sandbox = None
        self.modules = {}
        self.stopped = {}
        self.exercises = []
        self.serial = 0
        self.plots = {}  # exercise id -> the feedback's line about its plot

    def context(self):
        self.serial += 1
        return remote.TestContext(self.serial, self.timeout)

    def _sandbox(self):
        if self.sandbox is None:
            self.workspace = remote.Workspace(self.user)
            copy = self.workspace.copy(self.folder)
            preload = sorted({m for e in self.exercises for m in _modules_of(BY_ID[e].forbidden)})
            self.sandbox = remote.Sandbox(self.workspace, self.grace, preload, scan=[copy])
        return self.sandbox

    def start_early(self, paths):
        """Start the sandbox now, for the exercises of the grader files named (it imports while
        pytest collects)."""
        stems = [pathlib.Path(path).stem.removeprefix("grade_") for path in paths]
        self.exercises = [BY_STEM[stem].id for stem in stems if stem in BY_STEM]
        if self.exercises and self.folder.is_dir():
            self._sandbox().start(wait=False)

    def student(self, exercise, context):
        if exercise.id in self.stopped:
            raise GradeFailure(self.stopped[exercise.id])
        loaded = self.modules.get(exercise.id)
        if isinstance(loaded, GradeFailure):
            raise GradeFailure(str(loaded))
        sandbox = self._sandbox()
        if loaded is None or loaded[0] != sandbox.generation or not sandbox.alive:
            loaded = self.modules[exercise.id] = self._load(sandbox, exercise, context)
        return remote.Student(sandbox, loaded[1], exercise, context)

    def _load(self, sandbox, exercise, context):
        name = f"{exercise.stem}.py"
        if not (self.folder / name).is_file():
            failure = GradeFailure(f"no file {name} in {self.folder}: copy docs/examples/{name} there and fill it in")
            self.modules[exercise.id] = failure
            raise failure
        try:
            if not sandbox.alive:
                sandbox.start()
            reply = sandbox.request({"op": "load", "exercise": exercise.id,
                                     "folder": str(self.workspace.copy(self.folder))}, context)
            if "error" in reply:
                error = reply["error"] if isinstance(reply["error"], dict) else {}
                if error.get("kind") == "timeout":
                    raise remote.TimeLimit("")
                raise GradeFailure(str(error.get("message", "could not import it"))[:4000])
            if type(reply.get("ok")) is not int:
                raise GradeFailure(f"could not import {name}: the sandbox's answer could not be read")
            return sandbox.generation, reply["ok"]
        except remote.TimeLimit:
            printout = context.printout
            why = (f"while printing {printout.line_count:,} lines (print less at the top level)"
                   if printout is not None and printout.a_lot() else "(a loop at the top level?)")
            failure = GradeFailure(f"importing {name} did not finish within {self.timeout:g} s {why}")
        except remote.Stopped as stopped:
            failure = GradeFailure(f"could not import {name}: {stopped}")
        except GradeFailure as error:
            failure = error
        self.modules[exercise.id] = failure
        raise GradeFailure(str(failure))

    def plot(self, item, folder):
        """The line of a failed test's feedback that names its exercise's plot, drawn (by the grader
        module's ``plot(student, path)``) on the exercise's first failed test; None for a grader
        without one."""
        draw = getattr(item.module, "plot", None)
        exercise = BY_ID[item.module.EXERCISE]
        if draw is None:
            return None
        if exercise.id not in self.plots:
            path = pathlib.Path(folder).resolve() / f"{exercise.stem}.png"
            try:
                student = self.student(exercise, self.context())
                what = draw(student, path)
                self.plots[exercise.id] = f"Plot: {path} ({what})"
            except remote.Stopped as stopped:
                self.stopped[exercise.id] = STOPPED
                self.plots[exercise.id] = f"Plot: not drawn ({str(stopped).splitlines()[0]})"
            except Exception as error:  # noqa: BLE001 - the student's code failed: the plot says why, not the test
                why = str(error).splitlines()[0] if str(error) else type(error).__name__
                self.plots[exercise.id] = f"Plot: not drawn ({why[:300]})"
        return self.plots[exercise.id]

    def close(self):
        if self.sandbox is not None:
            self.sandbox.close()
        if self.workspace is not None:
            self.workspace.close()


def pytest_configure(config):
    config.addinivalue_line("markers", "points(n): the points a grading test is worth")
    config._grading_recorder = _Recorder(config.getoption("--results-file"), _KEY)
    config._grading = _Grading(config)
    if config.getoption("--results-file"):  # a grading run (runner.py): the sandbox starts at once
        config._grading.start_early(config.args)


def pytest_unconfigure(config):
    grading = getattr(config, "_grading", None)
    if grading is not None:
        grading.close()


def pytest_collection_finish(session):
    tests = [{"nodeid": item.nodeid, "exercise": item.module.EXERCISE, "name": _test_name(item),
              "points": _points(item), "seeded": "rng" in getattr(item, "fixturenames", ())} for item in session.items]
    if session.config._grading.sandbox is None:
        session.config._grading.exercises = list(dict.fromkeys(item.module.EXERCISE for item in session.items))
    session.config._grading_recorder.write(event="collected", tests=tests)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    item.config._grading_recorder.write(event="start", nodeid=item.nodeid)
    item._grading_test = item.config._grading.context()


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


def _feedback(item, excinfo, plot=None):
    """One readable message for a failed check, whatever raised it (and the plot's line, if any)."""
    exc = excinfo.value
    exercise = BY_ID[item.module.EXERCISE]
    context = getattr(item, "_grading_test", None)
    if isinstance(exc, GradeFailure):
        message = str(exc)
    else:  # the grader's own code, on a value of an unexpected type or shape
        message = (f"{type(exc).__name__}: {str(exc)[:500]} (while checking what your function returned: look at "
                   "its type and shape)")
    output = _printed_text(context.printout if context is not None else None)
    plot = f"{plot}\n" if plot else ""
    return f"{message}\n{output + chr(10) if output else ''}{plot}Reread: {reread(exercise)}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if (call.when == "setup" and report.failed) or call.when == "call":
        passed = report.passed
        grading = item.config._grading
        if not passed and isinstance(call.excinfo.value, remote.Stopped):
            grading.stopped[item.module.EXERCISE] = STOPPED
        folder = item.config.getoption("--plot-dir")
        plot = grading.plot(item, folder) if folder and not passed else None
        output = "" if passed else _feedback(item, call.excinfo, plot)
        item.config._grading_recorder.write(event="result", nodeid=item.nodeid, passed=passed, output=output)


@pytest.fixture
def student(request):
    exercise = BY_ID[request.module.EXERCISE]
    grading = request.config._grading
    try:
        return grading.student(exercise, request.node._grading_test)
    except remote.SandboxError as error:
        request.config._grading_recorder.write(event="error", message=str(error))
        pytest.exit(str(error), returncode=3)


@pytest.fixture
def rng(request):
    seed = request.config.getoption("--grade-seed")
    return np.random.default_rng([seed, zlib.crc32(request.node.name.encode())])
