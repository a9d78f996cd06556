"""Mirror maps of the biped's observation, action and state, for the mirror-symmetry loss.

Yu, Turk and Liu 2018 ("Learning Symmetric and Low-Energy Locomotion", ACM TOG 37(4)) add to the
policy loss a term that asks the policy to act in the mirrored state as it does in the state, mirrored:

    L_sym = w · E_s ‖μ(s) − Ψa(μ(Ψo(s)))‖²

with μ the policy mean and Ψo, Ψa the mirror maps of observation and action (see also
Abdolhosseini et al. 2019, "On Learning Symmetric Locomotion"). The loss itself is
``edubiped.rl.ppo.symmetry_loss``; this module derives the maps.

The mirror is the reflection M = diag(1, −1, 1) in the world x-z plane (y → −y), the biped's sagittal
plane. Under M a point or a (polar) vector p becomes M p; a rotation R becomes M R M (about the
mirrored axis, by minus the angle); an angular velocity, a pseudovector, becomes det(M) M ω = −M ω
(x and z flip, y stays); the left and right bodies and joints swap. Each map is a permutation and a
sign, ``mirrored = sign * x[..., perm]``, and each is its own inverse (Ψ∘Ψ = 1, tested).

Nothing here is a hand-written offset: the observation map walks ``OBSERVATION_LAYOUT`` part by
part (``PART_RULES`` says how each part transforms), and the joints' signs come from the model
(``joint_mirror``): a revolute joint about the world axis a at the neutral pose mirrors to a joint
about M a turning the other way, so q_mirror(j) = −(M a_j · a_mirror(j)) q_j: +1 for a pitch axis (y),
−1 for a roll (x) or a yaw (z) axis, for the waist (its own mirror image) as for a leg's joints.
"""
import numpy as np

import physics
from edubiped import biped
from edubiped.config import ConfigError
from edubiped.envs.observations import (
    OBSERVATION_LAYOUT, OBSERVATION_SLICES, observation_parts, optional_starts, parts_of_size,
)

MIRROR = np.diag([1.0, -1.0, 1.0])  # the reflection y -> -y
POLAR = np.array([1.0, -1.0, 1.0])  # a position, a linear velocity, a direction: y flips
AXIAL = np.array([-1.0, 1.0, -1.0])  # an angular velocity (pseudovector): x and z flip


def mirror_name(name):
    """The name of the mirror image of a body or joint: left and right swapped (the pelvis, the torso
    and the waist are their own)."""
    if "left" in name:
        return name.replace("left", "right")
    return name.replace("right", "left")


def joint_mirror(model=None):
    """(perm, sign) over the actuated joints, in the env's action order (``model.actuated_names``):
    the mirror image of a configuration has angle ``sign[u] * q[perm[u]]`` at joint u.

    Derived from the model at its neutral pose: joint j turns about the world axis a_j (the angular
    part of its motion column) through the point p_j; its mirror joint j' must sit at M p_j with axis
    ±M a_j (else ValueError: the model is not mirror-symmetric), and sign = −(M a_j · a_j')."""
    model = biped.build() if model is None else model
    tree = model.tree
    names = list(model.actuated_names)
    if len(names) != tree.nv - 6:
        raise ValueError("every degree of freedom but the root's must be actuated to mirror the state")
    data = physics.compute_kinematics(model, model.neutral_configuration())
    columns = data.S_world[tree.actuated_dof]  # (nu, 6): (a; p × a) for a revolute joint at p
    axes, moments = columns[:, :3], columns[:, 3:]
    perm, sign = np.zeros(len(names), np.int64), np.zeros(len(names))
    for u, name in enumerate(names):
        other = names.index(mirror_name(name))
        alignment = float(MIRROR @ axes[u] @ axes[other])
        # the mirror joint's line: axis ±M a, moment (M p) × (M a) = −M (p × a) for the same axis
        line_matches = np.allclose(np.sign(alignment) * -MIRROR @ moments[u], moments[other], atol=1e-9)
        if abs(abs(alignment) - 1.0) > 1e-9 or not line_matches:
            raise ValueError(f"joint {name!r} and {names[other]!r} are not mirror images (axes {axes[u]}, "
                             f"{axes[other]}); the model is not symmetric about the x-z plane")
        # The mirror of angle q at j: its image rotates about M a_j by −q (a reflection reverses
        # the sense of rotation); about a_j' = ±M a_j that is the angle ∓q.
        perm[u], sign[u] = other, -np.sign(alignment)
    return perm, sign


