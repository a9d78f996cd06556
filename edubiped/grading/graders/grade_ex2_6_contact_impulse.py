"""Exercise 2.6: contact_impulse against physics.reference.contact_impulse; inside the cone; no
pulling; the inputs left as they were (the other tests pass copies: test_inputs_unchanged passes
the grader's own arrays and compares them afterwards)."""
import numpy as np
import pytest

from edubiped.grading.check import check, close
from physics import reference

EXERCISE = "2.6"


def _contact(rng, nv=5):
    """Random rows J (3, nv), an SPD M̃, Y = M̃⁻¹ Jᵀ by rows and A = diag(J Yᵀ)."""
    B = rng.normal(size=(nv, nv))
    M = B @ B.T + nv * np.eye(nv)
    J = rng.normal(size=(3, nv))
    Y = np.linalg.solve(M, J.T).T
    return J, Y, np.sum(J * Y, axis=1) * (1.0 + 1e-6) + 1e-12


def _pair(got):
    check(isinstance(got, (tuple, list)) and len(got) == 2,
          f"contact_impulse must return (lam, qd), got {type(got).__name__}")
    return got


@pytest.mark.points(1)
def test_sliding_point(student):
    """a 1 kg point sinking at 1 m/s and sliding at 3 m/s stops in z, friction saturated"""
    args = (np.zeros(3), np.eye(3), np.eye(3), np.ones(3), 0.0, np.array([-1.0, 3.0, 0.0]), 0.5)
    lam, qd = _pair(student.contact_impulse(*args))
    expected = reference.contact_impulse(*args)
    close(lam, expected[0], "λ for the sliding point (μ = 0.5)")
    close(qd, expected[1], "q̇ after the sliding point's update")


@pytest.mark.points(3)
def test_random(student, rng):
    """random contacts, warm starts, velocities and friction against the reference"""
    for n in range(10):
        J, Y, A = _contact(rng)
        lam0 = np.array([rng.uniform(0, 2), *rng.normal(size=2) * 0.3])
        qd, b_n, mu = rng.normal(size=5), rng.normal() * 0.1, rng.uniform(0.2, 1.5)
        expected = reference.contact_impulse(lam0, J, Y, A, b_n, qd, mu)
        lam, qd_new = _pair(student.contact_impulse(lam0, J, Y, A, b_n, qd, mu))
        what = f"random contact {n + 1} of 10 (μ = {mu:.2f}, b_n = {b_n:.3f}, warm start λ = {np.round(lam0, 3)})"
        close(lam, expected[0], f"λ, {what}")
        close(qd_new, expected[1], f"q̇, {what}")


@pytest.mark.points(1)
def test_inside_cone(student, rng):
    """the impulse stays in the friction cone: λ_n ≥ 0 and |λ_t| ≤ μ λ_n"""
    for n in range(10):
        J, Y, A = _contact(rng)
        mu = rng.uniform(0.1, 1.0)
        lam, _ = _pair(student.contact_impulse(np.zeros(3), J, Y, A, 0.0, rng.normal(size=5) * 3, mu))
        lam = np.asarray(lam, dtype=float)
        check(lam[0] >= 0.0, f"λ_n = {lam[0]:.4g} < 0: a contact pushes, never pulls (random contact {n + 1})")
        tangent = np.linalg.norm(lam[1:])
        check(tangent <= mu * lam[0] * (1 + 1e-9) + 1e-12,
              f"|λ_t| = {tangent:.4g} > μ λ_n = {mu * lam[0]:.4g}: outside the friction cone (random contact {n + 1})")


@pytest.mark.points(1)
def test_separating(student):
    """a point moving away from the ground gets no impulse and keeps its velocity"""
    qd = np.array([1.0, 3.0, -2.0])
    lam, qd_new = _pair(student.contact_impulse(np.zeros(3), np.eye(3), np.eye(3), np.ones(3), 0.0, qd, 0.8))
    close(lam, np.zeros(3), "λ of a point leaving the ground at 1 m/s")
    close(qd_new, qd, "q̇ of a point leaving the ground (unchanged)")


