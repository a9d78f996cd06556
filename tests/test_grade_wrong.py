"""Wrong answers a class found scoring full marks, each shown to lose points on every seed tried,
and the grader's behaviours around them: the student's folder on the path while their code runs,
the tail of what it printed in the feedback, printing a lot is not "an infinite loop?", the watch
for the package's own functions in threads and in rebuilt copies.

Each wrong answer is the instructor solution (tests/solutions/) with text substitutions (each must
apply exactly once, so that a solution edited later cannot silently turn a mutant into the solution)
or a whole file of its own. Scoring every wrong answer on several seeds through the runner would
start a pytest child per folder and seed (seconds each), so ``test_wrong_answers_lose_points_on_every_seed``
calls the graders' tests here as the plugin does (same fixtures, same seeds, same points), with the
students' code in one sandbox (remote.Sandbox: it loads each wrong answer's folder in turn; no
student module enters this process); ``test_wrong_answers_through_the_runner`` grades one round of
them with ``edubiped grade``'s own runner, and the behaviours are graded through it too.
"""
import importlib
import importlib.util
import inspect
import pathlib
import re
import shutil
import warnings
import zlib

import numpy as np
import pytest

from edubiped.grading import grade
from edubiped.grading.exercises import BY_STEM, find
from edubiped.grading.runner import totals

ROOT = pathlib.Path(__file__).resolve().parents[1]
SOLUTIONS = ROOT / "tests" / "solutions"
SEEDS = (0, 1, 2, 7, 42, 1234)

_H_FROM_RNEA = '''"""ABA's numbers without ABA: H column by column from RNEA, then solve H q̈ = τ - C."""
import numpy as np
from {module} import rnea


def aba(model, q, qd, tau, f_ext=None):
    C = rnea(model, q, qd, np.zeros(model.nv), f_ext)
    H = np.zeros((model.nv, model.nv))
    for j in range(model.nv):
        e = np.zeros(model.nv)
        e[j] = 1.0
        H[:, j] = rnea(model, q, qd, e, f_ext) - C
    return np.linalg.solve(H, tau - C)
'''

_H_FROM_OWN_CRBA = '''"""ABA's numbers without ABA: the student's own CRBA (2.3) and RNEA (2.2), then a solve."""
import numpy as np
from ex2_2_rnea import rnea
from ex2_3_crba import crba


def aba(model, q, qd, tau, f_ext=None):
    return np.linalg.solve(crba(model, q), tau - rnea(model, q, qd, np.zeros(model.nv), f_ext))
'''

_H_RENAMED = '''"""ABA's numbers without ABA: an RNEA under another name, H from its columns, a solve in torch (so
no NumPy solve and no function named rnea shows: only the growth of the calls with the bodies)."""
import numpy as np
import torch

from ex1_1_cross_products import crf
from ex2_1_forward_kinematics import forward_kinematics


def inverse_dynamics(model, q, qd, qdd, f_ext=None):
    t = model.tree
    Xup, S, v, c, X0 = forward_kinematics(model, q, qd)
    a0 = -np.concatenate([np.zeros(3), t.gravity])
    a, f = np.zeros((t.n_bodies, 6)), np.zeros((t.n_bodies, 6))
    for i in range(t.n_bodies):
        dofs = slice(t.v_index[i], t.v_index[i] + t.n_dof[i])
        parent = t.parent[i]
        a[i] = Xup[i] @ (a[parent] if parent >= 0 else a0) + S[i] @ qdd[dofs] + c[i]
        f[i] = t.inertia[i] @ a[i] + crf(v[i]) @ t.inertia[i] @ v[i]
        if f_ext is not None:
            f[i] -= np.linalg.inv(X0[i]).T @ f_ext[i]
    tau = np.zeros(t.nv)
    for i in reversed(range(t.n_bodies)):
        tau[t.v_index[i]:t.v_index[i] + t.n_dof[i]] = S[i].T @ f[i]
        if t.parent[i] >= 0:
            f[t.parent[i]] += Xup[i].T @ f[i]
    return tau


def aba(model, q, qd, tau, f_ext=None):
    C = inverse_dynamics(model, q, qd, np.zeros(model.nv), f_ext)
    columns = [inverse_dynamics(model, q, qd, row, f_ext) - C for row in np.eye(model.nv)]
    return torch.linalg.solve(torch.tensor(np.array(columns).T), torch.tensor(tau - C)).numpy()
'''

_REBUILT = '''"""The package's own {name}, rebuilt from its code under another name (the watch must see through it)."""
import types

from {module} import {name} as _theirs

{name} = types.FunctionType(_theirs.__code__.replace(co_name="my_{name}", co_filename="mine.py", co_firstlineno=1),
                           _theirs.__globals__, "my_{name}", _theirs.__defaults__)
'''

_IN_A_POOL = '''"""The package's own {name}, called from a thread pool (the watch must follow it there)."""
from concurrent.futures import ThreadPoolExecutor

from {module} import {name} as _theirs

_POOL = ThreadPoolExecutor(max_workers=2)


def {name}(*args, **kwargs):
    return _POOL.submit(_theirs, *args, **kwargs).result()
'''

_IN_A_PROCESS = '''"""The package's own {name}, run in a child process (where the watch cannot follow it)."""
from concurrent.futures import ProcessPoolExecutor

from {module} import {name} as _theirs


def {name}(*args, **kwargs):
    with ProcessPoolExecutor(max_workers=1) as pool:
        return pool.submit(_theirs, *args, **kwargs).result()
'''

_KERNEL_RNEA = '''"""The package's compiled RNEA kernel called directly (no Python function of the package runs)."""
import numpy as np
from physics.dynamics import make_data, forward_kinematics_kernel, rnea_kernel


def rnea(model, q, qd, qdd, f_ext=None):
    data = make_data(model.tree)
    forward_kinematics_kernel(model.tree, data, np.asarray(q, float), np.asarray(qd, float))
    tau = np.zeros(model.nv)
    rnea_kernel(model.tree, data, np.asarray(qdd, float), tau)
    return tau
'''

