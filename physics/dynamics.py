"""Kinematics and rigid-body dynamics of a kinematic tree: FK, RNEA, CRBA, ABA, energy, momentum.

Each algorithm is one short function in the style of Featherstone's spatial_v2, with the book's
names: ``Xup`` (parent-to-body Plücker transforms), ``S`` (motion subspace), ``vJ`` (joint
velocity), ``c`` (velocity-product acceleration), ``IA``/``pA`` (articulated inertia and bias force),
``U, d, u`` (ABA's intermediate terms; ``D`` is the book's ``d`` as a matrix, since a root joint has
6 DoF, and ``D_inv`` holds its inverse). Gravity enters as a
fictitious acceleration of the world, ``a_0 = -a_g``, so no body needs a gravity force.

The ``*_kernel`` functions are jitted and write into a ``Data`` workspace; ``rnea``, ``crba`` and
``aba`` below them are the NumPy-facing API, which check their inputs and return new arrays.
"""
from collections import namedtuple

import numpy as np
from numba import njit

from physics.model import FREE
from physics.spatial import (
    congruence_add, cross_force, cross_motion, mat6_vec, mat6T_vec, plucker,
    quaternion_to_rotation_into, rotation_about_axis_into,
)

#: Workspace and results of the algorithms for one copy of a model (Pinocchio's ``Data``).
#: Body quantities are in body coordinates unless the name says world.
Data = namedtuple(
    "Data",
    [
        "Xup", "R_world", "p_world", "v", "c", "a", "f", "IA", "pA", "U", "D_inv", "u",
        "Ic", "M", "S_world", "f_ext",
    ],
)


@njit(cache=True)
def make_data(tree):
    """Allocate a ``Data`` workspace for ``tree`` (all arrays zero)."""
    nb, nv = tree.n_bodies, tree.nv
    return Data(
        np.zeros((nb, 6, 6)), np.zeros((nb, 3, 3)), np.zeros((nb, 3)),
        np.zeros((nb, 6)), np.zeros((nb, 6)), np.zeros((nb, 6)), np.zeros((nb, 6)),
        np.zeros((nb, 6, 6)), np.zeros((nb, 6)), np.zeros((nb, 6, 6)), np.zeros((nb, 6, 6)),
        np.zeros((nb, 6)), np.zeros((nb, 6, 6)), np.zeros((nv, nv)), np.zeros((nv, 6)),
        np.zeros((nb, 6)),
    )


@njit(cache=True)
def _world_pose(data, i, p, E_up, r_up):
    """World pose of body i from its parent's: R_i = R_λ(i) E_upᵀ, p_i = p_λ(i) + R_λ(i) r_up."""
    for r in range(3):
        if p < 0:
            data.p_world[i, r] = r_up[r]
            for k in range(3):
                data.R_world[i, r, k] = E_up[k, r]
        else:
            s = data.p_world[p, r]
            for m in range(3):
                s += data.R_world[p, r, m] * r_up[m]
            data.p_world[i, r] = s
            for k in range(3):
                s = 0.0
                for m in range(3):
                    s += data.R_world[p, r, m] * E_up[k, m]
                data.R_world[i, r, k] = s


