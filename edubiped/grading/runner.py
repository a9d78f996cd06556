"""Run the graders on a student's folder: pytest in a child process, watched, then a score table.

``grade(exercises, folder)`` starts ``python -m pytest -p edubiped.grading.plugin`` on the exercises'
grader modules (``graders/grade_<stem>.py``) and follows the plugin's JSON lines as they come. The
student's code never runs in that process either: the plugin sends it to a sandbox (sandbox.py,
unprivileged when the grader is root) and gets back data, and each of its result lines is signed
with a key made here for this run (``EDUBIPED_GRADING_KEY``, given to the pytest process only), so
a line that anything else writes into the results file (or prints) is not read. Each test has a
time limit for the student's code (``timeout``): a Python loop is interrupted and only that test
fails; code the limit cannot interrupt (a loop inside compiled code) or that kills its process
(``os._exit``, a crash in C) costs that test and the rest of its exercise, and the next exercise gets
a new sandbox. Should the pytest process itself stop or hang (past the limit, a grace period and
time to start a sandbox), the runner kills it and runs the exercises not yet graded again, so the
grader itself never hangs or crashes.

``score_table(results)`` is what ``edubiped grade`` prints; ``gradescope(results)`` is the
``results.json`` of Gradescope's autograder specification (``score``, ``tests`` of ``name``,
``score``, ``max_score``, ``output``, ``visibility``: ``visibility(results, hide)`` says which tests
show only after the due date).
"""
import hashlib
import hmac
import json
import os
import pathlib
import secrets
import subprocess
import sys
import tempfile
import time
from typing import NamedTuple

from edubiped.grading.exercises import BY_ID, EXERCISES, reread

GRADERS = pathlib.Path(__file__).resolve().parent / "graders"
GRACE_SECONDS = 5.0  # past a test's limit, before its code is killed
STARTUP_SECONDS = 300.0  # importing numpy, torch and the graders on a busy machine, at most
SANDBOX_SECONDS = 120.0  # a test's share of starting a sandbox and the grader's own work, past its limit


KEY_VARIABLE = "EDUBIPED_GRADING_KEY"  # the key of a run's signed result lines, for the pytest process only


def sign(key, body):
    """The signature (HMAC-SHA256, hex) of one result line's JSON text."""
    return hmac.new(key, body.encode("utf-8"), hashlib.sha256).hexdigest()


class GradingError(RuntimeError):
    """The graders themselves could not run (not the student's fault): one line and a log tail."""


class TestResult(NamedTuple):
    exercise: str  # its id
    name: str
    points: float
    score: float
    output: str  # feedback; "" when passed
    seeded: bool = False  # its inputs are drawn from the seed (else pinned: the same on every seed)


def _ini(folder):
    path = folder / "pytest.ini"
    path.write_text("[pytest]\npython_files = grade_*.py\naddopts =\n", encoding="utf-8")
    return path


class _Events:
    """The signed lines of one results file, read as they come: a line is taken if its signature
    is the plugin's with this run's key and its sequence number the next one."""

    def __init__(self, path, key):
        self.path, self.key = path, key
        self.offset, self.sequence, self.rejected = 0, 0, 0

    def read(self):
        if not self.path.exists():
            return []
        with open(self.path, "rb") as file:
            file.seek(self.offset)
            data = file.read()
        complete = data[:data.rfind(b"\n") + 1]
        self.offset += len(complete)
        events = []
        for line in complete.split(b"\n"):
            event = self._verified(line.strip())
            if event is not None:
                events.append(event)
        return events

    def _verified(self, line):
        if not line:
            return None
        signature, _, body = line.partition(b" ")
        try:
            text = body.decode("utf-8")
            good = hmac.compare_digest(signature, sign(self.key, text).encode("ascii"))
            event = json.loads(text) if good else None
        except (UnicodeDecodeError, ValueError):
            event = None
        if not isinstance(event, dict) or event.get("seq") != self.sequence + 1:
            self.rejected += 1
            return None
        self.sequence += 1
        return event


