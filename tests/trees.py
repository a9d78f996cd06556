"""Small models the physics tests share: a random tree and a pendulum."""
import numpy as np

from physics.model import ModelBuilder


def random_inertia(rng, scale=0.1):
    A = rng.normal(size=(3, 3))
    return scale * (A @ A.T + 0.5 * np.eye(3))


def random_tree(seed, n_bodies=6, gravity=(0.0, 0.0, -9.81)):
    """A floating base with n_bodies random bodies of 1-3 random axes each, random parents."""
    rng = np.random.default_rng(seed)
    builder = ModelBuilder(gravity=gravity)
    builder.add_root("root", mass=rng.uniform(1, 5), inertia=random_inertia(rng),
                     com=rng.normal(size=3) * 0.05)
    names = ["root"]
    for i in range(n_bodies):
        n_axes = int(rng.integers(1, 4))
        axes = [a / np.linalg.norm(a) for a in rng.normal(size=(n_axes, 3))]
        name = f"body{i}"
        builder.add_body(name, parent=names[int(rng.integers(0, len(names)))], axes=axes,
                         joint_names=[f"{name}_j{k}" for k in range(n_axes)],
                         mass=rng.uniform(0.5, 3), inertia=random_inertia(rng),
                         com=rng.normal(size=3) * 0.1, joint_position=rng.normal(size=3) * 0.3)
        names.append(name)
    return builder.build()


def random_state(model, rng):
    q = model.neutral_configuration()
    q[0:3] = rng.normal(size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(-1.5, 1.5, size=model.nq - 7)
    return q, rng.normal(size=model.nv)
