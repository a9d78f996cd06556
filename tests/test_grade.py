"""The graders grade: untouched stubs score 0, the instructor solutions full marks, plausible wrong
answers lose points, broken files cost points without crashing or hanging the grader, and
`edubiped grade --json` writes valid Gradescope JSON.

The solutions (tests/solutions/) are written out in full; each wrong answer below is a solution with
one plausible mistake put in by a text substitution (the test checks the substitution applies, so a
solution edited later cannot silently turn a mutant into the solution itself). Grading runs pytest in
a child process per call, so the calls are batched: one run for the stubs, one for the solutions,
one per round of wrong answers (round r holds each exercise's r-th mistake), one for broken files.
"""
import json
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

from edubiped.grading import EXERCISES, grade, gradescope
from edubiped.grading import runner
from edubiped.grading.exercises import BY_STEM, find
from edubiped.grading.runner import totals

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples"
SOLUTIONS = ROOT / "tests" / "solutions"
GRADERS = ROOT / "edubiped" / "grading" / "graders"

#: Each exercise's plausible mistakes: (what, text in the solution, replaced by).
MISTAKES = {
    "ex1_1_cross_products": [
        ("crm's lower-left block ω× instead of v_O×", "[v_origin, omega]]", "[omega, omega]]"),
        ("crf = +crm(v)ᵀ (a sign error)", "return -crm(v).T", "return crm(v).T"),
    ],
    "ex1_2_plucker": [
        ("the lower-left block +E r× (a sign error)", "[-E @ skew(r), E]", "[E @ skew(r), E]"),
        ("r× E instead of E r× (the wrong frame)", "[-E @ skew(r), E]", "[-skew(r) @ E, E]"),
        ("X* = X⁻¹ instead of X⁻ᵀ (transposed)", "[[E, lower_left], [np.zeros((3, 3)), E]]",
         "[[E, np.zeros((3, 3))], [lower_left, E]]"),
    ],
    "ex2_1_forward_kinematics": [
        ("XJ from R instead of Rᵀ (a transposed rotation)", "plux(rotation(axis, q[qi]).T, np.zeros(3))",
         "plux(rotation(axis, q[qi]), np.zeros(3))"),
        ("Xup = X_tree XJ (the wrong order)", "Xup[i] = XJ @ t.X_tree[i]", "Xup[i] = t.X_tree[i] @ XJ"),
        ("c = vJ × v (a sign error)", "c[i] = crm(v[i]) @ vJ", "c[i] = crm(vJ) @ v[i]"),
    ],
    "ex2_2_rnea": [
        ("gravity as +a_g (a sign error)", "a0 = -np.concatenate", "a0 = np.concatenate"),
        ("f_ext carried with X0⁻¹ instead of X0⁻ᵀ", "np.linalg.inv(X0[i]).T @ f_ext[i]", "np.linalg.inv(X0[i]) @ f_ext[i]"),
        ("forces passed up with Xup instead of Xupᵀ", "f[t.parent[i]] += Xup[i].T @ f[i]", "f[t.parent[i]] += Xup[i] @ f[i]"),
    ],
    "ex2_3_crba": [
        ("composite inertia Xup Ic Xupᵀ (transposed)", "Xup[i].T @ Ic[i] @ Xup[i]", "Xup[i] @ Ic[i] @ Xup[i].T"),
        ("F carried up with Xup instead of Xupᵀ", "F = Xup[j].T @ F", "F = Xup[j] @ F"),
    ],
    "ex2_4_aba": [
        ("the rigid inertia passed up (no U D⁻¹ Uᵀ)", "Ia = IA[i] - U[i] @ D_inv[i] @ U[i].T", "Ia = IA[i]"),
        ("pa without Ia c", "pa = pA[i] + Ia @ c[i] + U[i]", "pa = pA[i] + U[i]"),
    ],
    "ex2_5_stable_pd": [
        ("the explicit PD (no - dt q̇ in the spring)", "kp * (q_target - q - dt * qd)", "kp * (q_target - q)"),
        ("saturation ignored", "saturated = (max_torque > 0.0) & (np.abs(tau) > max_torque)",
         "saturated = np.zeros(np.shape(tau), dtype=bool)"),
    ],
    "ex2_6_contact_impulse": [
        ("a square friction pyramid instead of the disc",
         "    size = np.linalg.norm(tangent)\n    if size > mu * normal:\n"
         "        tangent = tangent * (mu * normal / size) if size > 0.0 else np.zeros(2)\n",
         "    tangent = np.clip(tangent, -mu * normal, mu * normal)\n"),
        ("a contact that pulls (no max(0, ...))", "normal = max(0.0, lam[0] + (b_n - J[0] @ qd) / A[0])",
         "normal = lam[0] + (b_n - J[0] @ qd) / A[0]"),
    ],
    "ex3_1_leg_kinematics": [
        ("rotations composed in the wrong order", "R = R @ t.E_tree[i].T @ rotation(t.joint_axis[i], q[t.q_index[i]])",
         "R = rotation(t.joint_axis[i], q[t.q_index[i]]) @ R @ t.E_tree[i].T"),
        ("the joint offset not rotated into the world (the wrong frame)", "p = p + R @ t.r_tree[i]",
         "p = p + t.r_tree[i]"),
    ],
    "ex4_1_reward_terms": [
        ("height not divided by the threshold", "s.pelvis_height[k]) / s.height_threshold", "s.pelvis_height[k])"),
        ("limb with the difference of the hip rates", "s.hip_pitch_velocity[k, 0] + s.hip_pitch_velocity[k, 1]",
         "s.hip_pitch_velocity[k, 0] - s.hip_pitch_velocity[k, 1]"),
    ],
    "ex5_1_gae": [
        ("off by one: the segment end read one step early", "continues[t] * running", "continues[t - 1] * running"),
        ("bootstrapping through a termination", "(1.0 - terminated.float())", "1.0"),
    ],
    "ex5_2_ppo_loss": [
        ("max instead of min (optimistic)", "-torch.min(unclipped, clipped)", "-torch.max(unclipped, clipped)"),
        ("the value loss not clipped", "torch.max((values - returns) ** 2, (clipped_values - returns) ** 2)",
         "(values - returns) ** 2"),
    ],
    "ex6_1_explained_variance": [
        ("Var(R - V) / Var(R) without the 1 -", "return 1.0 - residual_variance / variance",
         "return residual_variance / variance"),
        ("mean squared error instead of the residuals' variance", "(x - residual_mean) ** 2", "x ** 2"),
    ],
    "ex7_1_milestone_rule": [
        ("ready at τ ≥ T instead of z T", "mean_tau >= c.z * c.T", "mean_tau >= c.T"),
        ("milestones counted past k", "if tau >= c.T and self.milestones < c.k:", "if tau >= c.T:"),
        ("the scale not capped at k milestones", "min(milestones, k) / k", "milestones / k"),
    ],
}
ROUNDS = max(len(mistakes) for mistakes in MISTAKES.values())