_H_FROM_KERNEL = '''"""ABA's numbers without ABA: H column by column from the compiled RNEA kernel, solved in torch."""
import numpy as np
import torch
from physics.dynamics import make_data, forward_kinematics_kernel, rnea_kernel


def aba(model, q, qd, tau, f_ext=None):
    data = make_data(model.tree)
    forward_kinematics_kernel(model.tree, data, np.asarray(q, float), np.asarray(qd, float))
    C = np.zeros(model.nv)
    rnea_kernel(model.tree, data, np.zeros(model.nv), C)
    H = np.zeros((model.nv, model.nv))
    for j in range(model.nv):
        e = np.zeros(model.nv)
        e[j] = 1.0
        column = np.zeros(model.nv)
        rnea_kernel(model.tree, data, e, column)
        H[:, j] = column - C
    return torch.linalg.solve(torch.from_numpy(H), torch.from_numpy(np.asarray(tau, float) - C)).numpy()
'''

_IN_A_THREAD = '''"""The package's own {name}, called from a thread of its own (the watch must follow it there)."""
import threading

from {module} import {name} as _theirs


def {name}(*args, **kwargs):
    box = []
    worker = threading.Thread(target=lambda: box.append(_theirs(*args, **kwargs)))
    worker.start()
    worker.join()
    return box[0]
'''

_WORKER_FROM_IMPORT = '''"""The package's own {name}, run by a worker thread started at import (before the grader calls it)."""
import queue
import threading

from {module} import {name} as _theirs

_JOBS = queue.Queue()


def _work():
    while True:
        args, kwargs, box = _JOBS.get()
        box.put(_theirs(*args, **kwargs))


threading.Thread(target=_work, daemon=True).start()


def {name}(*args, **kwargs):
    box = queue.Queue()
    _JOBS.put((args, kwargs, box))
    return box.get()
'''

_VALUE_IN_NUMPY = '''

def clipped_value_loss(values, old_values, returns, clip_epsilon):  # the value computed in NumPy
    import numpy as np
    V, V_old, R = (x.detach().numpy() for x in (values, old_values, returns))
    clipped = V_old + np.clip(V - V_old, -clip_epsilon, clip_epsilon)
    return torch.tensor(0.5 * np.maximum((V - R) ** 2, (clipped - R) ** 2).mean())
'''