def _run_once(exercises, folder, timeout, seed, work, plot_dir=None):
    """One pytest child over ``exercises``. Returns (tests collected, {nodeid: (passed, output)},
    the nodeid that stopped the run or None, why)."""
    results_path = work / f"results-{time.monotonic_ns()}.jsonl"
    log_path = work / "pytest.log"
    key = secrets.token_hex(32)
    command = [sys.executable, "-m", "pytest", "-q", "-c", str(_ini(work)), "--rootdir", str(GRADERS),
               "-p", "edubiped.grading.plugin", "-p", "no:cacheprovider", "-p", "no:timeout", "--student-dir",
               str(folder), "--results-file", str(results_path), "--grade-seed", str(seed),
               f"--grade-timeout={timeout:g}", f"--grace={GRACE_SECONDS:g}"]
    if plot_dir is not None:
        command.append(f"--plot-dir={plot_dir}")
    command += [str(GRADERS / f"grade_{exercise.stem}.py") for exercise in exercises]
    environment = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    environment[KEY_VARIABLE] = key
    events_file = _Events(results_path, key.encode("ascii"))
    collected, results, current, error = None, {}, None, None
    with open(log_path, "ab") as log:
        child = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 cwd=work, env=environment)
        started, stopped, why = time.monotonic(), None, ""
        while True:
            finished = child.poll() is not None
            for event in events_file.read():
                if event["event"] == "collected":
                    collected = event["tests"]
                elif event["event"] == "start":
                    current, started = event["nodeid"], time.monotonic()
                elif event["event"] == "result":
                    results[event["nodeid"]] = (event["passed"] is True, str(event["output"]))
                    current = None
                elif event["event"] == "error":
                    error = str(event.get("message"))
            if finished:
                break
            limit = timeout + GRACE_SECONDS + SANDBOX_SECONDS if current else STARTUP_SECONDS
            if time.monotonic() - started > limit:
                child.kill()
                child.wait()
                stopped = current
                why = (f"did not finish within {timeout:g} s and could not be interrupted, so the grader stopped "
                       "its process")
                break
            time.sleep(0.05)
    if error is not None:
        raise GradingError(f"the graders could not run: {error}")
    if stopped is None and current is not None and current not in results:
        stopped = current
        why = f"stopped the grading process (exit code {child.returncode})"
    if collected is None:
        tail = log_path.read_text(encoding="utf-8", errors="replace")[-3000:]
        raise GradingError(f"the graders did not start (pytest exit code {child.returncode}); its log ends:\n{tail}")
    return collected, results, stopped, why


def grade(exercises, folder, timeout=10.0, seed=0, plot_dir=None):
    """Grade ``exercises`` (Exercise tuples) in the student's ``folder``; a list of TestResult in
    the exercises' order, one per grading test. With ``plot_dir``, the graders that can (2.4, 2.5,
    2.6: a ``plot`` function) draw the student's result against the reference there as
    ``<stem>.png`` when a test of theirs fails, and its feedback names the file."""
    folder = pathlib.Path(folder).resolve()
    if plot_dir is not None:
        plot_dir = pathlib.Path(plot_dir).resolve()
        plot_dir.mkdir(parents=True, exist_ok=True)
    remaining = list(exercises)
    tests, outcome = {}, {}
    with tempfile.TemporaryDirectory(prefix="edubiped-grade-") as work:
        while remaining:
            collected, results, stopped, why = _run_once(remaining, folder, timeout, seed, pathlib.Path(work), plot_dir)
            for test in collected:
                tests.setdefault(test["nodeid"], test)
            outcome.update(results)
            given_up = set()
            if stopped is not None:
                outcome[stopped] = (False, f"{why}\nReread: {reread(BY_ID[tests[stopped]['exercise']])}")
                given_up.add(tests[stopped]["exercise"])
                for nodeid, test in tests.items():
                    if test["exercise"] in given_up and nodeid not in outcome:
                        outcome[nodeid] = (False, "not run: an earlier test of this exercise stopped the grader")
            done = {test["exercise"] for test in collected
                    if all(n in outcome for n, t in tests.items() if t["exercise"] == test["exercise"])}
            remaining = [e for e in remaining if e.id not in done and e.id not in given_up]
            if stopped is None and remaining:  # finished without a result for them: should not happen
                for nodeid, test in tests.items():
                    outcome.setdefault(nodeid, (False, "not run: the grading process ended early"))
                remaining = []
    order = {exercise.id: n for n, exercise in enumerate(EXERCISES)}
    ordered = sorted(tests.values(), key=lambda test: order[test["exercise"]])
    return [TestResult(test["exercise"], test["name"], test["points"],
                       test["points"] if outcome[test["nodeid"]][0] else 0.0, outcome[test["nodeid"]][1],
                       test.get("seeded") is True)
            for test in ordered]


