"""Invalid models raise a ModelError (a ValueError) naming the body or joint at fault."""
import numpy as np
import pytest

import physics
from edubiped.biped import build
from trees import random_tree


def builder_with_root():
    builder = physics.ModelBuilder()
    builder.add_root("base", mass=1.0, inertia=np.eye(3) * 0.01)
    return builder


def test_parent_must_exist_before_child():
    builder = builder_with_root()
    with pytest.raises(physics.ModelError, match="'leg'.*parent 'hip' is not defined"):
        builder.add_body("leg", parent="hip", axes=[(0, 1, 0)], joint_names=["knee"], mass=1.0,
                         inertia=np.eye(3) * 0.01)


def test_cycle_in_parent_array_is_refused():
    model = random_tree(0, 3)
    parent = model.tree.parent.copy()
    parent[1] = 3  # body 1 hangs from its own descendant
    with pytest.raises(physics.ModelError, match=f"body '{model.body_names[1]}'.*no cycles"):
        physics.Model(model.body_names, model.dof_names, model.tree._replace(parent=parent),
                      model.neutral_configuration())


def test_non_positive_mass():
    builder = builder_with_root()
    builder.add_body("leg", parent="base", axes=[(0, 1, 0)], joint_names=["knee"], mass=-2.0,
                     inertia=np.eye(3) * 0.01)
    with pytest.raises(physics.ModelError, match="'leg' has mass -2.0"):
        builder.build()


def test_inertia_not_positive_definite():
    builder = builder_with_root()
    builder.add_body("leg", parent="base", axes=[(0, 1, 0)], joint_names=["knee"], mass=1.0,
                     inertia=np.diag([0.01, -0.01, 0.01]))
    with pytest.raises(physics.ModelError, match="'leg'.*not positive definite"):
        builder.build()


def test_lower_limit_above_upper():
    builder = builder_with_root()
    builder.add_body("leg", parent="base", axes=[(0, 1, 0)], joint_names=["knee"], mass=1.0,
                     inertia=np.eye(3) * 0.01, lower=1.0, upper=-1.0)
    with pytest.raises(physics.ModelError, match="joint 'knee': lower limit 1.0 is above upper limit -1.0"):
        builder.build()


def test_wrong_state_length():
    model = build()
    with pytest.raises(ValueError, match=r"q must have shape \(21,\)"):
        physics.crba(model, np.zeros(20))


def test_model_is_read_only():
    model = build()
    with pytest.raises(ValueError):
        model.tree.mass[0] = 3.0


def test_biped_sizes_and_names():
    model = build()
    assert (model.nq, model.nv, model.nu) == (21, 20, 14)
    for name in ("pelvis", "torso", "thigh_left", "shin_left", "foot_left", "thigh_right", "shin_right",
                 "foot_right"):
        model.body_index(name)
    assert 40.0 <= model.total_mass() <= 80.0
    with pytest.raises(KeyError, match="bodies are: pelvis"):
        model.body_index("arm")