@pytest.mark.points(1)
def test_sticks(student):
    """with enough friction a sliding point stops sliding"""
    lam, qd_new = _pair(student.contact_impulse(np.zeros(3), np.eye(3), np.eye(3), np.ones(3), 0.0,
                                                np.array([-2.0, 0.3, -0.4]), 1.0))
    close(qd_new, np.zeros(3), "q̇ of a point sinking at 2 m/s sliding at 0.5 m/s, μ = 1 (sticks)")


@pytest.mark.points(1)
def test_inputs_unchanged(student):
    """the inputs are left as they were (a new lam and qd are returned, lam and qd passed are not changed)"""
    rng = np.random.default_rng(26)  # fixed contacts: the same on every seed
    cases = [("the sliding point", (np.zeros(3), np.eye(3), np.eye(3), np.ones(3), 0.0, np.array([-1.0, 3.0, 0.0]), 0.5)),
             ("the sticking point", (np.array([0.5, 0.1, -0.1]), np.eye(3), np.eye(3), np.ones(3), 0.0,
                                     np.array([-2.0, 0.3, -0.4]), 1.0))]
    for n in range(3):
        J, Y, A = _contact(rng)
        cases.append((f"fixed random contact {n + 1} of 3", (np.array([rng.uniform(0.5, 2), *rng.normal(size=2) * 0.3]),
                                                             J, Y, A, 0.05, rng.normal(size=5) - [2, 0, 0, 0, 0], 0.8)))
    for what, args in cases:
        expected = reference.contact_impulse(*[a.copy() if isinstance(a, np.ndarray) else a for a in args])
        lam, qd = _pair(student.unchanged("contact_impulse", *args))
        close(lam, expected[0], f"λ, {what}")
        close(qd, expected[1], f"q̇, {what}")


def plot(student, path):
    """(``edubiped grade --plot``) 40 fixed random contacts (μ = 0.6, from rest, sliding points
    pressed into the ground): your impulses and the reference's against the friction cone, |λ_t|
    against λ_n (the cone's edge is |λ_t| = μ λ_n), and λ_t / (μ λ_n) (the cone is the unit disc)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(62)
    mu, theirs, mine = 0.6, [], []
    for _ in range(40):
        J, Y, A = _contact(rng)
        qd = rng.normal(size=5) * 2
        args = (np.zeros(3), J, Y, A, 0.0, qd, mu)
        theirs.append(reference.contact_impulse(*args)[0])
        mine.append(np.asarray(_pair(student.contact_impulse(*args))[0], dtype=float).reshape(3))
    theirs, mine = np.array(theirs), np.array(mine)
    figure, (edge, disc) = plt.subplots(1, 2, figsize=(10, 4.5))
    top = max(float(np.nanmax(np.r_[theirs[:, 0], mine[:, 0], [1e-9]])), 1e-9)
    edge.plot([0, top], [0, mu * top], color="grey", lw=1, label="cone edge |λ_t| = μ λ_n")
    edge.scatter(theirs[:, 0], np.linalg.norm(theirs[:, 1:], axis=1), s=60, alpha=0.5, label="reference")
    edge.scatter(mine[:, 0], np.linalg.norm(mine[:, 1:], axis=1), marker="x", label="yours")
    edge.set_xlabel("λ_n (N s)")
    edge.set_ylabel("|λ_t| (N s)")
    edge.legend()
    angle = np.linspace(0, 2 * np.pi, 200)
    disc.plot(np.cos(angle), np.sin(angle), color="grey", lw=1)
    styles = ((theirs, dict(s=60, alpha=0.5, label="reference")), (mine, dict(marker="x", label="yours")))
    for impulses, style in styles:
        pressed = impulses[:, 0] > 1e-9
        scaled = impulses[pressed, 1:] / (mu * impulses[pressed, :1])
        disc.scatter(scaled[:, 0], scaled[:, 1], **style)
    disc.set_aspect("equal")
    disc.set_xlabel("λ_t1 / (μ λ_n)")
    disc.set_ylabel("λ_t2 / (μ λ_n)")
    disc.legend(loc="upper right")
    for axes in (edge, disc):
        axes.grid(alpha=0.3)
    figure.suptitle("Exercise 2.6: 40 contacts' impulses against the friction cone (μ = 0.6)")
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return "your impulses and the reference's against the friction cone"