def _affine_sign(sign, low, high, name):
    """The sign s with n' = s n for a value normalised to [low, high] (n = −1 at low, +1 at high)
    whose angle mirrors as q' = sign q into a joint's [low', high'], or ValueError if the mirror is
    not a sign flip of n (limits that are not mirror images)."""
    (low_u, low_m), (high_u, high_m) = low, high

    def normalised(q, lo, hi):
        return 2.0 * (q - lo) / (hi - lo) - 1.0

    at_low, at_high = normalised(sign * low_u, low_m, high_m), normalised(sign * high_u, low_m, high_m)
    if not (np.isclose(at_low, -at_high, atol=1e-9) and np.isclose(abs(at_low), 1.0, atol=1e-9)):
        raise ValueError(f"{name}: its range [{low_u}, {high_u}] does not mirror onto [{low_m}, {high_m}]")
    return float(at_high)


def normalised_joint_signs(low, high, perm, sign, what):
    """Signs of a per-joint value normalised to per-joint ranges [low, high] (−1 at low, +1 at high):
    mirrored n'[u] = s[u] n[perm[u]]. The roll joints' limits are written for the left side and
    mirrored for the right (edubiped.biped.model), so a left roll at its upper limit mirrors to a
    right roll at its lower: s = −1, as for the yaw and waist roll with limits symmetric about 0."""
    return np.array([_affine_sign(sign[u], (low[perm[u]], low[u]), (high[perm[u]], high[u]), f"{what} {u}")
                     for u in range(len(perm))])


#: How each part of ``OBSERVATION_LAYOUT`` mirrors: (kind, the bodies of its 3-vectors or flags, in
#: order). Kinds: "even" (unchanged), "odd" (sign flips), "heading" (cos, sin of yaw: yaw → −yaw),
#: "polar" / "axial" (3-vectors per body, left and right swapped; heading axes mirror as the world's,
#: since M H(ψ) M = H(−ψ)), "body_flag" (per body, swapped), "joint_rotation" and "joint_velocity"
#: (per actuated joint, swapped, signs from the model), "planar" (world x, y: y flips). A part not in
#: this table makes ``observation_mirror`` raise: a new observation part needs its rule here.
PART_RULES = {
    "pelvis_height": ("even", None),
    "pelvis_lateral": ("odd", None),
    "heading": ("heading", None),
    "pelvis_gravity": ("polar", ("pelvis",)),  # -ẑ in pelvis axes: Rᵀ(-ẑ) -> M Rᵀ M (-ẑ) = M Rᵀ(-ẑ)
    "torso_gravity": ("polar", ("torso",)),
    "body_position": ("polar", biped.BODY_NAMES[1:]),
    "body_velocity": ("polar", biped.BODY_NAMES),
    "body_angular_velocity": ("axial", biped.BODY_NAMES),
    "joint_rotation": ("joint_rotation", None),
    "joint_velocity": ("joint_velocity", None),
    "average_velocity": ("planar", None),
    "target_velocity": ("even", None),
    "ground_contact": ("body_flag", biped.BODY_NAMES),
    # the mirror image's clock is half a stride on (its left foot is this one's right): sin, cos flip
    "gait_clock": ("odd", None),
    "turn_rate": ("odd", None),  # the mirror image turns the other way
}