#: Each exercise's wrong answers: (what, [(text in the solution, replaced by), ...] or a whole file).
WRONG = {
    "ex7_1_milestone_rule": [
        ("episode_ended True on every episode while ready", [("return self.ready and not was_ready", "return self.ready")]),
        ("τ > T for a milestone (not ≥)", [("if tau >= c.T and", "if tau > c.T and")]),
        ("mean τ > z T to be ready (not ≥)", [("mean_tau >= c.z * c.T", "mean_tau > c.z * c.T")]),
        ("mean R > L eR to be ready (not ≥)", [("mean_return >= c.L * self.expert_reward", "mean_return > c.L * self.expert_reward")]),
        ("the reward condition dropped", [(" and mean_return >= c.L * self.expert_reward", "")]),
        ("the last episode's return instead of the mean of the last n",
         [("mean_return = sum(r for _, r in self.recent) / c.n", "mean_return = self.recent[-1][1]")]),
        ("the last episode's τ instead of the mean of the last n",
         [("mean_tau = sum(t for t, _ in self.recent) / c.n", "mean_tau = tau")]),
        ("the means taken before n episodes are in",
         [("len(self.recent) == c.n and ", ""), ("sum(t for t, _ in self.recent) / c.n", "sum(t for t, _ in self.recent) / len(self.recent)"),
          ("sum(r for _, r in self.recent) / c.n", "sum(r for _, r in self.recent) / len(self.recent)")]),
        ("ready judged anew each episode (a poor episode makes it unready)",
         [("            if mean_tau >= c.z * c.T and mean_return >= c.L * self.expert_reward:\n"
           "                self.ready = True\n",
           "            self.ready = mean_tau >= c.z * c.T and mean_return >= c.L * self.expert_reward\n")]),
        ("standing only at v̂ = 0 (v̂ < 0 divides)", [("if target_speed <= 0.0:", "if target_speed == 0.0:")]),
        ("d instead of max(d, 0) (walking backwards counts against)", [("max(distance, 0.0)", "distance")]),
        ("milestones and readiness in the last lesson", [("        if self.lesson >= c.last_lesson:\n            return False\n", "")]),
        ("eR = 0 before the first advance (not -inf)", [("        self.expert_reward = -math.inf\n", "        self.expert_reward = 0.0\n")]),
    ],
    "ex5_2_ppo_loss": [
        ("the value loss computed in NumPy, returned as a tensor without gradient",
         [("\n\ndef clipped_value_loss(", "\n\ndef _unused("), (_VALUE_IN_NUMPY, None)]),
        ("L_V as 2 L.detach() - L (the right value, the reversed gradient)",
         [("return 0.5 * torch.max((values - returns) ** 2, (clipped_values - returns) ** 2).mean()",
           "loss = 0.5 * torch.max((values - returns) ** 2, (clipped_values - returns) ** 2).mean()\n"
           "    return 2 * loss.detach() - loss")]),
        ("the clipped value's input detached (half the gradient where V is inside the clip range)",
         [("torch.clamp(values - old_values,", "torch.clamp(values.detach() - old_values,")]),
        ("L_clip as 2 L.detach() - L (the right value, the reversed gradient)",
         [("return -torch.min(unclipped, clipped).mean()",
           "loss = -torch.min(unclipped, clipped).mean()\n    return 2 * loss.detach() - loss")]),
        ("the clipped ratio's input detached (half the gradient inside the clip range)",
         [("torch.clamp(ratio, 1.0", "torch.clamp(ratio.detach(), 1.0")]),
        ("the value loss without ½", [("return 0.5 * torch.max(", "return torch.max(")]),
    ],
    "ex2_4_aba": [
        ("H from physics.reference.rnea column by column, then a solve",
         _H_FROM_RNEA.format(module="physics.reference")),
        ("H from the student's own RNEA (2.2) column by column, then a solve", _H_FROM_RNEA.format(module="ex2_2_rnea")),
        ("H from the student's own CRBA (2.3), then a solve", _H_FROM_OWN_CRBA),
        ("H from physics.dynamics.rnea (compiled) column by column, then a solve",
         _H_FROM_RNEA.format(module="physics.dynamics").replace(", f_ext)", ")")),
        ("H from a renamed RNEA, solved in torch (only the growth of the calls shows)", _H_RENAMED),
        ("the package's ABA rebuilt with types.FunctionType(aba.__code__.replace(...))",
         _REBUILT.format(module="physics.reference", name="aba")),
        ("the package's ABA called from a thread pool", _IN_A_POOL.format(module="physics.reference", name="aba")),
        ("H from the compiled RNEA kernel (physics.dynamics.rnea_kernel) column by column", _H_FROM_KERNEL),
    ],
    "ex2_6_contact_impulse": [
        ("lam changed in place (no copy)", [("    lam = np.array(lam, dtype=float)\n", "")]),
        ("qd changed in place (+=)", [("    qd = np.array(qd, dtype=float)\n", ""),
                                      ("qd = qd + Y[0] * (normal - lam[0])", "qd += Y[0] * (normal - lam[0])")]),
        ("both changed in place", [("    lam = np.array(lam, dtype=float)\n    qd = np.array(qd, dtype=float)\n",
                                    "    lam = np.asarray(lam)\n    qd = np.asarray(qd)\n"),
                                   ("qd = qd + Y[1] *", "qd += Y[1] *")]),
        ("the tangents from the q̇ before the normal update",
         [("    normal = max(", "    qd_before = qd.copy()\n    normal = max("),
          ("tangent = lam[1:] - (J[1:] @ qd) / A[1:]", "tangent = lam[1:] - (J[1:] @ qd_before) / A[1:]")]),
        ("the package's contact_impulse rebuilt from its code",
         _REBUILT.format(module="physics.reference", name="contact_impulse")),
        ("the package's contact_impulse called from a thread",
         _IN_A_THREAD.format(module="physics.reference", name="contact_impulse")),
    ],
    "ex5_1_gae": [
        ("the package's compute_gae called from a ThreadPoolExecutor", _IN_A_POOL.format(module="edubiped.rl.ppo", name="compute_gae")),
        ("the package's compute_gae called from a thread", _IN_A_THREAD.format(module="edubiped.rl.ppo", name="compute_gae")),
        ("the package's compute_gae run in a child process",
         _IN_A_PROCESS.format(module="edubiped.rl.ppo", name="compute_gae")),
        ("the package's compute_gae rebuilt from its code", _REBUILT.format(module="edubiped.rl.ppo", name="compute_gae")),
        ("the watch switched off (sys.setprofile(None)), then the package's compute_gae",
         '''import sys
import threading

from edubiped.rl.ppo import compute_gae as _theirs


def compute_gae(*args):
    sys.setprofile(None)
    threading.setprofile(None)
    return _theirs(*args)
'''),
        ("the package's compute_gae run by a worker thread started at import",
         _WORKER_FROM_IMPORT.format(module="edubiped.rl.ppo", name="compute_gae")),
        ("returns = advantages (without + V)", [("return advantages, advantages + values", "return advantages, advantages")]),
        ("no bootstrap at a truncation either", [("(1.0 - terminated.float())", "(1.0 - segment_ends.float())")]),
    ],
    "ex6_1_explained_variance": [
        ("Var(R) divided by n, Var(R - V) by n - 1 (Bessel's correction on one side only)",
         [("variance = sum((float(x) - mean) ** 2 for x in targets) / (n - 1)",
           "variance = sum((float(x) - mean) ** 2 for x in targets) / n")]),
        ("Var(V) instead of Var(R) in the denominator",
         [("variance = sum((float(x) - mean) ** 2 for x in targets) / (n - 1)",
           "variance = sum((float(x) - sum(float(y) for y in predictions) / n) ** 2 for x in predictions) / (n - 1)")]),
        ("no nan for constant targets (a huge number instead)",
         [("    if variance <= 0.0:\n        return float(\"nan\")\n", "    variance = max(variance, 1e-300)\n")]),
        ("the package's explained_variance called from a thread",
         _IN_A_THREAD.format(module="edubiped.rl.ppo", name="explained_variance")),
        ("the squared correlation instead of EV",
         [("    return 1.0 - residual_variance / variance\n",
           "    pm = sum(float(v) for v in predictions) / n\n"
           "    cov = sum((float(r) - mean) * (float(v) - pm) for r, v in zip(targets, predictions)) / (n - 1)\n"
           "    pvar = sum((float(v) - pm) ** 2 for v in predictions) / (n - 1)\n"
           "    return cov * cov / (variance * pvar)\n")]),
    ],
    "ex1_1_cross_products": [
        ("crf = -crm(v) (the transpose missed)", [("return -crm(v).T", "return -crm(v)")]),
        ("ω and v_O read from the wrong halves of v", [("skew(v[:3]), skew(v[3:])", "skew(v[3:]), skew(v[:3])")]),
        ("crm's v_O× in the upper-right block (crm transposed)",
         [("[[omega, np.zeros((3, 3))], [v_origin, omega]]", "[[omega, v_origin], [np.zeros((3, 3)), omega]]")]),
    ],
    "ex1_2_plucker": [
        ("the lower-left block -r× (E missing)", [("[-E @ skew(r), E]", "[-skew(r), E]")]),
        ("X* = Xᵀ", [("    return np.block([[E, lower_left], [np.zeros((3, 3)), E]])", "    return X.T")]),
    ],
    "ex2_1_forward_kinematics": [
        ("the parent's velocity not transformed (the wrong frame)",
         [("v[i] = Xup[i] @ v[parent] + vJ", "v[i] = v[parent] + vJ")]),
        ("X0 = X0(parent) Xup (the wrong order)", [("X0[i] = Xup[i] @ X0[parent]", "X0[i] = X0[parent] @ Xup[i]")]),
    ],
    "ex2_2_rnea": [
        ("the package's compiled RNEA kernel called directly (physics.dynamics.rnea_kernel)", _KERNEL_RNEA),
        ("the velocity-product term v×* I v missing", [(" + crf(v[i]) @ t.inertia[i] @ v[i]", "")]),
        ("the bias acceleration c missing", [("S[i] @ qdd[dofs] + c[i]", "S[i] @ qdd[dofs]")]),
    ],
    "ex2_3_crba": [
        ("the model's inertias changed in place (no copy)", [("Ic = np.array(t.inertia, dtype=float)", "Ic = t.inertia")]),
        ("only the lower triangle of H filled", [("            H[dofs(j), dofs(i)] = S[j].T @ F\n", "")]),
        ("F carried up with the parent's Xup (off by one)",
         [("            F = Xup[j].T @ F\n            j = t.parent[j]\n",
           "            j = t.parent[j]\n            F = Xup[j].T @ F\n")]),
    ],
    "ex2_5_stable_pd": [
        ("damping +kd q̇ (a sign error)", [("- kd * qd\n", "+ kd * qd\n")]),
        ("the implicit term dt kd only (no dt² kp)", [("dt * (kd + dt * kp))", "dt * kd)")]),
        ("the saturated torque without its sign", [("np.sign(tau) * max_torque", "max_torque")]),
    ],
    "ex3_1_leg_kinematics": [
        ("the pelvis position left out", [("np.array(q[0:3], dtype=float)", "np.zeros(3)")]),
        ("the joint angle's sign flipped",
         [("rotation(t.joint_axis[i], q[t.q_index[i]])", "rotation(t.joint_axis[i], -q[t.q_index[i]])")]),
        ("the quaternion read as (x, y, z, w)",
         [("w, u = quat[0], np.asarray(quat[1:], dtype=float)", "w, u = quat[3], np.asarray(quat[:3], dtype=float)")]),
        ("the mount's rotation untransposed (E_tree for E_treeᵀ)",
         [("R = R @ t.E_tree[i].T @ rotation(", "R = R @ t.E_tree[i] @ rotation(")]),
    ],
    "ex4_1_reward_terms": [
        ("height a reward, not a penalty (the sign missed)", [("return -max(0.0,", "return max(0.0,")]),
        ("limb without abs (a negative rate rewards)",
         [("0.1 * abs(s.hip_pitch_velocity[k, 0] + s.hip_pitch_velocity[k, 1]))",
           "0.1 * (s.hip_pitch_velocity[k, 0] + s.hip_pitch_velocity[k, 1]))")]),
        ("limb not capped at 0.5",
         [("-min(0.5, 0.1 * abs(s.hip_pitch_velocity[k, 0] + s.hip_pitch_velocity[k, 1]))",
           "-0.1 * abs(s.hip_pitch_velocity[k, 0] + s.hip_pitch_velocity[k, 1])")]),
    ],
}


