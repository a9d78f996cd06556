"""Instructor solution of Exercise 3.1 (forward kinematics of a leg), written out in full."""
import numpy as np


def skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def rotation(axis, angle):
    A = skew(axis)
    return np.eye(3) + np.sin(angle) * A + (1.0 - np.cos(angle)) * A @ A


def quaternion_rotation(quat):
    w, u = quat[0], np.asarray(quat[1:], dtype=float)
    return (w * w - u @ u) * np.eye(3) + 2.0 * np.outer(u, u) + 2.0 * w * skew(u)


def foot_pose(model, q, foot="foot_left"):
    t = model.tree
    chain = [model.body_index(foot)]
    while t.parent[chain[-1]] >= 0:
        chain.append(t.parent[chain[-1]])
    root = chain.pop()
    R, p = quaternion_rotation(q[t.q_index[root] + 3:t.q_index[root] + 7]), np.array(q[0:3], dtype=float)
    for i in reversed(chain):
        p = p + R @ t.r_tree[i]
        R = R @ t.E_tree[i].T @ rotation(t.joint_axis[i], q[t.q_index[i]])
    return R, p