def observation_mirror(model=None, gait_clock=False, turning=False):
    """Ψo as (perm, sign), arrays of the observation's size: mirrored = sign * obs[..., perm].
    Walks ``OBSERVATION_LAYOUT`` (and the optional parts: the gait clock with ``gait_clock``, the
    turn rate with ``turning``) with ``PART_RULES``."""
    model = biped.build() if model is None else model
    joint_perm, joint_sign = joint_mirror(model)
    tree = model.tree
    dofs = tree.actuated_dof
    rotation_sign = normalised_joint_signs(tree.lower[dofs], tree.upper[dofs], joint_perm, joint_sign,
                                           "joint_rotation of joint")
    layout = OBSERVATION_LAYOUT + observation_parts(gait_clock, turning)
    starts = dict({name: part.start for name, part in OBSERVATION_SLICES.items()},
                  **optional_starts(gait_clock, turning))
    size = sum(part[1] for part in layout)
    perm, sign = np.arange(size), np.ones(size)
    for name, part_size, *_ in layout:
        if name not in PART_RULES:
            raise ValueError(f"observation part {name!r} has no mirror rule; add it to PART_RULES")
        kind, bodies = PART_RULES[name]
        start = starts[name]
        index = np.arange(part_size)
        if kind == "even":
            part_perm, part_sign = index, np.ones(part_size)
        elif kind == "odd":
            part_perm, part_sign = index, -np.ones(part_size)
        elif kind in ("heading", "planar"):  # (cos ψ, sin ψ) -> (cos ψ, −sin ψ); (x, y) -> (x, −y)
            part_perm, part_sign = index, np.array([1.0, -1.0])
        elif kind in ("polar", "axial", "body_flag"):
            width = 1 if kind == "body_flag" else 3
            if part_size != width * len(bodies):
                raise ValueError(f"observation part {name!r}: {part_size} values for {len(bodies)} bodies")
            body_perm = [bodies.index(mirror_name(body)) for body in bodies]
            part_perm = (width * np.repeat(body_perm, width) + np.tile(np.arange(width), len(bodies)))
            per_body = {"polar": POLAR, "axial": AXIAL, "body_flag": np.ones(1)}[kind]
            part_sign = np.tile(per_body, len(bodies))
        elif kind == "joint_rotation":
            part_perm, part_sign = joint_perm, rotation_sign
        elif kind == "joint_velocity":
            part_perm, part_sign = joint_perm, joint_sign
        else:  # pragma: no cover - PART_RULES names only the kinds above
            raise ValueError(f"unknown mirror kind {kind!r}")
        if len(part_perm) != part_size:
            raise ValueError(f"observation part {name!r}: its mirror rule gives {len(part_perm)} values, "
                             f"not {part_size}")
        perm[start:start + part_size] = start + np.asarray(part_perm)
        sign[start:start + part_size] = part_sign
    return perm, sign


def action_mirror(model=None):
    """Ψa as (perm, sign) over the 14 actions (env order, ``model.actuated_names``): mirrored =
    sign * a[..., perm]. An action a in [−1, 1] asks for the target low + ½(a + 1)(high − low) within
    the joint's action range (``biped.ACTION_RANGES``, the same on both sides and symmetric about 0 for
    roll and yaw), so a mirrored target is a mirrored a with the joint's sign."""
    model = biped.build() if model is None else model
    joint_perm, joint_sign = joint_mirror(model)
    low, high = biped.action_ranges(model)
    return joint_perm, normalised_joint_signs(low, high, joint_perm, joint_sign, "action of joint")


def mirror(x, perm, sign):
    """``sign * x[..., perm]`` for a NumPy array or a torch tensor (sign cast to x's dtype)."""
    if isinstance(x, np.ndarray):
        return (np.asarray(sign, dtype=x.dtype) * x[..., perm]).astype(x.dtype, copy=False)
    import torch

    perm = torch.as_tensor(perm, dtype=torch.long, device=x.device)
    return torch.as_tensor(sign, dtype=x.dtype, device=x.device) * x[..., perm]