def _per_exercise(results):
    return totals(results)[0]


@pytest.fixture(scope="module")
def solution_results():
    return grade(EXERCISES, SOLUTIONS, timeout=10, seed=1)


def test_every_exercise_has_its_files():
    """Each exercise of the table has its stub, solution and grader; docs/examples holds nothing else."""
    assert len(EXERCISES) >= 12
    for exercise in EXERCISES:
        for folder, name in ((EXAMPLES, f"{exercise.stem}.py"), (SOLUTIONS, f"{exercise.stem}.py"),
                             (GRADERS, f"grade_{exercise.stem}.py")):
            assert (folder / name).is_file(), f"{exercise.id}: {folder / name} is missing"
    assert {p.stem for p in EXAMPLES.glob("*.py")} == set(BY_STEM)
    assert set(MISTAKES) == set(BY_STEM), "every exercise needs at least one wrong answer"


def test_stubs_say_what_to_do():
    """Each stub's docstring opens with its exercise, cites its chapter, and every function it asks
    for raises NotImplementedError("Exercise N.M: ...")."""
    for exercise in EXERCISES:
        text = (EXAMPLES / f"{exercise.stem}.py").read_text(encoding="utf-8")
        assert text.startswith(f'"""Exercise {exercise.id}: '), exercise.stem
        assert f"docs/{exercise.chapter}" in text, f"{exercise.stem} does not cite docs/{exercise.chapter}"
        assert f"edubiped grade {exercise.id}" in text
        messages = re.findall(r'raise NotImplementedError\("([^"]*)"\)', text)
        assert messages and all(m.startswith(f"Exercise {exercise.id}: ") for m in messages), exercise.stem


def test_cited_sections_exist():
    """Every section an exercise sends a student back to is a heading of its chapter."""
    for exercise in EXERCISES:
        headings = [line.lstrip("#").strip() for line in (ROOT / "docs" / exercise.chapter).read_text(
            encoding="utf-8").splitlines() if line.startswith("#")]
        for part in exercise.section.split("; "):
            title = re.sub(r"\s*\(.*\)$", "", part)
            title = re.sub(r"^§(\d+) ", r"\1. ", title)
            assert any(h.startswith(title) for h in headings), f"{exercise.id}: no heading {title!r} in {exercise.chapter}"


