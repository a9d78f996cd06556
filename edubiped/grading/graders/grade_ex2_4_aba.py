"""Exercise 2.4: aba against physics.reference.aba, and against CRBA and RNEA (H q̈ + C = τ); and
that it is ABA: its work grows linearly with the bodies, without H.

Building H from RNEA column by column (or with one's own CRBA) and solving H q̈ = τ - C gives the
same numbers; forbidding the package's CRBA does not stop it. test_linear counts, never times (a
timing fails on a loaded machine): on chains of 4, 12 and 36 bodies, the Python and C calls aba
makes must grow linearly (an RNEA per column of H grows with n²), and during aba no function named
rnea may run more than twice, none named crba at all, and no linear algebra on an nv x nv matrix.
"""
import numpy as np
import pytest

from edubiped.grading.check import GradeFailure, check, close
from edubiped.grading.models import chain, models, random_state
from physics import reference

EXERCISE = "2.4"


@pytest.mark.points(1)
def test_free_fall(student):
    """the pendulum released at rest falls at g, its hinge still"""
    model = reference.example_pendulum()
    q, zero = model.neutral_configuration(), np.zeros(model.nv)
    close(student.aba(model, q, zero, zero), reference.aba(model, q, zero, zero), "q̈ of the pendulum released at rest")


@pytest.mark.points(3)
def test_random(student, rng):
    """aba matches physics.reference.aba at random q, q̇, τ on random trees"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        tau = rng.normal(size=model.nv)
        close(student.aba(model, q, qd, tau), reference.aba(model, q, qd, tau), f"q̈ at random q, q̇, τ, {name}",
              atol=1e-7)


@pytest.mark.points(2)
def test_inverts_rnea(student, rng):
    """H q̈ + C = τ: ABA's q̈, put into CRBA and RNEA, gives back τ"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        tau = rng.normal(size=model.nv)
        qdd = np.asarray(student.aba(model, q, qd, tau), dtype=float)
        close(reference.crba(model, q) @ qdd + reference.rnea(model, q, qd, np.zeros(model.nv)), tau,
              f"H q̈ + C against τ, {name}", atol=1e-7)


@pytest.mark.points(1)
def test_external_forces(student, rng):
    """aba with random external forces f_ext (world coordinates)"""
    for name, model in models(rng):
        q, qd = random_state(model, rng)
        tau, f_ext = rng.normal(size=model.nv), rng.normal(size=(model.n_bodies, 6))
        close(student.aba(model, q, qd, tau, f_ext), reference.aba(model, q, qd, tau, f_ext),
              f"q̈ with random f_ext, {name}", atol=1e-7)


@pytest.mark.points(1)
def test_linear(student):
    """it is ABA: linear in the bodies, no H (no RNEA per column, no CRBA, no nv x nv solve), by call counts on chains"""
    rng = np.random.default_rng(24)  # fixed chains and states: the same on every seed
    counts = []
    for n_bodies in (4, 12, 36):
        model = chain(n_bodies)
        q, qd = random_state(model, rng)
        tau = rng.normal(size=model.nv)
        # the sandbox counts the calls and looks for linear algebra on a square matrix larger than
        # a body's 6 x 6 (H is nv x nv): sandbox.PROBES["square_linalg"]
        qdd, calls = student.counted("aba", model, q, qd, tau, probe="square_linalg")
        square = calls.probe if isinstance(calls.probe, list) and len(calls.probe) == 2 else None
        what = f"a chain of {n_bodies} bodies on a floating base (nv = {model.nv})"
        close(qdd, reference.aba(model, q, qd, tau), f"q̈ of {what}", atol=1e-7)
        # the package's compiled kernels count as their Python wrappers (a wrapper's call runs one kernel)
        rneas = max(calls.by_name.get("rnea", 0), calls.by_name.get("rnea_kernel", 0))
        check(calls.by_name.get("crba", 0) == 0, f"aba calls a crba on {what}: ABA finds q̈ without H (solving "
              "H q̈ = τ - C is the check, not ABA); write the three sweeps of the docstring")
        check(rneas <= 2, f"aba calls an rnea {rneas} "
              f"times on {what}: building H column by column from RNEA and solving is not ABA (it costs "
              "O(n²) and more); write the three sweeps of the docstring")
        if square is not None:
            raise GradeFailure(f"aba calls {square[0]} on a {square[1][0]} x {square[1][1]} matrix on "
                               f"{what}: ABA inverts only each body's D_i (at most 6 x 6), it never forms or solves "
                               "H; write the three sweeps of the docstring")
        counts.append((n_bodies, calls.total))
    (n1, c1), (n2, c2), (n3, c3) = counts
    first, second = (c2 - c1) / (n2 - n1), (c3 - c2) / (n3 - n2)
    check(second <= 1.5 * first + 50, f"aba's work does not grow linearly with the bodies: it made {c1:,}, {c2:,} and "
          f"{c3:,} Python and C calls on chains of {n1}, {n2} and {n3} bodies ({first:.0f} calls per body from "
          f"{n1} to {n2}, {second:.0f} from {n2} to {n3}); ABA is O(n): one pass per sweep, nothing per pair of "
          "bodies (no H, no RNEA per column)")