def mirror_state(q, v, model=None):
    """The mirror image (q', v') of the biped's generalised state (the physics' q (..., 21), v (..., 20)).

    Root (the pelvis' free joint): position p -> M p; quaternion (w, x, y, z) of R -> that of M R M,
    (w, −x, y, −z); its velocity (ω; v) in the pelvis' own axes -> (−M ω; M v) (R' = M R M, so
    R'ᵀ(−M ω_world) = −M Rᵀ ω_world and R'ᵀ M v_world = M Rᵀ v_world). Joints: ``joint_mirror``.
    """
    model = biped.build() if model is None else model
    tree = model.tree
    joint_perm, joint_sign = joint_mirror(model)
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    joint_q = tree.q_index[tree.dof_body[tree.actuated_dof]]
    joint_v = tree.actuated_dof
    q_mirror, v_mirror = q.copy(), v.copy()
    q_mirror[..., 0:3] = POLAR * q[..., 0:3]
    q_mirror[..., 3:7] = np.array([1.0, -1.0, 1.0, -1.0]) * q[..., 3:7]
    v_mirror[..., 0:3] = AXIAL * v[..., 0:3]
    v_mirror[..., 3:6] = POLAR * v[..., 3:6]
    q_mirror[..., joint_q] = joint_sign * q[..., joint_q[joint_perm]]
    v_mirror[..., joint_v] = joint_sign * v[..., joint_v[joint_perm]]
    return q_mirror, v_mirror


class SymmetryMaps:
    """Ψo and Ψa as torch index and sign tensors, for the trainer (``edubiped.rl.ppo``).

    ``for_sizes(obs_dim, act_dim)`` raises ValueError unless they are the biped's: the maps are the
    biped's (the toy env has none)."""

    def __init__(self, model=None, gait_clock=False, turning=False):
        import torch

        model = biped.build() if model is None else model
        obs_perm, obs_sign = observation_mirror(model, gait_clock, turning)
        act_perm, act_sign = action_mirror(model)
        self.obs_perm, self.obs_sign = torch.as_tensor(obs_perm), torch.as_tensor(obs_sign, dtype=torch.float32)
        self.action_perm, self.action_sign = torch.as_tensor(act_perm), torch.as_tensor(act_sign, dtype=torch.float32)

    @classmethod
    def for_sizes(cls, obs_dim, act_dim):
        try:
            gait_clock, turning = parts_of_size(obs_dim)
        except ValueError:
            gait_clock, turning = False, False  # refused below, with the sizes
        maps = cls(gait_clock=gait_clock, turning=turning)
        if (obs_dim, act_dim) != (len(maps.obs_perm), len(maps.action_perm)):
            raise ValueError(f"ppo.symmetry_weight > 0 needs the biped's observation and action ({len(maps.obs_perm)}, "
                             f"{len(maps.action_perm)} values), this env has ({obs_dim}, {act_dim}); "
                             "valid: run.env = \"biped\", or ppo.symmetry_weight = 0")
        return maps

    def mirror_observations(self, raw_obs):
        """Ψo of raw (un-normalised) observations, (..., obs_dim) float32."""
        return self.obs_sign.to(raw_obs.device) * raw_obs[..., self.obs_perm.to(raw_obs.device)]

    def action(self, device):
        """(perm, sign) of Ψa on ``device``, as ``ppo_update`` takes them."""
        return self.action_perm.to(device), self.action_sign.to(device)


def symmetry_maps(obs_dim, act_dim):
    """The biped's mirror maps (``edubiped.rl.symmetry.SymmetryMaps``) for an env of these sizes, or a
    ConfigError in one line if the env is not the biped (the toy env has no mirror image)."""
    try:
        return SymmetryMaps.for_sizes(obs_dim, act_dim)
    except ValueError as error:
        raise ConfigError(str(error)) from None
