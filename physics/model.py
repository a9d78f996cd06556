"""The read-only ``Model`` of a kinematic tree, and the ``ModelBuilder`` that makes one.

A model is a tree of bodies, numbered so that a parent comes before its children
(``parent[i] < i``, ``-1`` for the world), after Featherstone's ``NB, parent, jtype, Xtree, I``.
Each body hangs from its parent by one joint:

* ``FREE``: the floating base, 7 position coordinates (x, y, z, qw, qx, qy, qz: world position and
  unit quaternion) and 6 velocity coordinates (ω; v), the body's spatial velocity in its own
  coordinates. Motion subspace S = 1 (6x6). It must be body 0, so its 6 velocities come first in v.
* ``REVOLUTE``: 1 coordinate, the angle (rad) about a unit axis in the joint frame; S = (axis; 0).

A joint of 2 or 3 rotational degrees of freedom (a waist, a hip, an ankle) is built as a chain of
revolute joints through massless *link frames* that share the joint's origin, one per axis, with the
body's mass and shapes on the last one. Each degree of freedom then has its own angle, its own
limits and its own drive, exactly like the per-axis limits of Unity's ConfigurableJoint, and every
algorithm stays the book's single-DoF version.

The arrays the jitted algorithms read are gathered in ``model.tree`` (a namedtuple of NumPy arrays
and numbers, readable by Numba); names live on the ``Model`` itself.
"""
from collections import namedtuple

import numpy as np

from physics.spatial import plucker, spatial_inertia

FREE = 0
REVOLUTE = 1

SPHERE = 0
CAPSULE = 1
BOX = 2
SHAPE_NAMES = {SPHERE: "sphere", CAPSULE: "capsule", BOX: "box"}

#: Arrays of a model, as the jitted algorithms read them (see ``Model`` for their meaning).
Tree = namedtuple(
    "Tree",
    [
        "n_bodies", "nq", "nv", "nu",
        "parent", "joint_type", "joint_axis", "S", "q_index", "v_index", "n_dof",
        "X_tree", "E_tree", "r_tree", "inertia", "mass", "com",
        "dof_body", "dof_parent", "lower", "upper", "has_limit", "damping", "armature",
        "stiffness", "damping_drive", "max_torque", "actuated_dof",
        "shape_type", "shape_body", "shape_size", "shape_rotation", "shape_position",
        "shape_slot", "slot_body", "n_slots",
        "gravity", "friction", "contact_erp", "contact_slop", "contact_margin",
        "limit_erp", "solver_iterations", "solver_tolerance", "max_speed",
    ],
)


class ModelError(ValueError):
    """An invalid model: the message names the body or joint at fault."""


