"""Rigid-body dynamics identities, after Pinocchio's unittest/aba.cpp and crba.cpp and
RigidBodyDynamics.jl's test_mechanism_algorithms.jl."""
import numpy as np
import pytest

import physics
from edubiped.biped import build
from trees import random_state, random_tree

MODELS = {"biped": build, "tree0": lambda: random_tree(0), "tree1": lambda: random_tree(1, 9),
          "tree2": lambda: random_tree(2, 3)}


@pytest.fixture(params=sorted(MODELS))
def model(request):
    return MODELS[request.param]()


def relative_error(a, b):
    return np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b)))


def test_aba_matches_crba_and_rnea(model):
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, qd = random_state(model, rng)
        tau = rng.normal(size=model.nv) * 10
        M = physics.crba(model, q)
        C = physics.rnea(model, q, qd, np.zeros(model.nv))
        qdd = physics.aba(model, q, qd, tau)
        assert relative_error(qdd, np.linalg.solve(M, tau - C)) <= 1e-9
        assert relative_error(physics.rnea(model, q, qd, qdd), tau) <= 1e-9


def test_mass_matrix_symmetric_positive_definite_and_columns(model):
    rng = np.random.default_rng(3)
    q, qd = random_state(model, rng)
    M = physics.crba(model, q)
    assert np.allclose(M, M.T, atol=1e-12)
    assert np.linalg.eigvalsh(M).min() > 0.0
    # Column i of M is rnea(q, 0, e_i) - rnea(q, 0, 0) (Pinocchio crba.cpp).
    gravity_torque = physics.rnea(model, q, np.zeros(model.nv), np.zeros(model.nv))
    for i in range(model.nv):
        e = np.zeros(model.nv)
        e[i] = 1.0
        column = physics.rnea(model, q, np.zeros(model.nv), e) - gravity_torque
        assert relative_error(column, M[:, i]) <= 1e-9


def test_kinetic_energy_is_half_vT_M_v(model):
    rng = np.random.default_rng(5)
    q, qd = random_state(model, rng)
    kinetic, _ = physics.energy(model, q, qd)
    assert kinetic == pytest.approx(0.5 * qd @ physics.crba(model, q) @ qd, rel=1e-10)


def test_free_fall_of_the_root():
    """With every joint still, the tree falls at g: q̈ = (0, 0, 0, R^T g) for the root."""
    model = random_tree(4)
    q = model.neutral_configuration()
    qdd = physics.aba(model, q, np.zeros(model.nv), np.zeros(model.nv))
    # body-frame acceleration of the root origin for identity orientation; joints stay at rest
    # only if the tree is in free fall as one rigid body, which it is (no forces but gravity).
    assert np.allclose(qdd[6:], 0.0, atol=1e-9)
    assert np.allclose(qdd[3:6], model.tree.gravity, atol=1e-9)


def test_wrong_state_length_is_a_clear_error():
    model = random_tree(0)
    with pytest.raises(ValueError, match=r"q must have shape \(%d,\)" % model.nq):
        physics.aba(model, np.zeros(3), np.zeros(model.nv), np.zeros(model.nv))
    with pytest.raises(ValueError, match="tau must have shape"):
        physics.aba(model, model.neutral_configuration(), np.zeros(model.nv), np.zeros(2))
    with pytest.raises(ValueError, match="NaN"):
        physics.rnea(model, model.neutral_configuration(), np.full(model.nv, np.nan), np.zeros(model.nv))


def _passive_copy(model):
    """The same tree with its drives, damping and armature removed and no shapes."""
    t = model.tree
    zeros = np.zeros(t.nv)
    tree = t._replace(stiffness=zeros, damping_drive=zeros, max_torque=zeros, damping=zeros,
                      armature=zeros, shape_type=np.zeros(0, np.int64), has_limit=np.zeros(t.nv, bool),
                      actuated_dof=np.zeros(0, np.int64), nu=0)
    return physics.Model(model.body_names, model.dof_names, tree, model.neutral_configuration())


def _energy_drift(model, q0, v0, dt, seconds):
    scene = physics.make_scene(model, 1)
    scene.q[0], scene.v[0] = q0, v0
    e0 = sum(physics.energy(model, q0, v0))
    worst = 0.0
    for _ in range(int(round(seconds / dt / 50))):
        physics.step(model, scene, dt, 50)
        worst = max(worst, abs(sum(physics.energy(model, scene.q[0], scene.v[0])) - e0))
    assert scene.status[0] == physics.OK
    return worst, e0


def test_passive_tree_conserves_energy_better_with_smaller_steps():
    model = _passive_copy(random_tree(11, 5))
    rng = np.random.default_rng(0)
    q0, v0 = random_state(model, rng)
    coarse, e0 = _energy_drift(model, q0, v0, 2e-3, 1.0)
    fine, _ = _energy_drift(model, q0, v0, 5e-4, 1.0)
    scale = max(1.0, abs(e0))
    assert fine / scale < 0.02
    assert fine < 0.6 * coarse  # the drift shrinks with dt


def test_momentum_conserved_without_gravity():
    """Semi-implicit Euler is first order: the momentum drift shrinks in proportion to dt."""
    model = _passive_copy(random_tree(12, 5, gravity=(0.0, 0.0, 0.0)))
    q0, v0 = random_state(model, np.random.default_rng(1))
    h0 = physics.momentum(model, q0, v0)
    drift = []
    for dt in (1e-3, 2.5e-4):
        scene = physics.make_scene(model, 1)
        scene.q[0], scene.v[0] = q0, v0
        physics.step(model, scene, dt, int(round(0.5 / dt)))
        drift.append(np.max(np.abs(physics.momentum(model, scene.q[0], scene.v[0]) - h0)))
    assert drift[1] < 0.35 * drift[0]
    assert drift[1] <= 5e-3 * np.max(np.abs(h0))


def test_point_jacobian_matches_finite_differences(model):
    """J_p q̇ equals the rate of the point's world position along a small step of the motion."""
    rng = np.random.default_rng(9)
    q, qd = random_state(model, rng)
    body = model.n_bodies - 1
    point = np.array([0.05, -0.02, 0.1])

    def world_point(q):
        R, p = physics.body_poses(model, q)
        return p[body] + R[body] @ point

    # Move q along q̇ for a tiny time h, integrating as the simulator does.
    from physics.spatial import quaternion_integrate
    h = 1e-6
    q_next = q.copy()
    R_root = physics.body_poses(model, q)[0][0]
    q_next[0:3] += h * R_root @ qd[3:6]
    quaternion_integrate(q[3:7], qd[0:3], h, q_next[3:7])
    q_next[7:] += h * qd[6:]
    numeric = (world_point(q_next) - world_point(q)) / h
    assert np.allclose(physics.point_velocity(model, q, qd, body, point), numeric, rtol=1e-4, atol=1e-4)