@njit(cache=True)
def forward_kinematics_kernel(tree, data, q, qd, world):
    """Joint transforms, body poses and velocities (Featherstone §4.4 and spatial_v2's ``jcalc``).

    For each body i with parent λ(i):
        Xup_i = XJ(q_i) Xtree_i,   v_i = Xup_i v_λ(i) + S_i q̇_i,   c_i = v_i × vJ_i
    and the world pose R_i = R_λ(i) E_up^T, p_i = p_λ(i) + R_λ(i) r_up (world-from-body rotation, origin).
    Also fills ``S_world``: each degree of freedom's motion column in world coordinates at the world
    origin, which the contact Jacobians are made of. ``world=False`` skips the world poses and
    columns: RNEA, CRBA and ABA need only Xup, v and c.
    """
    E_joint = np.empty((3, 3))
    R = np.empty((3, 3))
    r_joint = np.zeros(3)
    E_up = np.empty((3, 3))
    r_up = np.empty(3)
    vJ = np.empty(6)
    tmp = np.empty(6)
    for i in range(tree.n_bodies):
        qi, vi, nd = tree.q_index[i], tree.v_index[i], tree.n_dof[i]
        S = tree.S[i]  # constant in body coordinates for both joint types
        if tree.joint_type[i] == FREE:
            quaternion_to_rotation_into(q[qi + 3:qi + 7], R)
            for r in range(3):
                r_joint[r] = q[qi + r]
        else:
            rotation_about_axis_into(tree.joint_axis[i], q[qi], R)
            for r in range(3):
                r_joint[r] = 0.0
        for r in range(3):
            for k in range(3):
                E_joint[r, k] = R[k, r]
        # Xup = XJ Xtree, composed as (E, r) pairs: E = E_J E_T, r = r_T + E_T^T r_J.
        for r in range(3):
            for k in range(3):
                s = 0.0
                for m in range(3):
                    s += E_joint[r, m] * tree.E_tree[i, m, k]
                E_up[r, k] = s
            s = tree.r_tree[i, r]
            for m in range(3):
                s += tree.E_tree[i, m, r] * r_joint[m]
            r_up[r] = s
        plucker(E_up, r_up, data.Xup[i])
        p = tree.parent[i]
        if world:
            _world_pose(data, i, p, E_up, r_up)
        # Velocities: v_i = Xup v_parent + vJ, c_i = v_i × vJ (cJ = 0 for these joint types).
        for r in range(6):
            s = 0.0
            for k in range(nd):
                s += S[r, k] * qd[vi + k]
            vJ[r] = s
        if p < 0:
            for r in range(6):
                data.v[i, r] = vJ[r]
        else:
            mat6_vec(data.Xup[i], data.v[p], tmp)
            for r in range(6):
                data.v[i, r] = tmp[r] + vJ[r]
        cross_motion(data.v[i], vJ, data.c[i])
        if not world:
            continue
        # Motion columns in world coordinates: ω_w = R s_ω, v_O = R s_v + p × ω_w.
        Rw = data.R_world[i]
        pw = data.p_world[i]
        for k in range(nd):
            col = data.S_world[vi + k]
            for r in range(3):
                w = 0.0
                lin = 0.0
                for m in range(3):
                    w += Rw[r, m] * S[m, k]
                    lin += Rw[r, m] * S[m + 3, k]
                col[r] = w
                col[r + 3] = lin
            col[3] += pw[1] * col[2] - pw[2] * col[1]
            col[4] += pw[2] * col[0] - pw[0] * col[2]
            col[5] += pw[0] * col[1] - pw[1] * col[0]


@njit(cache=True)
def rnea_kernel(tree, data, qdd, tau):
    """Inverse dynamics, the recursive Newton-Euler algorithm (Featherstone Table 5.1, spatial_v2 ID).

        a_i = Xup_i a_λ(i) + S_i q̈_i + c_i,      a_0 = -a_g (gravity as a base acceleration)
        f_i = I_i a_i + v_i ×* I_i v_i - f_ext_i
        τ_i = S_i^T f_i,   f_λ(i) += Xup_i^T f_i      (from the leaves back to the root)

    Needs ``forward_kinematics_kernel`` first. tau (N m, N) is written; f_ext is ``data.f_ext``.
    """
    a_world = np.zeros(6)
    a_world[3:6] = -tree.gravity
    Iv = np.empty(6)
    tmp = np.empty(6)
    for i in range(tree.n_bodies):
        p, vi, nd = tree.parent[i], tree.v_index[i], tree.n_dof[i]
        mat6_vec(data.Xup[i], a_world if p < 0 else data.a[p], tmp)
        for r in range(6):
            s = tmp[r] + data.c[i, r]
            for k in range(nd):
                s += tree.S[i, r, k] * qdd[vi + k]
            data.a[i, r] = s
        if tree.mass[i] == 0.0:  # a massless link frame passes on only what is applied to it
            for r in range(6):
                data.f[i, r] = -data.f_ext[i, r]
            continue
        mat6_vec(tree.inertia[i], data.a[i], data.f[i])
        mat6_vec(tree.inertia[i], data.v[i], Iv)
        cross_force(data.v[i], Iv, tmp)
        for r in range(6):
            data.f[i, r] += tmp[r] - data.f_ext[i, r]
    for i in range(tree.n_bodies - 1, -1, -1):
        p, vi, nd = tree.parent[i], tree.v_index[i], tree.n_dof[i]
        for k in range(nd):
            s = 0.0
            for r in range(6):
                s += tree.S[i, r, k] * data.f[i, r]
            tau[vi + k] = s
        if p >= 0:
            mat6T_vec(data.Xup[i], data.f[i], tmp)
            for r in range(6):
                data.f[p, r] += tmp[r]


