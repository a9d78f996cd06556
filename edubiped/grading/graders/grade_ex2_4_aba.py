"""Exercise 2.4: aba against physics.reference.aba, and against CRBA and RNEA (H q̈ + C = τ); and
that it is ABA: its work grows linearly with the bodies, without H.

Building H from RNEA column by column (or with one's own CRBA) and solving H q̈ = τ - C gives the
same numbers; forbidding the package's CRBA does not stop it. test_linear counts, never times (a
timing fails on a loaded machine): on chains of 4, 12 and 36 bodies, the Python and C calls aba
makes must grow linearly (an RNEA per column of H grows with n²), and during aba no function named
rnea may run more than twice, none named crba at all, and no linear algebra on an nv x nv matrix.
"""
import os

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


class _Spy:
    """What aba called: functions named rnea or crba, and NumPy/SciPy linear algebra on a square
    matrix larger than a body's 6 x 6 (H is nv x nv)."""

    def __init__(self, nv):
        self.nv = nv
        self.square = None

    def __call__(self, frame):
        code = frame.f_code
        if self.square is None and f"{os.sep}linalg{os.sep}" in code.co_filename and code.co_argcount:
            first = frame.f_locals.get(code.co_varnames[0])
            if isinstance(first, np.ndarray) and first.ndim == 2 and first.shape[0] == first.shape[1] > 6:
                self.square = (code.co_name, first.shape)


@pytest.mark.points(1)
def test_linear(student):
    """it is ABA: linear in the bodies, no H (no RNEA per column, no CRBA, no nv x nv solve), by call counts on chains"""
    rng = np.random.default_rng(24)  # fixed chains and states: the same on every seed
    counts = []
    for n_bodies in (4, 12, 36):
        model = chain(n_bodies)
        q, qd = random_state(model, rng)
        tau = rng.normal(size=model.nv)
        spy = _Spy(model.nv)
        qdd, calls = student.counted("aba", model, q, qd, tau, spy=spy)
        what = f"a chain of {n_bodies} bodies on a floating base (nv = {model.nv})"
        close(qdd, reference.aba(model, q, qd, tau), f"q̈ of {what}", atol=1e-7)
        check(calls.by_name.get("crba", 0) == 0, f"aba calls a crba on {what}: ABA finds q̈ without H (solving "
              "H q̈ = τ - C is the check, not ABA); write the three sweeps of the docstring")
        check(calls.by_name.get("rnea", 0) <= 2, f"aba calls an rnea {calls.by_name['rnea'] if 'rnea' in calls.by_name else 0} "
              f"times on {what}: building H column by column from RNEA and solving is not ABA (it costs "
              "O(n²) and more); write the three sweeps of the docstring")
        if spy.square is not None:
            raise GradeFailure(f"aba calls {spy.square[0]} on a {spy.square[1][0]} x {spy.square[1][1]} matrix on "
                               f"{what}: ABA inverts only each body's D_i (at most 6 x 6), it never forms or solves "
                               "H; write the three sweeps of the docstring")
        counts.append((n_bodies, calls.total))
    (n1, c1), (n2, c2), (n3, c3) = counts
    first, second = (c2 - c1) / (n2 - n1), (c3 - c2) / (n3 - n2)
    check(second <= 1.5 * first + 50, f"aba's work does not grow linearly with the bodies: it made {c1:,}, {c2:,} and "
          f"{c3:,} Python and C calls on chains of {n1}, {n2} and {n3} bodies ({first:.0f} calls per body from "
          f"{n1} to {n2}, {second:.0f} from {n2} to {n3}); ABA is O(n): one pass per sweep, nothing per pair of "
          "bodies (no H, no RNEA per column)")
