"""The Balance Assistant (seed paper §5.4, after Yu, Turk, Liu 2018): forces on the pelvis that
hold the biped up and move it along early in training, scaled down lesson by lesson.

Per agent, with s its assistance scale (``lessons.Curriculum.scale``) and the gains of the
``[curriculum]`` table:

    balancing torque   N = s K_b (e - dt ω⁺) - s D_b ω⁺      roll and pitch toward upright
                       (about pitch times ``pitch_share``)
                       (and s K_h, s D_h about z: heading toward +x, when heading_stiffness > 0)
    lateral force      F_y = s K_l (0 - y - dt ẏ⁺) - s D_l ẏ⁺   toward the forward path y = 0
    forward force      F_x = s D_p (v̂ - ẋ⁺)  when slower than the target v̂ (propelling),
                       F_x = s D_r (v̂ - ẋ⁺)  when faster (braking; standing has v̂ = 0)

with |N| <= max_torque and |F| <= max_force. With a dead zone θ₀ (``balance_dead_zone``) the
balancing torque is a safety net instead: none while the pelvis' up axis is within θ₀ of vertical,
and beyond it the same spring and damper toward the nearest pose at θ₀ (the error e is the tilt
less θ₀), so that the policy keeps its own balance and the help only stops a fall.

These are the physics' *body servo* on the pelvis (``physics.simulate.body_servo``): a stable PD
evaluated at every physics sub-step, implicit in the end-of-step velocity, never a force held over a
whole decision (held over a decision, such a force blew a simulation up). The assistant only sets
the servo's targets and gains before each decision; which of D_p and D_r applies is chosen from the
forward speed at the decision's start. ``applied`` is the wrench the servo applied at the last
sub-step, per agent (world torque, then force): for logging and the viewer's arrows.

The pelvis must be the model's floating root (its pose is read straight from q).
"""
import numpy as np

from physics.model import FREE


def root_rotation(q):
    """(N, 3, 3) world-from-root rotations from the unit quaternions (w, x, y, z) at q[:, 3:7]."""
    w, x, y, z = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)], axis=1)


