"""Run the graders on a student's folder: pytest in a child process, watched, then a score table.

``grade(exercises, folder)`` starts ``python -m pytest -p edubiped.grading.plugin`` on the exercises'
grader modules (``graders/grade_<stem>.py``) and follows the plugin's JSON lines as they come. Each
test has a time limit (pytest-timeout, ``timeout_method = signal``: a Python loop is interrupted and
only that test fails). A test the limit cannot interrupt (a loop inside compiled code) or one that
kills the process (``os._exit``, a crash in C) costs that test and the rest of its exercise: the
runner kills the child after the limit plus a grace period and runs the exercises not yet graded
again without it, so the grader itself never hangs or crashes.

``score_table(results)`` is what ``edubiped grade`` prints; ``gradescope(results)`` is the
``results.json`` of Gradescope's autograder specification (``score``, ``tests`` of ``name``,
``score``, ``max_score``, ``output``).
"""
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from typing import NamedTuple

from edubiped.grading.exercises import BY_ID, EXERCISES, reread

GRADERS = pathlib.Path(__file__).resolve().parent / "graders"
GRACE_SECONDS = 5.0  # past a test's limit, before its process is killed
STARTUP_SECONDS = 300.0  # importing numpy, torch and the graders on a busy machine, at most


class GradingError(RuntimeError):
    """The graders themselves could not run (not the student's fault): one line and a log tail."""


class TestResult(NamedTuple):
    exercise: str  # its id
    name: str
    points: float
    score: float
    output: str  # feedback; "" when passed


def _ini(folder):
    path = folder / "pytest.ini"
    path.write_text("[pytest]\npython_files = grade_*.py\naddopts =\ntimeout_method = signal\n", encoding="utf-8")
    return path


def _read_events(path, offset):
    """New complete JSON lines of the results file from byte offset on; (events, new offset)."""
    if not path.exists():
        return [], offset
    with open(path, "rb") as file:
        file.seek(offset)
        data = file.read()
    complete = data[:data.rfind(b"\n") + 1]
    events = [json.loads(line) for line in complete.decode("utf-8").splitlines() if line.strip()]
    return events, offset + len(complete)


def _run_once(exercises, folder, timeout, seed, work):
    """One pytest child over ``exercises``. Returns (tests collected, {nodeid: (passed, output)},
    the nodeid that stopped the run or None, why)."""
    results_path = work / f"results-{time.monotonic_ns()}.jsonl"
    log_path = work / "pytest.log"
    command = [sys.executable, "-m", "pytest", "-q", "-c", str(_ini(work)), "--rootdir", str(GRADERS),
               "-p", "edubiped.grading.plugin", "-p", "no:cacheprovider", "--student-dir", str(folder),
               "--results-file", str(results_path), "--grade-seed", str(seed), f"--timeout={timeout:g}"]
    command += [str(GRADERS / f"grade_{exercise.stem}.py") for exercise in exercises]
    environment = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")  # no __pycache__ in the student's folder
    collected, results, current, offset = None, {}, None, 0
    with open(log_path, "ab") as log:
        child = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 cwd=work, env=environment)
        started, stopped, why = time.monotonic(), None, ""
        while True:
            finished = child.poll() is not None
            events, offset = _read_events(results_path, offset)
            for event in events:
                if event["event"] == "collected":
                    collected = event["tests"]
                elif event["event"] == "start":
                    current, started = event["nodeid"], time.monotonic()
                elif event["event"] == "result":
                    results[event["nodeid"]] = (event["passed"], event["output"])
                    current = None
            if finished:
                break
            limit = timeout + GRACE_SECONDS if current else STARTUP_SECONDS
            if time.monotonic() - started > limit:
                child.kill()
                child.wait()
                stopped = current
                why = (f"did not finish within {timeout:g} s and could not be interrupted (a loop inside compiled "
                       "code?), so the grader stopped it")
                break
            time.sleep(0.05)
    if stopped is None and current is not None and current not in results:
        stopped = current
        why = f"stopped the grading process (exit code {child.returncode}: sys.exit, os._exit or a crash?)"
    if collected is None:
        tail = log_path.read_text(encoding="utf-8", errors="replace")[-3000:]
        raise GradingError(f"the graders did not start (pytest exit code {child.returncode}); its log ends:\n{tail}")
    return collected, results, stopped, why


def grade(exercises, folder, timeout=10.0, seed=0):
    """Grade ``exercises`` (Exercise tuples) in the student's ``folder``; a list of TestResult in
    the exercises' order, one per grading test."""
    folder = pathlib.Path(folder).resolve()
    remaining = list(exercises)
    tests, outcome = {}, {}
    with tempfile.TemporaryDirectory(prefix="edubiped-grade-") as work:
        while remaining:
            collected, results, stopped, why = _run_once(remaining, folder, timeout, seed, pathlib.Path(work))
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
                       test["points"] if outcome[test["nodeid"]][0] else 0.0, outcome[test["nodeid"]][1])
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


def gradescope(results):
    """Gradescope's results.json: every grading test with its score and feedback, and the total."""
    tests = [{"name": f"{r.exercise} {BY_ID[r.exercise].title}: {r.name}", "number": r.exercise,
              "score": r.score, "max_score": r.points, "output": r.output} for r in results]
    return {"score": totals(results)[1][0], "tests": tests}