@njit(cache=True)
def crba_kernel(tree, data):
    """Joint-space inertia M(q), the composite-rigid-body algorithm (Featherstone Table 6.2).

        Ic_i = I_i + Σ_children Xup_j^T Ic_j Xup_j
        M_ii = S_i^T Ic_i S_i,  then F = Ic_i S_i carried to each ancestor j: M_ij = F^T S_j

    Needs ``forward_kinematics_kernel`` first; writes ``data.M`` (kg m², kg m, kg).
    """
    nv = tree.nv
    for i in range(tree.n_bodies):
        for r in range(6):
            for k in range(6):
                data.Ic[i, r, k] = tree.inertia[i, r, k]
    work = np.empty((4, 3, 3))
    for i in range(tree.n_bodies - 1, 0, -1):
        congruence_add(data.Xup[i], data.Ic[i], data.Ic[tree.parent[i]], work)
    for r in range(nv):
        for k in range(nv):
            data.M[r, k] = 0.0
    F = np.empty(6)
    tmp = np.empty(6)
    for i in range(tree.n_bodies):
        for k in range(tree.n_dof[i]):
            col = tree.v_index[i] + k
            mat6_vec(data.Ic[i], tree.S[i, :, k], F)
            j = i
            while j >= 0:
                for m in range(tree.n_dof[j]):
                    s = 0.0
                    for r in range(6):
                        s += F[r] * tree.S[j, r, m]
                    data.M[col, tree.v_index[j] + m] = s
                    data.M[tree.v_index[j] + m, col] = s
                if tree.parent[j] >= 0:
                    mat6T_vec(data.Xup[j], F, tmp)
                    for r in range(6):
                        F[r] = tmp[r]
                j = tree.parent[j]


@njit(cache=True)
def _invert_small(A, n, out):
    """out[:n, :n] = inverse of the symmetric positive definite A[:n, :n] (Gauss-Jordan, n <= 6)."""
    work = np.zeros((6, 12))
    for r in range(n):
        for k in range(n):
            work[r, k] = A[r, k]
        work[r, n + r] = 1.0
    for col in range(n):
        pivot = work[col, col]
        for k in range(2 * n):
            work[col, k] /= pivot
        for r in range(n):
            if r != col:
                factor = work[r, col]
                for k in range(2 * n):
                    work[r, k] -= factor * work[col, k]
    for r in range(n):
        for k in range(n):
            out[r, k] = work[r, n + k]