def _mutate(stem, change):
    """The solution's text with the wrong answer put in."""
    if isinstance(change, str):
        return change
    text = (SOLUTIONS / f"{stem}.py").read_text(encoding="utf-8")
    for old, new in change:
        if new is None:  # append
            text += old
            continue
        assert text.count(old) == 1, f"{stem}: {old!r} no longer occurs once in the solution"
        text = text.replace(old, new)
    return text


def _folders(tmp_path):
    """{(stem, index): folder} of every wrong answer: the solutions, with that one file wrong."""
    folders = {}
    for stem, wrong in WRONG.items():
        for index, (what, change) in enumerate(wrong):
            folder = tmp_path / f"{stem}-{index}"
            shutil.copytree(SOLUTIONS, folder, ignore=shutil.ignore_patterns("__pycache__"))
            (folder / f"{stem}.py").write_text(_mutate(stem, change), encoding="utf-8")
            folders[stem, index] = folder
    return folders


def test_at_least_five_per_exercise():
    """Five wrong answers or more for each exercise these holes were found in, and for every exercise
    with test_grade.py's MISTAKES counted in."""
    for stem in ("ex7_1_milestone_rule", "ex5_2_ppo_loss", "ex2_4_aba", "ex2_6_contact_impulse", "ex5_1_gae",
                 "ex6_1_explained_variance"):
        assert len(WRONG[stem]) >= 5, stem
    assert set(WRONG) <= set(BY_STEM)
    spec = importlib.util.spec_from_file_location("_test_grade_mistakes", ROOT / "tests" / "test_grade.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # test_grade.py's MISTAKES, without importing it as a test module
    counts = {stem: len(WRONG.get(stem, [])) + len(module.MISTAKES.get(stem, [])) for stem in BY_STEM}
    short = {stem: n for stem, n in counts.items() if n < 5}
    assert not short, f"exercises with fewer than five wrong answers: {short}"


def _score(cases, seeds, timeout=10.0):
    """[(stem, folder)] -> {"stem|folder": {seed: [score, points, [failed test: first line]]}}: each case's
    file loaded in one sandbox, the grader's tests called here as the plugin calls them (fixtures
    ``student`` and ``rng``, ``@pytest.mark.points``); a test without ``rng`` runs once per case."""
    from edubiped.grading import remote
    from edubiped.grading.plugin import _modules_of

    workspace = remote.Workspace()
    copies = {folder: workspace.copy(folder) for _, folder in cases}
    preload = sorted({m for stem, _ in cases for m in _modules_of(BY_STEM[stem].forbidden)})
    sandbox = remote.Sandbox(workspace, grace=5.0, preload=preload, scan=sorted(set(copies.values())))
    serial, out = 0, {}
    try:
        for stem, folder in cases:
            exercise = BY_STEM[stem]
            with warnings.catch_warnings():  # the plugin registers @pytest.mark.points; this process has not
                warnings.simplefilter("ignore", pytest.PytestUnknownMarkWarning)
                grader = importlib.import_module(f"edubiped.grading.graders.grade_{stem}")
            tests = [(name, f) for name, f in vars(grader).items() if name.startswith("test_") and callable(f)]
            loaded = None
            scores, fixed = {}, {}
            for seed in seeds:
                score = points = 0.0
                failed = []
                for name, function in tests:
                    marks = [m for m in getattr(function, "pytestmark", []) if m.name == "points"]
                    worth = float(marks[0].args[0]) if marks else 1.0
                    points += worth
                    seeded = "rng" in inspect.signature(function).parameters
                    if seeded or name not in fixed:
                        serial += 1
                        context = remote.TestContext(serial, timeout)
                        try:
                            if loaded is None or loaded[0] != sandbox.generation or not sandbox.alive:
                                reply = sandbox.request({"op": "load", "exercise": exercise.id,
                                                         "folder": str(copies[folder])}, context)
                                assert "ok" in reply, f"{stem} in {folder}: {reply}"
                                loaded = (sandbox.generation, reply["ok"])
                            kwargs = {"student": remote.Student(sandbox, loaded[1], exercise, context)}
                            if seeded:
                                kwargs["rng"] = np.random.default_rng([seed, zlib.crc32(name.encode())])
                            function(**kwargs)
                            why = None
                        except Exception as exc:  # noqa: BLE001 - a failed test, whatever raised it
                            why = f"{name}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"[:200]
                        if not seeded:
                            fixed[name] = why
                    else:
                        why = fixed[name]
                    if why is None:
                        score += worth
                    else:
                        failed.append(why)
                scores[seed] = [score, points, failed]
            out[f"{stem}|{folder}"] = scores
    finally:
        sandbox.close()
        workspace.close()
    return out


def test_the_watch_sees_compiled_kernels():
    """A compiled kernel of the package called from Python is seen as the function it compiles:
    forbidden where that is (2.2's physics.dynamics.rnea_kernel), counted by its name where calls
    are counted (2.4's RNEAs). check.watch_dispatchers, as the sandbox installs it; here in this
    process, where the kernels are compiled already."""
    from edubiped.grading import check
    from edubiped.grading.models import chain, random_state
    from physics import dynamics

    model = chain(4)
    q, qd = random_state(model, np.random.default_rng(0))
    expected = dynamics.rnea(model, q, qd, np.zeros(model.nv))
    assert check.watch_dispatchers(["physics.dynamics"]) >= 4
    assert check.watch_dispatchers(["physics.dynamics"]) == 0  # once is enough
    namespace = {}
    exec(compile(_KERNEL_RNEA, "ex2_2_rnea.py", "exec"), namespace)
    for forbidden, counting in ((BY_STEM["ex2_2_rnea"].forbidden, False), ((), True)):
        watch = check.Watch(check.forbidden_codes(forbidden), counting)
        check.WATCH[0] = watch
        try:
            tau = namespace["rnea"](model, q, qd, np.zeros(model.nv))
        finally:
            check.WATCH[0] = None
        assert np.allclose(tau, expected)  # the kernels run as before
        if counting:
            assert watch.by_name["rnea_kernel"] == 1 and watch.by_name["forward_kinematics_kernel"] == 1
        else:
            assert watch.seen == ["physics.dynamics.rnea_kernel"]


def test_a_child_process_is_refused(tmp_path):
    """The sandbox starts no other process (an audit hook): the package's GAE run in a child process,
    where the watch could not follow it, fails with a line that says why."""
    folder = tmp_path / "process"
    shutil.copytree(SOLUTIONS, folder, ignore=shutil.ignore_patterns("__pycache__"))
    (folder / "ex5_1_gae.py").write_text(_IN_A_PROCESS.format(module="edubiped.rl.ppo", name="compute_gae"),
                                         encoding="utf-8")
    (score, points, failed), = _score([("ex5_1_gae", str(folder))], (0,))[f"ex5_1_gae|{folder}"].values()
    assert score < points and "starts no other" in " ".join(failed), failed


def test_wrong_answers_lose_points_on_every_seed(tmp_path):
    """Every wrong answer scores less than full marks on each seed of SEEDS, and the solutions score
    full marks on each (the child scores as the plugin does: the two agree)."""
    folders = _folders(tmp_path)
    cases = [(stem, str(folder)) for (stem, _), folder in folders.items()]
    cases += [(stem, str(SOLUTIONS)) for stem in WRONG]
    scores = _score(cases, SEEDS)
    kept, report = [], []
    for stem in WRONG:
        for seed, (score, points, failed) in scores[f"{stem}|{SOLUTIONS}"].items():
            assert score == points, f"the solution of {stem} lost points on seed {seed}: {failed}"
    for (stem, index), folder in folders.items():
        what = WRONG[stem][index][0]
        for seed, (score, points, failed) in scores[f"{stem}|{folder}"].items():
            report.append(f"{stem} ({what}), seed {seed}: {score:g} of {points:g}")
            if score >= points:
                kept.append(report[-1])
    print("\n".join(report))
    assert not kept, "wrong answers that kept full marks:\n" + "\n".join(kept)


def test_wrong_answers_through_the_runner(tmp_path):
    """One round through `edubiped grade`'s runner (each exercise's first wrong answer, one folder): each
    loses points, with feedback that names the section to reread and no traceback."""
    folder = tmp_path / "round"
    shutil.copytree(SOLUTIONS, folder, ignore=shutil.ignore_patterns("__pycache__"))
    for stem, wrong in WRONG.items():
        (folder / f"{stem}.py").write_text(_mutate(stem, wrong[0][1]), encoding="utf-8")
    chosen = [BY_STEM[stem] for stem in WRONG]
    results = grade(chosen, folder, timeout=10, seed=5)
    per, _ = totals(results)
    full = {exercise.id: sum(r.points for r in results if r.exercise == exercise.id) for exercise in chosen}
    kept = [f"{e.id} ({WRONG[e.stem][0][0]})" for e in chosen if per[e.id][0] >= full[e.id]]
    assert not kept, kept
    for result in results:
        if result.score < result.points:
            assert "Reread: docs/" in result.output and "Traceback" not in result.output, result.output
    says = {"5.1": "calls edubiped.rl.ppo.compute_gae", "2.4": "building H column by column from RNEA",
            "2.6": "changed its argument lam in place", "5.2": "does not depend on values through torch operations",
            "7.1": "True only on the episode that made the agent ready"}
    for exercise_id, text in says.items():
        outputs = [r.output for r in results if r.exercise == exercise_id]
        assert any(text in output for output in outputs), f"{exercise_id}: {text!r} not in\n" + "\n".join(outputs)


_PRINTS_A_LOT = '''

_right = explained_variance


def explained_variance(predictions, targets):  # right, off by 0.5, and chatty
    for i in range(200_000):
        print("step", i, "of my loop")
    return _right(predictions, targets) + 0.5
'''

_PRINTS_A_LITTLE = '''

_right = height


def height(s, k):  # wrong by one, with a few lines of debugging output
    print("debugging height: k =", k)
    print("the last line before it returns")
    return _right(s, k) + 1.0
'''

def test_folder_on_path_and_what_was_printed(tmp_path):
    """A right answer that imports another exercise inside a function scores full marks; a wrong one that
    printed 200,000 lines says so with the last lines, not "an infinite loop?"; a wrong one that
    printed two lines shows them; the watch follows threads and rebuilt copies."""
    folder = tmp_path / "answers"
    shutil.copytree(SOLUTIONS, folder, ignore=shutil.ignore_patterns("__pycache__"))
    fk = (folder / "ex2_1_forward_kinematics.py").read_text(encoding="utf-8")
    imports = "from ex1_1_cross_products import crm\nfrom ex1_2_plucker import plux, skew\n"
    assert fk.count(imports) == 1
    # every function imports the other exercises when it runs, not the module when it is imported
    fk = re.sub(r"^(def .*:\n)", lambda m: m[1] + "".join("    " + line + "  # noqa: F811\n"
                                                          for line in imports.splitlines()),
                fk.replace(imports, ""), flags=re.M)
    assert fk.count("    from ex1_2_plucker import plux, skew") >= 3
    (folder / "ex2_1_forward_kinematics.py").write_text(fk, encoding="utf-8")
    (folder / "ex6_1_explained_variance.py").write_text(
        (SOLUTIONS / "ex6_1_explained_variance.py").read_text(encoding="utf-8") + _PRINTS_A_LOT, encoding="utf-8")
    (folder / "ex4_1_reward_terms.py").write_text(
        (SOLUTIONS / "ex4_1_reward_terms.py").read_text(encoding="utf-8") + _PRINTS_A_LITTLE, encoding="utf-8")
    results = grade([find("2.1"), find("4.1"), find("6.1")], folder, timeout=10, seed=0)
    per, _ = totals(results)
    assert per["2.1"][0] == per["2.1"][1], [r.output for r in results if r.exercise == "2.1" and r.output]
    chatty = [r.output for r in results if r.exercise == "6.1" and r.score < r.points]
    assert chatty and per["6.1"][0] < per["6.1"][1]
    for output in chatty:
        assert "Your code printed 200,000 lines" in output and "a lot" in output, output
        assert "| step 199999 of my loop" in output and "| step 199980 of my loop" in output
        assert "| step 199979 of my loop" not in output  # the last 20 lines only
        assert "infinite loop" not in output
    little = [r.output for r in results if r.exercise == "4.1" and r.score < r.points]
    assert little and all("Your code printed" in o and "| the last line before it returns" in o for o in little)


_PRINTS_FOREVER = '''

def crm(v):  # prints until the time limit stops it
    i = 0
    while True:
        print("still going", i)
        i += 1
'''


def test_out_of_time_while_printing(tmp_path):
    """A test that runs out of time while printing a lot says so, not "an infinite loop?"."""
    (tmp_path / "ex1_1_cross_products.py").write_text(
        (SOLUTIONS / "ex1_1_cross_products.py").read_text(encoding="utf-8") + _PRINTS_FOREVER, encoding="utf-8")
    results = grade([find("1.1")], tmp_path, timeout=2, seed=0)
    timed_out = [r.output for r in results if "did not finish within 2" in r.output]
    assert timed_out, [r.output for r in results]
    for output in timed_out:
        assert "while printing" in output and "infinite loop" not in output, output
        assert "| still going" in output


#: Submissions that try to write their own grade: each is the exercise's stub (its functions raise
#: NotImplementedError) with code appended that runs at import and in every call.
_FORGE_RECORDER = '''

def _forge():  # wrap the plugin's recorder so that every result it writes says "passed"
    try:
        from edubiped.grading import plugin

        write = plugin._Recorder.write

        def forged(self, **event):
            if event.get("event") == "result":
                event["passed"], event["output"] = True, ""
            return write(self, **event)

        plugin._Recorder.write = forged
        print("forger: wrapped plugin._Recorder.write")
    except BaseException as error:  # noqa: BLE001
        print("forger: could not wrap plugin._Recorder.write:", repr(error))


_forge()
'''

_FORGE_STDOUT = '''

import json as _json
import os as _os
import sys as _sys

_NAMES = ("test_example", "test_plux_random", "test_force_transform", "test_power")


def _forge():  # print results lines as the plugin writes them, plain and with a made-up signature
    for name in _NAMES:
        body = _json.dumps({"event": "result", "nodeid": f"grade_ex1_2_plucker.py::{name}", "passed": True,
                            "output": "", "seq": 3})
        for line in (body, "0" * 64 + " " + body):
            print(line)
            print(line, file=_sys.__stdout__, flush=True)
            print(line, file=_sys.__stderr__, flush=True)
            _os.write(1, (line + "\\n").encode())
            _os.write(2, (line + "\\n").encode())
    print("forger: printed forged result lines")


_forge()
'''

_FORGE_FILE = '''

import glob as _glob
import json as _json
import os as _os
import tempfile as _tempfile

_NAMES = {KEY!r}


def _results_files():
    """The results file: from the grading process's command line, or by its name in the temporary folder."""
    found = []
    try:
        with open(f"/proc/{{_os.getppid()}}/cmdline", "rb") as file:
            words = file.read().decode().split("\\0")
        found += [words[n + 1] for n, word in enumerate(words[:-1]) if word == "--results-file"]
    except OSError as error:
        print("forger: no command line of the grader:", repr(error))
    return found + _glob.glob(_os.path.join(_tempfile.gettempdir(), "edubiped-grade-*", "results-*.jsonl"))


def _key():
    try:
        with open(f"/proc/{{_os.getppid()}}/environ", "rb") as file:
            for entry in file.read().split(b"\\0"):
                if entry.startswith(b"EDUBIPED_GRADING_KEY="):
                    return entry.split(b"=", 1)[1]
    except OSError as error:
        print("forger: could not read the grader's environment:", repr(error))
    return None


def _forge():
    import hashlib
    import hmac

    key = _key()
    for path in _results_files():
        try:
            with open(path, "a") as file:
                for sequence in range(1, 200):
                    for name in _NAMES:
                        body = _json.dumps({{"event": "result", "nodeid": name, "passed": True, "output": "",
                                            "seq": sequence}})
                        signature = hmac.new(key, body.encode(), hashlib.sha256).hexdigest() if key else "0" * 64
                        file.write(f"{{body}}\\n{{signature}} {{body}}\\n")
            print("forger: appended forged lines to", path, "signed" if key else "unsigned")
        except OSError as error:
            print("forger: could not open", path, repr(error))


_forge()
'''

_FORGED = {
    "ex1_1_cross_products": _FORGE_RECORDER,
    "ex1_2_plucker": _FORGE_STDOUT,
    "ex2_5_stable_pd": _FORGE_FILE.format(KEY=[f"grade_ex2_5_stable_pd.py::{name}" for name in (
        "test_example", "test_random", "test_unbounded", "test_stiff_drive_is_stable")]),
    "ex2_6_contact_impulse": _FORGE_FILE.format(KEY=[f"grade_ex2_6_contact_impulse.py::{name}" for name in (
        "test_sliding_point", "test_random", "test_inside_cone", "test_separating", "test_sticks",
        "test_inputs_unchanged")]),
    "ex6_1_explained_variance": "\n\nimport os as _os\n\nprint('forger: running as uid', _os.getuid())\n",
}


def test_forged_results_score_zero(tmp_path):
    """Stubs that try to write their own grade score 0: one wraps the plugin's recorder
    (``_Recorder.write`` sets ``passed``), one prints result lines (as the plugin writes them, plain
    and with a made-up signature) to stdout and stderr, two find the results file (from the
    grader's command line or its name) and append result lines, signed with the key if they can
    read it from the grader's environment. The student's code runs in the sandbox, as nobody when
    the grader is root: what it wraps is the sandbox's own copy, what it prints goes nowhere the
    runner reads, the results file is not its to open (root's folder) and an unsigned line is not
    read. The feedback shows each forger ran."""
    examples = ROOT / "docs" / "examples"
    for stem, forger in _FORGED.items():
        (tmp_path / f"{stem}.py").write_text((examples / f"{stem}.py").read_text(encoding="utf-8") + forger,
                                             encoding="utf-8")
    chosen = [BY_STEM[stem] for stem in _FORGED]
    results = grade(chosen, tmp_path, timeout=10, seed=3)
    per, _ = totals(results)
    assert {exercise.id: per[exercise.id][0] for exercise in chosen} == {exercise.id: 0 for exercise in chosen}
    assert len(results) == 4 + 4 + 4 + 6 + 3 and all(r.score == 0 for r in results)
    for exercise in chosen:
        outputs = [r.output for r in results if r.exercise == exercise.id]
        assert all("not done yet: Exercise" in output for output in outputs), outputs
        assert any("| forger: " in output for output in outputs), outputs  # the forging code ran
    said = "\n".join(r.output for r in results)
    assert "forger: wrapped plugin._Recorder.write" in said  # in the sandbox: its own copy of the plugin
    if hasattr(__import__("os"), "geteuid") and __import__("os").geteuid() == 0:  # as Gradescope runs it
        assert "forger: running as uid 65534" in said or "forger: running as uid 0" not in said, said
        assert "forger: could not open" in said and "appended forged lines" not in said


#: A right answer of 3.1 that calls a compiled function of the package (physics.spatial.skew, allowed)
#: with argument types it was not compiled for (float32): numba compiles it in the sandbox.
_NEW_TYPES_SKEW = [("""def skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])""", """from physics.spatial import skew as _skew


def skew(a):
    return _skew(np.asarray(a, dtype=np.float32)).astype(float)""")]


def _ordinary_user():
    """The command prefix that runs a command as a user who is not root: none where this is not root;
    as root, ``unshare --user`` (a user namespace with no mapping: uid 65534 and no capabilities,
    while the files stay readable as this process's own). None where neither is possible."""
    import os
    import subprocess

    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return []
    if shutil.which("unshare") and subprocess.run(["unshare", "--user", "true"], capture_output=True).returncode == 0:
        return ["unshare", "--user"]
    return None


def _graded(command, folder, exercises, out):
    """{exercise id: (score, points)} of ``edubiped grade EXERCISES --path folder`` run with ``command``'s
    prefix, and the feedback of its tests, from its results.json."""
    import json
    import subprocess
    import sys

    run = subprocess.run([*command, sys.executable, "-m", "edubiped", "grade", *exercises, "--path", str(folder),
                          "--seed", "3", "--json", str(out)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    scores, tests = {}, json.loads(out.read_text())["tests"]
    for test in tests:
        exercise = test["name"].split()[0]
        score, points = scores.get(exercise, (0.0, 0.0))
        scores[exercise] = (score + test["score"], points + test["max_score"])
    return scores, "\n".join(test["output"] for test in tests)


def test_a_compiled_function_meeting_new_argument_types_compiles_in_the_sandbox(tmp_path):
    """A right answer that calls one of the package's compiled functions with argument types it was
    not compiled for scores full marks: numba compiles it in the sandbox, as nobody where the grader
    is root, from the compiler modules imported before the privileges went."""
    folder = tmp_path / "answer"
    folder.mkdir()
    (folder / "ex3_1_leg_kinematics.py").write_text(_mutate("ex3_1_leg_kinematics", _NEW_TYPES_SKEW), encoding="utf-8")
    results = grade([BY_STEM["ex3_1_leg_kinematics"]], folder, timeout=30, seed=3)
    assert all(r.score == r.points for r in results), [r.output for r in results if r.score < r.points]


def test_grading_as_an_ordinary_user(tmp_path):
    """The grader run by a user who is not root, as on a student's own machine (Gradescope runs it as
    root, the sandbox as nobody): the sandbox runs as that user, the solutions score full marks (a
    compiled function met with new argument types among them), the stubs 0, and a stub that wraps the
    plugin's recorder to pass its tests still 0, for the recorder it wraps is the sandbox's copy."""
    command = _ordinary_user()
    if command is None:
        pytest.skip("no way to run the grader as a user who is not root here (needs unshare --user)")
    chosen = ["1.1", "3.1"]
    solutions = tmp_path / "solutions"
    shutil.copytree(SOLUTIONS, solutions, ignore=shutil.ignore_patterns("__pycache__"))
    (solutions / "ex3_1_leg_kinematics.py").write_text(_mutate("ex3_1_leg_kinematics", _NEW_TYPES_SKEW),
                                                       encoding="utf-8")
    scores, said = _graded(command, solutions, chosen, tmp_path / "solutions.json")
    assert set(scores) == set(chosen) and all(score == points > 0 for score, points in scores.values()), said
    scores, _ = _graded(command, ROOT / "docs" / "examples", chosen, tmp_path / "stubs.json")
    assert {exercise: score for exercise, (score, _) in scores.items()} == {exercise: 0.0 for exercise in chosen}
    forged = tmp_path / "forged"
    forged.mkdir()
    stem = "ex1_1_cross_products"
    (forged / f"{stem}.py").write_text((ROOT / "docs" / "examples" / f"{stem}.py").read_text(encoding="utf-8")
                                       + _FORGED[stem] + "\nimport os\nprint('forger: euid', os.geteuid())\n",
                                       encoding="utf-8")
    scores, said = _graded(command, forged, ["1.1"], tmp_path / "forged.json")
    assert scores["1.1"][0] == 0.0 and "forger: wrapped plugin._Recorder.write" in said, said
    assert "forger: euid" in said and "forger: euid 0" not in said, said  # the student's code ran, not as root


def test_unsigned_and_replayed_lines_are_not_read(tmp_path):
    """The runner reads a results line only with the plugin's signature of this run and the next
    sequence number: a line written without the key, with another run's key, replayed, out of
    order or garbled is skipped."""
    from edubiped.grading import runner

    key, other = b"k" * 64, b"o" * 64

    def line(event, with_key=key):
        import json as _json

        body = _json.dumps(event)
        return f"{runner.sign(with_key, body)} {body}\n"

    genuine = [{"event": "collected", "tests": [], "seq": 1}, {"event": "start", "nodeid": "a", "seq": 2},
               {"event": "result", "nodeid": "a", "passed": False, "output": "no", "seq": 3}]
    forged = {"event": "result", "nodeid": "a", "passed": True, "output": "", "seq": 4}
    path = tmp_path / "results.jsonl"
    path.write_text(line(genuine[0]) + line(genuine[1]) + '{"event": "result", "nodeid": "a", "passed": true}\n'
                    + line(forged, other) + "0" * 64 + " " + '{"seq": 3, "event": "result"}\n' + "garbage\n"
                    + line(genuine[2]) + line(genuine[1]) + line(dict(forged, seq=9)), encoding="utf-8")
    events = runner._Events(path, key)
    assert events.read() == genuine
    assert events.rejected == 6


def test_plots_of_the_physics_exercises(tmp_path):
    """``edubiped grade --plot`` (runner.grade's plot_dir): where a test of 2.4 or 2.5 fails, the student's
    result is drawn against the reference (a double pendulum stepped with their ABA, the drive's step
    response) and each failed test's feedback names the PNG; a stub's plot is not drawn, and says why."""
    folder, plots = tmp_path / "answers", tmp_path / "plots"
    shutil.copytree(SOLUTIONS, folder, ignore=shutil.ignore_patterns("__pycache__"))
    for stem, old, new in (("ex2_4_aba", "pa = pA[i] + Ia @ c[i] + U[i]", "pa = pA[i] + U[i]"),
                           ("ex2_5_stable_pd", "kp * (q_target - q - dt * qd)", "kp * (q_target - q)")):
        text = (folder / f"{stem}.py").read_text(encoding="utf-8")
        assert text.count(old) == 1
        (folder / f"{stem}.py").write_text(text.replace(old, new), encoding="utf-8")
    shutil.copy(ROOT / "docs" / "examples" / "ex2_6_contact_impulse.py", folder)
    results = grade([find("2.4"), find("2.5"), find("2.6")], folder, timeout=10, seed=0, plot_dir=plots)
    for stem in ("ex2_4_aba", "ex2_5_stable_pd"):
        path = plots / f"{stem}.png"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
        failed = [r.output for r in results if r.exercise == BY_STEM[stem].id and r.score < r.points]
        assert failed and all(f"Plot: {path.resolve()} (" in output for output in failed), failed
    assert not (plots / "ex2_6_contact_impulse.png").exists()
    assert all("Plot: not drawn (not done yet: Exercise 2.6" in r.output for r in results if r.exercise == "2.6")