def _double_pendulum():
    """A double pendulum (two 1 kg links of 0.5 m, hinges about y) hung from a 1000 kg base that an
    external force holds up (the whole weight, through the base's origin: world coordinates)."""
    from physics.model import ModelBuilder

    builder = ModelBuilder()
    builder.add_root("base", mass=1000.0, inertia=np.eye(3) * 100.0, position=(0.0, 0.0, 2.0))
    for name, parent, joint in (("upper", "base", (0.0, 0.0, 0.0)), ("lower", "upper", (0.0, 0.0, -0.5))):
        builder.add_body(name, parent=parent, axes=[(0.0, 1.0, 0.0)], joint_names=[f"{name}_hinge"], mass=1.0,
                         com=(0.0, 0.0, -0.25), inertia=np.diag([0.02, 0.02, 0.001]), joint_position=joint)
    model = builder.build()
    f_ext = np.zeros((model.n_bodies, 6))
    f_ext[0, 5] = model.total_mass() * 9.81
    return model, f_ext


def plot(student, path):
    """(``edubiped grade --plot``) A double pendulum hung from a heavy base, released at rest at
    (0.8, 0.4) rad and stepped 2 s (semi-implicit Euler, 5 ms) with your aba's q̈ and with the
    reference's: both hinge angles against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model, f_ext = _double_pendulum()
    dt, steps = 0.005, 400

    def trajectory(aba):
        q, qd = model.neutral_configuration(), np.zeros(model.nv)
        q[7:9] = 0.8, 0.4
        rows = [q[7:9].copy()]
        for _ in range(steps):
            qdd = np.asarray(aba(model, q, qd, np.zeros(model.nv), f_ext), dtype=float).reshape(model.nv)
            X0 = reference.forward_kinematics(model, q, qd)[4]
            qd = qd + dt * qdd
            q = reference.integrate_positions(model, q, qd, X0, dt)
            rows.append(q[7:9].copy())
            if not np.all(np.isfinite(q)) or np.max(np.abs(q)) > 1e3:
                break
        return np.array(rows)

    theirs, mine = trajectory(reference.aba), trajectory(student.aba)
    figure, panels = plt.subplots(1, 2, figsize=(10, 4))
    for axes, column, label in zip(panels, (0, 1), ("upper hinge angle (rad)", "lower hinge angle (rad)")):
        axes.plot(np.arange(len(theirs)) * dt, theirs[:, column], label="reference aba", lw=2.5, alpha=0.6)
        axes.plot(np.arange(len(mine)) * dt, mine[:, column], "--", label="your aba")
        axes.set_xlabel("time (s)")
        axes.set_ylabel(label)
        axes.grid(alpha=0.3)
    panels[0].legend()
    figure.suptitle("Exercise 2.4: a double pendulum released at (0.8, 0.4) rad, stepped with each q̈ (5 ms)")
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return "a double pendulum stepped with your q̈ and the reference's: both hinge angles"
