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

with |N| <= max_torque and |F| <= max_force. These are the physics' *body servo* on the pelvis
(``physics.simulate.body_servo``): a stable PD evaluated at every physics sub-step, implicit in the
end-of-step velocity, never a force held over a whole decision (which blew a simulation up, measured
in the anchors). The assistant only sets the servo's targets and gains before each decision; which
of D_p and D_r applies is chosen from the forward speed at the decision's start. ``applied`` is the
wrench the servo applied at the last sub-step, per agent (world torque, then force): for logging and
the viewer's arrows.

The pelvis must be the model's floating root (its pose is read straight from q).
"""
import numpy as np

from physics.model import FREE


def root_heading_and_velocity(q, v):
    """Per agent: the root's world forward velocity ẋ (m/s) and height z (m), from q (N, nq) with
    the root's quaternion at 3:7 and v (N, nv) with its body-frame linear velocity at 3:6:
    ẋ = row 0 of R(quat) · v_lin."""
    w, x, y, z = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    row0 = np.stack([1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)], axis=1)
    return np.einsum("ij,ij->i", row0, v[:, 3:6]), q[:, 2]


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
        stiffness[:, 0] = s * g["balance_stiffness"]  # about x, the path: roll
        stiffness[:, 1] = s * g["balance_stiffness"] * self.pitch_share  # about y: pitch
        stiffness[:, 2] = s * g["heading_stiffness"]
        stiffness[:, 3] = 0.0  # no spring along the path: the forward force is a damper toward v̂
        stiffness[:, 4] = s * g["lateral_stiffness"]
        # Weight support, F_z = s β m g: a constant force made from the servo's vertical spring, its
        # target F_z / K above the pelvis at each decision (K small, so that it hardly varies within one)
        stiffness[:, 5] = np.where(on, self._support_spring, 0.0)
        damping[:, 0] = s * g["balance_damping"]
        damping[:, 1] = s * g["balance_damping"] * self.pitch_share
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