class Model:
    """A read-only kinematic tree: bodies, joints, inertias, limits, drives and collision shapes.

    Attributes (NB bodies, nv velocity coordinates, nu actuated degrees of freedom, S shapes):
      body_names (NB,), dof_names (nv,), actuated_names (nu,): names, part of a model's API.
      tree: the namedtuple of arrays the algorithms read, with
        parent (NB,) int, joint_type (NB,), joint_axis (NB, 3), q_index/v_index/n_dof (NB,),
        X_tree (NB, 6, 6) Plücker transform from the parent's frame to the joint frame,
        E_tree (NB, 3, 3), r_tree (NB, 3) the same as rotation and offset,
        inertia (NB, 6, 6) spatial inertia about the body origin (kg, kg m, kg m²),
        lower/upper (nv,) joint limits (rad), has_limit (nv,) bool, damping (N m s/rad),
        armature (kg m²): rotor inertia added to M's diagonal, stiffness/damping_drive/max_torque
        (nv,) PD drive gains (N m/rad, N m s/rad) and torque bound (N m), actuated_dof (nu,),
        shapes (type, body, size, rotation and position in the body frame), gravity (3,) m/s²,
        friction μ, contact and limit solver settings.
    Build one with ``ModelBuilder``; ``Model(...)`` checks every array and raises ``ModelError``.
    """

    def __init__(self, body_names, dof_names, tree, neutral_q):
        self.body_names = tuple(body_names)
        self.dof_names = tuple(dof_names)
        _validate(self.body_names, self.dof_names, tree)
        for value in tree:
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
        self.tree = tree
        self.actuated_names = tuple(self.dof_names[i] for i in tree.actuated_dof)
        self._neutral_q = np.array(neutral_q, dtype=np.float64)
        self._neutral_q.setflags(write=False)

    # Sizes, for readability at call sites.
    n_bodies = property(lambda self: self.tree.n_bodies)
    nq = property(lambda self: self.tree.nq)
    nv = property(lambda self: self.tree.nv)
    nu = property(lambda self: self.tree.nu)
    n_shapes = property(lambda self: len(self.tree.shape_type))
    dt_default = 0.005  # s: stable for the biped under random drive targets up to 8 ms; 5 ms for accuracy

    def neutral_configuration(self):
        """q with the root at its build position, unit quaternion and every joint angle at 0."""
        return self._neutral_q.copy()

    def body_index(self, name):
        """Index of the body called ``name``; a KeyError lists the valid names."""
        try:
            return self.body_names.index(name)
        except ValueError:
            raise KeyError(f"no body {name!r}; bodies are: {', '.join(self.body_names)}") from None

    def dof_index(self, name):
        """Index in v of the degree of freedom called ``name``."""
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise KeyError(f"no degree of freedom {name!r}; valid: {', '.join(self.dof_names)}") from None

    def total_mass(self):
        return float(np.sum(self.tree.mass))


def _validate(body_names, dof_names, t):
    nb = t.n_bodies
    if len(body_names) != nb:
        raise ModelError(f"{len(body_names)} body names for {nb} bodies")
    for i in range(nb):
        name = body_names[i]
        p = t.parent[i]
        if p >= i or p < -1:
            raise ModelError(
                f"body {name!r} has parent index {p}: parents must come before their children "
                "(a kinematic tree has no cycles)"
            )
        if (t.joint_type[i] == FREE) != (i == 0):
            raise ModelError(f"body {name!r}: only body 0 may (and must) have a free joint")
        if t.joint_type[i] == REVOLUTE and abs(np.linalg.norm(t.joint_axis[i]) - 1.0) > 1e-9:
            raise ModelError(f"joint of body {name!r}: axis {t.joint_axis[i]} is not a unit vector")
    for i in range(nb):
        name = body_names[i]
        is_link_frame = t.mass[i] == 0.0 and np.all(t.inertia[i] == 0.0)
        if is_link_frame:
            if not np.any(t.parent[i + 1:] == i):
                raise ModelError(f"body {name!r} is massless and has no children (mass must be > 0)")
            continue
        if not t.mass[i] > 0.0:
            raise ModelError(f"body {name!r} has mass {t.mass[i]}: mass must be > 0 kg")
        rotational = t.inertia[i][:3, :3]
        if np.min(np.linalg.eigvalsh(0.5 * (rotational + rotational.T))) <= 0.0:
            raise ModelError(f"body {name!r}: its rotational inertia is not positive definite")
    for j in range(t.nv):
        if t.has_limit[j] and not t.lower[j] <= t.upper[j]:
            raise ModelError(
                f"joint {dof_names[j]!r}: lower limit {t.lower[j]} is above upper limit {t.upper[j]}"
            )
        for field in ("damping", "armature", "stiffness", "damping_drive", "max_torque"):
            if getattr(t, field)[j] < 0.0:
                raise ModelError(f"joint {dof_names[j]!r}: {field} must be >= 0, got {getattr(t, field)[j]}")
    if t.friction < 0.0:
        raise ModelError(f"friction coefficient must be >= 0, got {t.friction}")