def safety_net_targets(R, dead_zone):
    """The dead zone's targets: (R_target (N, 3, 3), outside (N,) bool) for world-from-pelvis R and
    dead zone θ₀ (rad). Where the up axis u = R ẑ tilts by θ = acos(u_z) > θ₀, R_target = R_c R,
    R_c the rotation by θ - θ₀ about (u × ẑ) / |u × ẑ| (Rodrigues), which brings u back to θ₀;
    within the zone R_target = R (no error)."""
    up = R[:, :, 2]
    tilt = np.arccos(np.clip(up[:, 2], -1.0, 1.0))
    axis = np.stack([up[:, 1], -up[:, 0], np.zeros(len(up))], axis=1)  # u × ẑ
    norm = np.linalg.norm(axis, axis=1)
    outside = (tilt > dead_zone) & (norm > 1e-12)
    axis = axis / np.where(norm > 1e-12, norm, 1.0)[:, None]
    angle = np.where(outside, tilt - dead_zone, 0.0)
    K = np.zeros((len(up), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = axis[:, 2], -axis[:, 1], axis[:, 0]
    sin, cos = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    R_c = np.eye(3) + sin * K + (1.0 - cos) * (K @ K)
    return R_c @ R, outside


def root_heading_and_velocity(q, v):
    """Per agent: the root's world forward velocity ẋ (m/s) and height z (m), from q (N, nq) with
    the root's quaternion at 3:7 and v (N, nv) with its body-frame linear velocity at 3:6:
    ẋ = row 0 of R(quat) · v_lin, the row written out (the whole matrix of ``root_rotation``, for one
    row of it, cost about 5% of an env step under cProfile)."""
    w, x, y, z = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    vx, vy, vz = v[:, 3], v[:, 4], v[:, 5]
    return (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y - w * z) * vy + 2 * (x * z + w * y) * vz, q[:, 2]


class BalanceAssistant:
    """Drive the body servo of every copy of ``scene`` (see the module docstring).

    >>> import physics
    >>> from curriculum.lessons import Curriculum
    >>> builder = physics.ModelBuilder()
    >>> builder.add_root("pelvis", mass=10.0, inertia=np.eye(3))
    >>> model = builder.build()
    >>> scene = physics.make_scene(model, 2)
    >>> assistant = BalanceAssistant(model, scene, Curriculum())
    >>> assistant.set_forces(np.array([1.0, 0.0]), np.array([1.0, 1.0]))
    >>> scene.servo_body.tolist(), float(scene.servo_damping[0, 3])      # agent 1 has no help: servo off
    ([0, -1], 150.0)
    """

    def __init__(self, model, scene, curriculum, body=0):
        if model.tree.joint_type[body] != FREE or model.tree.parent[body] != -1:
            raise ValueError(f"the Balance Assistant acts on the floating root; body {body} is not it")
        self.scene = scene
        self.body = body
        self.gains = dict(curriculum.gains)
        self.max_torque, self.max_force = curriculum.max_torque, curriculum.max_force
        self.pitch_share = curriculum.table["pitch_share"]
        self.dead_zone = np.radians(curriculum.table["balance_dead_zone"])
        self.weight = model.total_mass() * float(np.linalg.norm(model.tree.gravity))  # m g, N
        self._support_spring = 10.0  # N/m: over a 30 ms decision the pelvis moves cm, the force < 1 N
        scene.servo_target_rotation[:] = np.eye(3)  # upright, facing +x
        scene.servo_target_velocity[:] = 0.0
        scene.servo_max[:] = (self.max_torque, self.max_force)

    def set_forces(self, scales, target_speed):
        """Before a decision: the servo's targets and gains for every agent from its scale s (N,) and
        target speed v̂ (N,, m/s). An agent with s = 0 gets no servo at all (and costs nothing)."""
        scene, g = self.scene, self.gains
        s = np.asarray(scales, dtype=float)
        on = s > 0.0
        scene.servo_body[:] = np.where(on, self.body, -1)
        scene.servo_wrench[~on] = 0.0
        forward_speed, height = root_heading_and_velocity(scene.q, scene.v)
        slower = forward_speed < target_speed
        stiffness, damping = scene.servo_stiffness, scene.servo_damping
        balancing = s
        if self.dead_zone > 0.0:  # the safety net: toward the zone's edge, and only from outside it
            scene.servo_target_rotation[:], outside = safety_net_targets(root_rotation(scene.q), self.dead_zone)
            balancing = np.where(outside, s, 0.0)
        stiffness[:, 0] = balancing * g["balance_stiffness"]  # about x, the path: roll
        stiffness[:, 1] = balancing * g["balance_stiffness"] * self.pitch_share  # about y: pitch
        stiffness[:, 2] = s * g["heading_stiffness"]
        stiffness[:, 3] = 0.0  # no spring along the path: the forward force is a damper toward v̂
        stiffness[:, 4] = s * g["lateral_stiffness"]
        # Weight support, F_z = s β m g: a constant force made from the servo's vertical spring, its
        # target F_z / K above the pelvis at each decision (K small, so that it hardly varies within one)
        stiffness[:, 5] = np.where(on, self._support_spring, 0.0)
        damping[:, 0] = balancing * g["balance_damping"]
        damping[:, 1] = balancing * g["balance_damping"] * self.pitch_share
        damping[:, 2] = s * g["heading_damping"]
        damping[:, 3] = s * np.where(slower, g["propel_damping"], g["brake_damping"])
        damping[:, 4] = s * g["lateral_damping"]
        damping[:, 5] = 0.0
        scene.servo_target_position[:, 0] = scene.q[:, 0]
        scene.servo_target_position[:, 1] = 0.0
        scene.servo_target_position[:, 2] = height + s * g["weight_support"] * self.weight / self._support_spring
        scene.servo_target_velocity[:, 0] = target_speed

    def help_used(self, scales):
        """(N,): how much help each agent needed at the last sub-step, in [0, 1], at the scale s (N,)
        it was helped with:

            u = ½ (min(1, |N| / (s N_max)) + min(1, |F| / (s F_max))),     u = 0 where s = 0

        The servo is a PD, so |N| / s and |F| / s measure how far the biped is from what the help
        asks (upright, on its path, at the target speed) whatever the lesson: u is 0 when the biped
        does it by itself and 1 when the first lesson's help would push with all it may. A reward
        that loses ``help_cost`` · u (``[curriculum] help_cost``) makes leaning on the help cost the
        same in every lesson, so the policy is taught to need it less before it is taken away (Yuan
        and Kitani 2020, Residual Force Control, penalise their residual forces for this reason)."""
        s = np.asarray(scales, dtype=float)
        wrench = self.scene.servo_wrench
        torque = np.sqrt((wrench[:, :3] ** 2).sum(axis=1))
        force = np.sqrt((wrench[:, 3:] ** 2).sum(axis=1))
        with np.errstate(divide="ignore", invalid="ignore"):
            u = 0.5 * (np.minimum(torque / (s * self.max_torque), 1.0) + np.minimum(force / (s * self.max_force), 1.0))
        return np.where(s > 0.0, np.nan_to_num(u), 0.0)

    @property
    def applied(self):
        """(N, 6): the world torque (N m) and force (N) the assistant applied at the last sub-step."""
        return self.scene.servo_wrench
