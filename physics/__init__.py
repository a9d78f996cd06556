"""physics: a readable reduced-coordinate articulated-body solver in NumPy and Numba.

Knows nothing of reinforcement learning or of any particular character. Spatial vectors are
stored (angular; linear), as in Featherstone's book; docs/notation.md lists every symbol.

    model = builder.build()                 # read-only Model (physics.model)
    qdd = physics.aba(model, q, qd, tau)    # forward dynamics (no contact)
    tau = physics.rnea(model, q, qd, qdd)   # inverse dynamics
    M = physics.crba(model, q)              # joint-space inertia
    scene = physics.make_scene(model, 8)    # 8 copies with contact, limits, drives
    physics.step(model, scene, dt, n_substeps)
"""
from physics.dynamics import (
    Data, aba, body_poses, compute_kinematics, crba, energy, make_data, momentum, point_jacobian,
    point_velocity, rnea, shape_poses,
)
from physics.model import BOX, CAPSULE, FREE, REVOLUTE, SPHERE, Model, ModelBuilder, ModelError
from physics.simulate import BLEW_UP, OK, Scene, make_scene, reset_copy, step

__all__ = [
    "BLEW_UP", "BOX", "CAPSULE", "Data", "FREE", "Model", "ModelBuilder", "ModelError", "OK",
    "REVOLUTE", "SPHERE", "Scene", "aba", "body_poses", "compute_kinematics", "crba", "energy",
    "make_data", "make_scene", "momentum", "point_jacobian", "point_velocity", "reset_copy", "rnea",
    "shape_poses", "step",
]