def test_course_map_and_examples_readme_list_every_exercise():
    readme = (EXAMPLES / "README.md").read_text(encoding="utf-8")
    course_map = (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    for exercise in EXERCISES:
        assert f"[{exercise.stem}.py]" in readme, f"docs/examples/README.md does not list {exercise.stem}.py"
        assert f"examples/{exercise.stem}.py" in course_map, f"docs/README.md does not list {exercise.stem}.py"


def test_documented_points_are_the_graders(solution_results):
    """docs/examples/README.md's points per exercise and both pages' total are what the graders award."""
    per = _per_exercise(solution_results)
    readme = (EXAMPLES / "README.md").read_text(encoding="utf-8")
    for exercise in EXERCISES:
        row = re.search(rf"^\| {re.escape(exercise.id)} \|.*\| (\d+) \|$", readme, re.M)
        assert row and float(row[1]) == per[exercise.id][1], f"{exercise.id}: README says {row and row[1]}"
    total = f"0 of {sum(points for _, points in per.values()):g}"
    assert total in readme and total in (ROOT / "docs" / "README.md").read_text(encoding="utf-8")


def test_find():
    assert find("2.4") == find("ex2_4_aba.py") == find("aba") == BY_STEM["ex2_4_aba"]
    with pytest.raises(KeyError, match="valid: 1.1"):
        find("nope")


def test_untouched_stubs_score_zero_and_json_is_gradescope(tmp_path):
    """`edubiped grade` (no --path, outside the clone: the clone's docs/examples/ by default): every
    exercise 0, a table, and a valid results.json."""
    out = tmp_path / "results.json"
    run = subprocess.run([sys.executable, "-m", "edubiped", "grade", "--json", str(out), "--seed", "0"],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert f"in {EXAMPLES} " in run.stdout
    data = json.loads(out.read_text(encoding="utf-8"))
    assert set(data) == {"score", "tests"} and data["score"] == 0
    full = sum(test["max_score"] for test in data["tests"])
    assert f"total: 0 of {full:g} points over {len(EXERCISES)} exercises" in run.stdout
    for exercise in EXERCISES:
        assert re.search(rf"^{re.escape(exercise.id)}\s+.*\s0 of \d+$", run.stdout, re.M), exercise.id
        assert f"{exercise.id} {exercise.title}: not started (not done yet: Exercise {exercise.id}:" in run.stdout
    for test in data["tests"]:  # Gradescope's autograder specification
        assert isinstance(test["name"], str) and isinstance(test["output"], str)
        assert isinstance(test["score"], (int, float)) and isinstance(test["max_score"], (int, float))
        assert test["score"] == 0 < test["max_score"]
        assert "Reread: docs/" in test["output"]


def test_solutions_score_full_marks(solution_results):
    per = _per_exercise(solution_results)
    assert set(per) == {exercise.id for exercise in EXERCISES}
    failed = [f"{r.exercise} {r.name}: {r.output}" for r in solution_results if r.score < r.points]
    assert not failed, "\n".join(failed)
    data = gradescope(solution_results)
    assert data["score"] == sum(test["max_score"] for test in data["tests"]) > 0
    json.dumps(data)


@pytest.mark.parametrize("round_", range(ROUNDS))
def test_wrong_answers_lose_points(tmp_path, round_, solution_results):
    """Round r: every exercise's r-th mistake, all in one folder; each costs its exercise points."""
    shutil.copytree(SOLUTIONS, tmp_path, dirs_exist_ok=True, ignore=shutil.ignore_patterns("__pycache__"))
    mutated = {}
    for stem, mistakes in MISTAKES.items():
        if round_ < len(mistakes):
            what, old, new = mistakes[round_]
            path = tmp_path / f"{stem}.py"
            text = path.read_text(encoding="utf-8")
            assert text.count(old) == 1, f"{stem}: the mistake {what!r} no longer applies to the solution"
            path.write_text(text.replace(old, new), encoding="utf-8")
            mutated[BY_STEM[stem].id] = what
    results = grade([find(i) for i in mutated], tmp_path, timeout=10, seed=round_)
    per, full = _per_exercise(results), _per_exercise(solution_results)
    kept = [f"{i} ({what}): {per[i][0]:g} of {per[i][1]:g}" for i, what in mutated.items() if per[i][0] >= full[i][0]]
    assert not kept, "wrong answers that kept full marks:\n" + "\n".join(kept)
    for result in results:
        if result.score < result.points:
            assert "Reread: docs/" in result.output and "Traceback" not in result.output


BROKEN = {
    "ex1_1_cross_products": "import numpy as np\n\ndef crm(v)\n    return np.zeros((6, 6))\n",
    "ex1_2_plucker": "import numpy_but_misspelled\n",
    "ex2_2_rnea": "from physics.reference import rnea  # the package's own answer\n",
    "ex2_3_crba": "import numpy as np\n\ndef crba(model, q):\n    return np.full((model.nv, model.nv), np.nan)\n",
    "ex2_4_aba": "import os\n\ndef aba(model, q, qd, tau, f_ext=None):\n    os._exit(3)\n",
    "ex2_5_stable_pd": "import numpy as np\n\ndef stable_pd_torque(kp, kd, q, qd, q_target, dt, max_torque):\n"
                       "    return np.zeros(3), np.zeros(3)\n",
    "ex3_1_leg_kinematics": "import physics\n\ndef foot_pose(model, q, foot='foot_left'):\n"
                            "    R, p = physics.body_poses(model, q)\n    i = model.body_index(foot)\n    return R[i], p[i]\n",
    "ex5_1_gae": "import sys\nsys.exit(2)\n",
    "ex5_2_ppo_loss": "def clipped_surrogate_loss(log_probs, old_log_probs, advantages, clip_epsilon):\n    return 0.5\n\n"
                      "def clipped_value_loss(values, old_values, returns, clip_epsilon):\n    return 0.5\n",
}
#: Files that never finish: each is stopped at the time limit, however short, so a short limit
#: keeps the test quick without a verdict a loaded machine could flip.
LOOPS = {
    # sum() over a range runs in C without checking for signals: a loop the time limit cannot interrupt
    "ex2_6_contact_impulse": "def contact_impulse(lam, J, Y, A, b_n, qd, mu):\n    return sum(range(10 ** 15))\n",
    "ex4_1_reward_terms": "while True:\n    pass\n",
    "ex6_1_explained_variance": "def explained_variance(predictions, targets):\n    while True:\n        pass\n",
}
LOOP_SECONDS = 2.0
#: What each broken file's feedback must say (on at least one of its tests).
BROKEN_SAYS = {
    "1.1": "SyntaxError at line 3", "1.2": "could not import ex1_2_plucker.py: ModuleNotFoundError",
    "2.2": "calls physics.reference.rnea, the package's own answer", "2.3": "non-finite value",
    "2.4": "stopped the process that runs your code (exit code 3", "2.5": "expected shape (2,), got shape (3,)",
    "3.1": "calls physics.dynamics.body_poses", "5.1": "could not import ex5_1_gae.py: SystemExit",
    "5.2": "must return a scalar torch tensor",
}
LOOPS_SAY = {"2.6": "could not be interrupted",
             "4.1": f"importing ex4_1_reward_terms.py did not finish within {LOOP_SECONDS:g}",
             "6.1": f"did not finish within {LOOP_SECONDS:g}"}


def _grade_broken(folder, broken, says, solution_results, timeout):
    """Grade ``broken`` files with 7.1's solution after them: each broken exercise scores 0 and its
    feedback says ``says[id]``, without a traceback, and 7.1 keeps its full marks."""
    shutil.copy(SOLUTIONS / "ex7_1_milestone_rule.py", folder)
    for stem, text in broken.items():
        (folder / f"{stem}.py").write_text(text, encoding="utf-8")
    results = grade(EXERCISES, folder, timeout=timeout, seed=0)
    per, full = _per_exercise(results), _per_exercise(solution_results)
    assert per["7.1"] == full["7.1"], "a sound exercise after the broken ones lost points"
    for exercise_id, say in says.items():
        assert per[exercise_id][0] == 0, f"{exercise_id}: {per[exercise_id]}"
        outputs = [r.output for r in results if r.exercise == exercise_id]
        assert any(say in output for output in outputs), f"{exercise_id}: {say!r} not in\n" + "\n".join(outputs)
        assert all("Traceback" not in output for output in outputs), \
            f"{exercise_id}: a traceback in its feedback:\n" + "\n".join(o for o in outputs if "Traceback" in o)
    return results, per, full


def test_broken_files_cost_points_without_crashing(tmp_path, solution_results):
    """Syntax and import errors, the package's own answer, NaN, a wrong shape or type, a crash and
    sys.exit at import: each costs its exercise's points with its reason, and the exercise graded
    after them all (7.1's solution) keeps its full marks. Under the grader's own time limit: the
    package's answer (3.1) runs compiled code, which on a loaded machine can outlast a short one."""
    results, per, full = _grade_broken(tmp_path, BROKEN, BROKEN_SAYS, solution_results, timeout=10.0)
    assert per["2.1"] == (0, full["2.1"][1])  # no file at all
    assert "no file ex2_1_forward_kinematics.py" in next(r.output for r in results if r.exercise == "2.1")


def test_loops_cost_their_points_and_the_next_exercise_still_runs(tmp_path, monkeypatch, solution_results):
    """A Python loop, a loop in C code and a loop at import are each stopped at the time limit and
    cost their exercise's points; the exercise after them (7.1's solution) keeps its full marks."""
    monkeypatch.setattr(runner, "GRACE_SECONDS", 1.0)
    _grade_broken(tmp_path, LOOPS, LOOPS_SAY, solution_results, timeout=LOOP_SECONDS)
