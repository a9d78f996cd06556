"""The models and random inputs the graders share: the book's pendulum, random trees, the biped."""
import functools

import numpy as np

from physics.model import ModelBuilder
from physics.reference import example_pendulum


def random_inertia(rng, scale=0.1):
    """A random symmetric positive definite 3x3 rotational inertia (kg m²)."""
    A = rng.normal(size=(3, 3))
    return scale * (A @ A.T + 0.5 * np.eye(3))


def random_tree(rng, n_bodies=4, gravity=(0.0, 0.0, -9.81)):
    """A floating base and ``n_bodies`` bodies of 1-3 random unit axes each, random parents,
    masses, centres of mass and joint offsets: every branch of the algorithms is exercised."""
    builder = ModelBuilder(gravity=gravity)
    builder.add_root("root", mass=rng.uniform(1, 5), inertia=random_inertia(rng), com=rng.normal(size=3) * 0.05)
    names = ["root"]
    for i in range(n_bodies):
        n_axes = int(rng.integers(1, 4))
        axes = [a / np.linalg.norm(a) for a in rng.normal(size=(n_axes, 3))]
        builder.add_body(f"body{i}", parent=names[int(rng.integers(0, len(names)))], axes=axes,
                         joint_names=[f"body{i}_j{k}" for k in range(n_axes)], mass=rng.uniform(0.5, 3),
                         inertia=random_inertia(rng), com=rng.normal(size=3) * 0.1,
                         joint_position=rng.normal(size=3) * 0.3)
        names.append(f"body{i}")
    return builder.build()


def chain(n_bodies, seed=0):
    """A floating base and ``n_bodies`` bodies in one chain, each hung from the last by one unit axis
    (fixed masses and axes drawn from ``seed``): a tree whose depth is its size, where an O(n) and an
    O(n²) algorithm differ most."""
    rng = np.random.default_rng(seed)
    builder = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    builder.add_root("root", mass=2.0, inertia=random_inertia(rng), com=(0.0, 0.0, 0.0))
    parent = "root"
    for i in range(n_bodies):
        axis = rng.normal(size=3)
        builder.add_body(f"link{i}", parent=parent, axes=[axis / np.linalg.norm(axis)], joint_names=[f"link{i}_j"],
                         mass=1.0, inertia=random_inertia(rng), com=(0.0, 0.0, -0.05), joint_position=(0.0, 0.0, -0.1))
        parent = f"link{i}"
    return builder.build()


def random_state(model, rng):
    """(q, q̇): a random root pose (position, unit quaternion), joint angles in ±1.5 rad, velocities."""
    q = model.neutral_configuration()
    q[0:3] = rng.normal(size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(-1.5, 1.5, size=model.nq - 7)
    return q, rng.normal(size=model.nv)


def models(rng, count=3):
    """The pendulum, then ``count`` random trees: (name for a message, model)."""
    yield "the pendulum of physics.reference.example_pendulum()", example_pendulum()
    for n in range(count):
        model = random_tree(rng, n_bodies=int(rng.integers(2, 6)))
        yield f"random tree {n + 1} of {count} ({model.n_bodies} bodies, nv = {model.nv})", model


@functools.lru_cache(maxsize=1)
def biped():
    from edubiped.biped import build

    return build()


def rotation_matrix(rng):
    """A random proper rotation (3x3), from a random unit quaternion."""
    from physics.reference import quaternion_rotation

    quat = rng.normal(size=4)
    return quaternion_rotation(quat / np.linalg.norm(quat))