@njit(cache=True)
def aba_kernel(tree, data, tau, qdd):
    """Forward dynamics, the articulated-body algorithm (Featherstone Table 7.1, spatial_v2 FDab).

        pass 1 (root to leaves):  IA_i = I_i,  pA_i = v_i ×* I_i v_i - f_ext_i
        pass 2 (leaves to root):  U_i = IA_i S_i,  D_i = S_i^T U_i,  u_i = τ_i - S_i^T pA_i
                                  Ia = IA_i - U_i D_i^-1 U_i^T,  pa = pA_i + Ia c_i + U_i D_i^-1 u_i
                                  IA_λ(i) += Xup_i^T Ia Xup_i,  pA_λ(i) += Xup_i^T pa
        pass 3 (root to leaves):  a' = Xup_i a_λ(i) + c_i,  q̈_i = D_i^-1 (u_i - U_i^T a'),
                                  a_i = a' + S_i q̈_i

    O(NB) and never forms M. Needs ``forward_kinematics_kernel`` first; writes qdd.
    """
    tmp = np.empty(6)
    Iv = np.empty(6)
    Ia = np.empty((6, 6))
    pa = np.empty(6)
    Dinv_u = np.empty(6)
    work = np.empty((4, 3, 3))
    for i in range(tree.n_bodies):
        for r in range(6):
            for k in range(6):
                data.IA[i, r, k] = tree.inertia[i, r, k]
        if tree.mass[i] == 0.0:  # a massless link frame: no inertia, no velocity-product force
            for r in range(6):
                data.pA[i, r] = -data.f_ext[i, r]
            continue
        mat6_vec(tree.inertia[i], data.v[i], Iv)
        cross_force(data.v[i], Iv, data.pA[i])
        for r in range(6):
            data.pA[i, r] -= data.f_ext[i, r]
    D = np.empty((6, 6))
    for i in range(tree.n_bodies - 1, -1, -1):
        vi, nd, p = tree.v_index[i], tree.n_dof[i], tree.parent[i]
        U, Dinv, u = data.U[i], data.D_inv[i], data.u[i]
        if nd == 1:
            # Revolute: S = (axis; 0), so U = IA S uses IA's first three columns, d = Sᵀ U.
            axis = tree.joint_axis[i]
            for r in range(6):
                U[r, 0] = data.IA[i, r, 0] * axis[0] + data.IA[i, r, 1] * axis[1] + data.IA[i, r, 2] * axis[2]
            Dinv[0, 0] = 1.0 / (axis[0] * U[0, 0] + axis[1] * U[1, 0] + axis[2] * U[2, 0])
            u[0] = tau[vi] - (axis[0] * data.pA[i, 0] + axis[1] * data.pA[i, 1] + axis[2] * data.pA[i, 2])
        else:
            for r in range(6):
                for k in range(nd):
                    s = 0.0
                    for m in range(6):
                        s += data.IA[i, r, m] * tree.S[i, m, k]
                    U[r, k] = s
            for k in range(nd):
                for m in range(nd):
                    s = 0.0
                    for r in range(6):
                        s += tree.S[i, r, k] * U[r, m]
                    D[k, m] = s
                s = tau[vi + k]
                for r in range(6):
                    s -= tree.S[i, r, k] * data.pA[i, r]
                u[k] = s
            _invert_small(D, nd, Dinv)
        if p < 0:
            continue
        for k in range(nd):
            s = 0.0
            for m in range(nd):
                s += Dinv[k, m] * u[m]
            Dinv_u[k] = s
        if nd == 1:  # Ia = IA - U Uᵀ / d
            inverse_d = Dinv[0, 0]
            for r in range(6):
                scaled = U[r, 0] * inverse_d
                for c in range(6):
                    Ia[r, c] = data.IA[i, r, c] - scaled * U[c, 0]
        else:
            for r in range(6):
                for c in range(6):
                    s = data.IA[i, r, c]
                    for k in range(nd):
                        for m in range(nd):
                            s -= U[r, k] * Dinv[k, m] * U[c, m]
                    Ia[r, c] = s
        mat6_vec(Ia, data.c[i], pa)
        for r in range(6):
            s = pa[r] + data.pA[i, r]
            for k in range(nd):
                s += U[r, k] * Dinv_u[k]
            pa[r] = s
        congruence_add(data.Xup[i], Ia, data.IA[p], work)
        mat6T_vec(data.Xup[i], pa, tmp)
        for r in range(6):
            data.pA[p, r] += tmp[r]
    a_world = np.zeros(6)
    a_world[3:6] = -tree.gravity
    a_prime = np.empty(6)
    for i in range(tree.n_bodies):
        vi, nd, p = tree.v_index[i], tree.n_dof[i], tree.parent[i]
        mat6_vec(data.Xup[i], a_world if p < 0 else data.a[p], a_prime)
        for r in range(6):
            a_prime[r] += data.c[i, r]
        for k in range(nd):
            s = data.u[i, k]
            for r in range(6):
                s -= data.U[i, r, k] * a_prime[r]
            tmp[k] = s
        for k in range(nd):
            s = 0.0
            for m in range(nd):
                s += data.D_inv[i, k, m] * tmp[m]
            qdd[vi + k] = s
        for r in range(6):
            s = a_prime[r]
            for k in range(nd):
                s += tree.S[i, r, k] * qdd[vi + k]
            data.a[i, r] = s


@njit(cache=True)
def energy_kernel(tree, data):
    """(kinetic, potential) energy in J: T = Σ ½ v_iᵀ I_i v_i, V = -Σ m_i g·(p_i + R_i c_i)."""
    kinetic = 0.0
    potential = 0.0
    Iv = np.empty(6)
    for i in range(tree.n_bodies):
        mat6_vec(tree.inertia[i], data.v[i], Iv)
        for r in range(6):
            kinetic += 0.5 * data.v[i, r] * Iv[r]
        for r in range(3):
            com_world = data.p_world[i, r]
            for k in range(3):
                com_world += data.R_world[i, r, k] * tree.com[i, k]
            potential -= tree.mass[i] * tree.gravity[r] * com_world
    return kinetic, potential


@njit(cache=True)
def momentum_kernel(tree, data, out):
    """Spatial momentum of the whole tree in world coordinates about the world origin (n; l).

    h = Σ X_i^T (I_i v_i): the body momentum (n_b; l_b) is rotated to world (R n_b, R l_b) and its
    moment moved to the world origin, n += p_i × l.
    """
    h = np.empty(6)
    for r in range(6):
        out[r] = 0.0
    for i in range(tree.n_bodies):
        mat6_vec(tree.inertia[i], data.v[i], h)
        R = data.R_world[i]
        p = data.p_world[i]
        n = np.zeros(3)
        lin = np.zeros(3)
        for r in range(3):
            for k in range(3):
                n[r] += R[r, k] * h[k]
                lin[r] += R[r, k] * h[k + 3]
        out[0] += n[0] + p[1] * lin[2] - p[2] * lin[1]
        out[1] += n[1] + p[2] * lin[0] - p[0] * lin[2]
        out[2] += n[2] + p[0] * lin[1] - p[1] * lin[0]
        out[3] += lin[0]
        out[4] += lin[1]
        out[5] += lin[2]