def totals(results):
    """{exercise id: (score, max)} in course order, and the (score, max) over all."""
    per = {}
    for result in results:
        score, points = per.get(result.exercise, (0.0, 0.0))
        per[result.exercise] = (score + result.score, points + result.points)
    return per, (sum(s for s, _ in per.values()), sum(p for _, p in per.values()))


def _number(x):
    return f"{x:g}"


def feedback_text(results):
    """The failed tests' feedback, grouped by exercise; an exercise whose every test says "not done
    yet" gets one line."""
    lines = []
    for exercise in EXERCISES:
        mine = [r for r in results if r.exercise == exercise.id]
        failed = [r for r in mine if r.score < r.points]
        if not failed:
            continue
        if len(failed) == len(mine) and all(r.output.startswith("not done yet") for r in failed):
            lines.append(f"{exercise.id} {exercise.title}: not started ({failed[0].output.splitlines()[0]})")
            continue
        lines.append(f"{exercise.id} {exercise.title}:")
        for result in failed:
            lines.append(f"  ✗ {result.name} (0 of {_number(result.points)})")
            lines += ["      " + line for line in result.output.splitlines()]
    return "\n".join(lines)


def score_table(results):
    """The table ``edubiped grade`` prints: one row per exercise, then the total."""
    per, (score, points) = totals(results)
    rows = [("exercise", "title", "score")]
    rows += [(exercise.id, exercise.title, f"{_number(per[exercise.id][0])} of {_number(per[exercise.id][1])}")
             for exercise in EXERCISES if exercise.id in per]
    widths = [max(len(row[c]) for row in rows) for c in range(3)]
    lines = ["  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * width for width in widths))
    lines.append(f"total: {_number(score)} of {_number(points)} points over {len(per)} exercises")
    return "\n".join(lines)


HIDE_RULES = ("seeded", "none", "all")


def visibility(results, hide="seeded"):
    """Gradescope's visibility of each test of ``results``: "after_due_date" for the tests ``hide``
    names, else "visible". ``seeded`` (the default): the tests on random inputs (the ``rng``
    fixture: most of the points) show after the due date, the pinned ones (fixed inputs: examples,
    edge cases, thresholds, call counts) at once, and an exercise with no pinned test shows its
    first; so a student sees a small failing case of each exercise while working, and cannot tune
    an answer to the random checks' feedback. ``none``: every test visible; ``all``: every test
    after the due date."""
    if hide not in HIDE_RULES:
        raise ValueError(f"hide must be one of {', '.join(HIDE_RULES)}, not {hide!r}")
    if hide != "seeded":
        return ["after_due_date" if hide == "all" else "visible"] * len(results)
    pinned = {r.exercise for r in results if not r.seeded}
    shown, first = [], set()
    for result in results:
        visible = not result.seeded or (result.exercise not in pinned and result.exercise not in first)
        first.add(result.exercise)
        shown.append("visible" if visible else "after_due_date")
    return shown


def gradescope(results, hide="seeded"):
    """Gradescope's results.json: every grading test with its score, feedback and visibility, and the total."""
    tests = [{"name": f"{r.exercise} {BY_ID[r.exercise].title}: {r.name}", "number": r.exercise,
              "score": r.score, "max_score": r.points, "output": r.output, "visibility": shown}
             for r, shown in zip(results, visibility(results, hide))]
    return {"score": totals(results)[1][0], "tests": tests}