class ModelBuilder:
    """Builds a ``Model`` body by body, parents first.

    Example (a pendulum: a 1 kg ball 0.5 m below a hinge about y)::

        builder = ModelBuilder()
        builder.add_root("base", mass=1.0, inertia=np.eye(3) * 0.01)
        builder.add_body("ball", parent="base", axes=[(0, 1, 0)], joint_names=["hinge"],
                         mass=1.0, com=(0, 0, -0.5), inertia=np.eye(3) * 1e-3)
        model = builder.build()
    """

    def __init__(self, gravity=(0.0, 0.0, -9.81), friction=1.1):
        self.gravity = np.array(gravity, dtype=float)
        self.friction = float(friction)
        self.contact_erp = 0.2  # fraction of a penetration removed per step (Baumgarte)
        self.contact_slop = 0.0005  # penetration left alone (m), so resting contacts do not jitter
        self.contact_margin = 0.01  # contacts are made this far (m) before touching (speculative)
        self.limit_erp = 0.2
        self.solver_iterations = 20  # most PGS sweeps per step (warm-started)
        self.solver_tolerance = 1e-6  # N s: stop sweeping once no impulse changes by more
        self.max_speed = 100.0  # a velocity above this (m/s or rad/s) counts as a blow-up
        self._bodies = []  # dicts, in tree order
        self._dofs = []
        self._shapes = []
        self._root_position = np.zeros(3)

    # -- bodies ---------------------------------------------------------------------------------
    def add_root(self, name, mass, inertia, com=(0.0, 0.0, 0.0), position=(0.0, 0.0, 0.0)):
        """The floating base (free joint), placed at world ``position`` in the neutral pose."""
        if self._bodies:
            raise ModelError(f"root {name!r}: the model already has a root, {self._bodies[0]['name']!r}")
        self._root_position = np.array(position, dtype=float)
        self._bodies.append(dict(name=name, parent=-1, joint_type=FREE, axis=np.zeros(3),
                                 E=np.eye(3), r=np.zeros(3), mass=float(mass),
                                 com=np.array(com, float), inertia=np.array(inertia, float)))
        for axis in ("rx", "ry", "rz", "x", "y", "z"):
            self._dofs.append(dict(name=f"{name}_{axis}", limited=False, lower=0.0, upper=0.0,
                                   damping=0.0, armature=0.0, stiffness=0.0, damping_drive=0.0,
                                   max_torque=0.0, actuated=False))

    def add_body(self, name, parent, axes, joint_names, mass, inertia, com=(0.0, 0.0, 0.0),
                 joint_position=(0.0, 0.0, 0.0), joint_rotation=None, lower=None, upper=None,
                 damping=0.0, armature=0.0, stiffness=0.0, damping_drive=0.0, max_torque=0.0):
        """A body hung from ``parent`` by 1 to 3 revolute axes (applied in the order given).

        joint_position/joint_rotation: the joint frame in the parent's frame (m; world-from-body
        style 3x3 rotation). com and inertia (about the centre of mass) are in the body frame, which
        coincides with the joint frame at zero angles. Per-axis settings (lower, upper, damping,
        armature, stiffness, damping_drive, max_torque) are a number or one value per axis;
        lower/upper None means unlimited. A joint with stiffness or max_torque > 0 is actuated.
        """
        names = [b["name"] for b in self._bodies]
        if parent not in names:
            raise ModelError(
                f"body {name!r}: parent {parent!r} is not defined yet (add parents before children; "
                "a kinematic tree has no cycles)"
            )
        if name in names:
            raise ModelError(f"body {name!r} is defined twice")
        axes = [np.array(a, dtype=float) for a in axes]
        if not 1 <= len(axes) <= 3 or len(joint_names) != len(axes):
            raise ModelError(f"body {name!r}: give 1 to 3 axes and one joint name per axis")
        n = len(axes)

        def per_axis(value, label):
            if value is None:
                return None
            try:
                return np.broadcast_to(np.array(value, dtype=float), (n,)).copy()
            except ValueError:
                raise ModelError(f"body {name!r}: {label} needs one number, or one per axis ({n})") from None

        lower_v, upper_v = per_axis(lower, "lower"), per_axis(upper, "upper")
        settings = {k: per_axis(v, k) for k, v in dict(damping=damping, armature=armature,
                    stiffness=stiffness, damping_drive=damping_drive, max_torque=max_torque).items()}
        R = np.eye(3) if joint_rotation is None else np.array(joint_rotation, dtype=float)
        parent_index = names.index(parent)
        for k, axis in enumerate(axes):
            norm = np.linalg.norm(axis)
            if norm == 0.0:
                raise ModelError(f"joint {joint_names[k]!r}: axis is zero")
            last = k == n - 1
            self._bodies.append(dict(
                name=name if last else f"{name}:{joint_names[k]}",
                parent=parent_index if k == 0 else len(self._bodies) - 1,
                joint_type=REVOLUTE, axis=axis / norm,
                E=R.T if k == 0 else np.eye(3),
                r=np.array(joint_position, float) if k == 0 else np.zeros(3),
                mass=float(mass) if last else 0.0,
                com=np.array(com, float) if last else np.zeros(3),
                inertia=np.array(inertia, float) if last else np.zeros((3, 3)),
            ))
            limited = lower_v is not None or upper_v is not None
            self._dofs.append(dict(
                name=joint_names[k], limited=limited,
                lower=lower_v[k] if lower_v is not None else -np.inf,
                upper=upper_v[k] if upper_v is not None else np.inf,
                **{key: values[k] for key, values in settings.items()},
                actuated=settings["stiffness"][k] > 0.0 or settings["max_torque"][k] > 0.0,
            ))

    # -- shapes ---------------------------------------------------------------------------------
    def _add_shape(self, body, shape_type, size, position, rotation):
        names = [b["name"] for b in self._bodies]
        if body not in names:
            raise ModelError(f"shape on unknown body {body!r}")
        self._shapes.append(dict(body=names.index(body), type=shape_type, size=np.array(size, float),
                                 position=np.array(position, float),
                                 rotation=np.eye(3) if rotation is None else np.array(rotation, float)))

    def add_sphere(self, body, radius, position=(0, 0, 0)):
        self._add_shape(body, SPHERE, (radius, 0.0, 0.0), position, None)

    def add_capsule(self, body, radius, half_length, position=(0, 0, 0), rotation=None):
        """A capsule whose axis is the shape's local z; half_length excludes the end caps."""
        self._add_shape(body, CAPSULE, (radius, half_length, 0.0), position, rotation)

    def add_box(self, body, half_extents, position=(0, 0, 0), rotation=None):
        self._add_shape(body, BOX, half_extents, position, rotation)

    # -- build ----------------------------------------------------------------------------------
    def build(self):
        if not self._bodies:
            raise ModelError("the model has no bodies: call add_root first")
        nb = len(self._bodies)
        n_dof = np.array([6 if b["joint_type"] == FREE else 1 for b in self._bodies], dtype=np.int64)
        v_index = np.concatenate([[0], np.cumsum(n_dof)[:-1]]).astype(np.int64)
        nq_per = np.array([7 if b["joint_type"] == FREE else 1 for b in self._bodies], dtype=np.int64)
        q_index = np.concatenate([[0], np.cumsum(nq_per)[:-1]]).astype(np.int64)
        nv, nq = int(n_dof.sum()), int(nq_per.sum())
        X_tree = np.zeros((nb, 6, 6))
        inertia = np.zeros((nb, 6, 6))
        for i, b in enumerate(self._bodies):
            plucker(b["E"], b["r"], X_tree[i])
            if b["mass"] != 0.0 or np.any(b["inertia"] != 0.0):
                if not b["mass"] > 0.0:
                    raise ModelError(f"body {b['name']!r} has mass {b['mass']}: mass must be > 0 kg")
                inertia[i] = spatial_inertia(b["mass"], b["com"], b["inertia"])
        # Motion subspaces, constant in body coordinates: S = 1 (6x6) for the free joint, (axis; 0)
        # in column 0 for a revolute joint.
        S = np.zeros((nb, 6, 6))
        for i, b in enumerate(self._bodies):
            if b["joint_type"] == FREE:
                S[i] = np.eye(6)
            else:
                S[i, 0:3, 0] = b["axis"]
        dof_body = np.concatenate([[i] * n_dof[i] for i in range(nb)]).astype(np.int64)
        # The parent of each degree of freedom in the expanded tree (Featherstone §6.5): the previous
        # DoF of the same joint, or the last DoF of the parent body's joint; -1 for the first.
        dof_parent = np.array([j - 1 if j > v_index[dof_body[j]] else
                               (v_index[self._bodies[dof_body[j]]["parent"]] + n_dof[self._bodies[dof_body[j]]["parent"]] - 1
                                if self._bodies[dof_body[j]]["parent"] >= 0 else -1)
                               for j in range(nv)], dtype=np.int64)
        d = {key: np.array([dof[key] for dof in self._dofs], dtype=float)
             for key in ("lower", "upper", "damping", "armature", "stiffness", "damping_drive", "max_torque")}
        has_limit = np.array([dof["limited"] for dof in self._dofs], dtype=np.bool_)
        actuated = np.array([i for i, dof in enumerate(self._dofs) if dof["actuated"]], dtype=np.int64)
        shapes = self._shapes
        # Each shape owns fixed contact slots (sphere 1, capsule 2 end caps, box 8 corners), so a
        # contact keeps its identity from one step to the next and its impulse can warm-start the solver.
        slots_per_shape = [{SPHERE: 1, CAPSULE: 2, BOX: 8}[s["type"]] for s in shapes]
        shape_slot = np.concatenate([[0], np.cumsum(slots_per_shape)[:-1]]).astype(np.int64) if shapes else np.zeros(0, np.int64)
        tree = Tree(
            n_bodies=nb, nq=nq, nv=nv, nu=len(actuated),
            parent=np.array([b["parent"] for b in self._bodies], dtype=np.int64),
            joint_type=np.array([b["joint_type"] for b in self._bodies], dtype=np.int64),
            joint_axis=np.array([b["axis"] for b in self._bodies]), S=S,
            q_index=q_index, v_index=v_index, n_dof=n_dof,
            X_tree=X_tree, E_tree=np.array([b["E"] for b in self._bodies]),
            r_tree=np.array([b["r"] for b in self._bodies]),
            inertia=inertia, mass=np.array([b["mass"] for b in self._bodies]),
            com=np.array([b["com"] for b in self._bodies]),
            dof_body=dof_body, dof_parent=dof_parent, has_limit=has_limit, actuated_dof=actuated,
            shape_type=np.array([s["type"] for s in shapes], dtype=np.int64),
            shape_body=np.array([s["body"] for s in shapes], dtype=np.int64),
            shape_size=np.array([s["size"] for s in shapes]).reshape(len(shapes), 3),
            shape_rotation=np.array([s["rotation"] for s in shapes]).reshape(len(shapes), 3, 3),
            shape_position=np.array([s["position"] for s in shapes]).reshape(len(shapes), 3),
            shape_slot=shape_slot, n_slots=int(sum(slots_per_shape)),
            slot_body=np.array([s["body"] for s, n in zip(shapes, slots_per_shape) for _ in range(n)],
                               dtype=np.int64),
            gravity=self.gravity.copy(), friction=self.friction, contact_erp=self.contact_erp,
            contact_slop=self.contact_slop, contact_margin=self.contact_margin,
            limit_erp=self.limit_erp, solver_iterations=int(self.solver_iterations),
            solver_tolerance=float(self.solver_tolerance),
            max_speed=float(self.max_speed),
            **d,
        )
        neutral_q = np.zeros(nq)
        neutral_q[0:3] = self._root_position
        neutral_q[3] = 1.0
        return Model([b["name"] for b in self._bodies], [dof["name"] for dof in self._dofs], tree, neutral_q)