# ---------------------------------------------------------------------------------------------
# NumPy-facing API: check the inputs, allocate a workspace, call the kernel, return new arrays.
# ---------------------------------------------------------------------------------------------
def _vector(model, value, size, name):
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},) for this model, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf")
    return array


def compute_kinematics(model, q, qd=None, world=True):
    """A ``Data`` with joint transforms and velocities, and (``world``) body poses, for (q, q̇)."""
    q = _vector(model, q, model.nq, "q")
    qd = np.zeros(model.nv) if qd is None else _vector(model, qd, model.nv, "qd")
    data = make_data(model.tree)
    forward_kinematics_kernel(model.tree, data, q, qd, world)
    return data


def rnea(model, q, qd, qdd):
    """Inverse dynamics τ = M(q) q̈ + C(q, q̇) with gravity, no contact, drives or limits."""
    data = compute_kinematics(model, q, qd, world=False)
    tau = np.zeros(model.nv)
    rnea_kernel(model.tree, data, _vector(model, qdd, model.nv, "qdd"), tau)
    return tau


def crba(model, q):
    """The joint-space inertia matrix M(q), symmetric positive definite (nv x nv)."""
    data = compute_kinematics(model, q, world=False)
    crba_kernel(model.tree, data)
    return data.M.copy()


def aba(model, q, qd, tau):
    """Forward dynamics q̈ = M^-1 (τ - C(q, q̇)) with gravity, no contact, drives or limits."""
    data = compute_kinematics(model, q, qd, world=False)
    qdd = np.zeros(model.nv)
    aba_kernel(model.tree, data, _vector(model, tau, model.nv, "tau"), qdd)
    return qdd


def energy(model, q, qd):
    """(kinetic, potential) energy in joules."""
    return energy_kernel(model.tree, compute_kinematics(model, q, qd))


def momentum(model, q, qd):
    """Spatial momentum (angular about the world origin; linear) in world coordinates."""
    out = np.zeros(6)
    momentum_kernel(model.tree, compute_kinematics(model, q, qd), out)
    return out


def body_poses(model, q):
    """World-from-body rotations (NB, 3, 3) and body origins (NB, 3) in metres."""
    data = compute_kinematics(model, q)
    return data.R_world.copy(), data.p_world.copy()


def shape_poses(model, q):
    """World rotations (S, 3, 3) and centres (S, 3) of every collision shape, for rendering."""
    R_body, p_body = body_poses(model, q)
    t = model.tree
    R = np.einsum("sij,sjk->sik", R_body[t.shape_body], t.shape_rotation)
    p = p_body[t.shape_body] + np.einsum("sij,sj->si", R_body[t.shape_body], t.shape_position)
    return R, p


def point_jacobian(model, q, body, point):
    """J_p (3, nv): the world velocity of a point fixed to ``body`` is J_p q̇.

    body: index or name; point: the point in the body's frame (m). Each column is the world
    velocity of the point for a unit rate of one degree of freedom, ω_j × p + v_O,j (zero for the
    DoFs that do not move the body). Example: for the root's linear DoFs (body-frame velocity) the
    columns 3-5 are the root's rotation R (world from body).
    """
    from physics.contact import point_jacobian_row

    body = model.body_index(body) if isinstance(body, str) else int(body)
    if not 0 <= body < model.n_bodies:
        raise ValueError(f"body index {body} out of range 0..{model.n_bodies - 1}")
    data = compute_kinematics(model, q)
    point = np.asarray(point, dtype=np.float64)
    if point.shape != (3,):
        raise ValueError(f"point must be 3 numbers (body frame, m), got shape {point.shape}")
    world_point = data.p_world[body] + data.R_world[body] @ point
    J = np.zeros((3, model.nv))
    for axis in range(3):
        point_jacobian_row(model.tree, data, body, world_point, np.eye(3)[axis], J[axis])
    return J


def point_velocity(model, q, qd, body, point):
    """World velocity (m/s) of a point fixed to ``body`` (given in the body frame): J_p(q) q̇."""
    return point_jacobian(model, q, body, point) @ _vector(model, qd, model.nv, "qd")
