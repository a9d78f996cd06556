"""What an agent observes (the paper's state s, section 5.2.1), and the kernels that fill it.

``OBSERVATION_LAYOUT`` is the one source of the observation: each named part's size, meaning, frame
and units. ``OBSERVATION_SLICES`` and the write offsets the kernels use are derived from it, and
``observation_table()`` is the table in docs/environment.md.
"""
import math
from collections import namedtuple

import numpy as np
from numba import njit

from edubiped.biped import BODY_NAMES, N_ACTUATED
from edubiped.envs.rewards import gait_phase
from physics.compile import no_refcount_jit
from physics.dynamics import forward_kinematics_kernel, make_data
from physics.spatial import velocity_at_point

# ---------------------------------------------------------------------------------------------
# Observations
# ---------------------------------------------------------------------------------------------
#: The observation, part by part: (name, size, meaning, frame, units). The one source: the slices,
#: the offsets the kernels write at (``AT``) and the table in docs/environment.md derive from it.
#: "heading" = world axes turned by the pelvis' yaw, so the observation does not change when the
#: biped turns about the vertical. To add a part: add its row here and write it in ``_observe_body``
#: (or ``observe_agent``) at ``AT.<name>``; a test checks that every part is written.
N_BODIES = len(BODY_NAMES)
OBSERVATION_LAYOUT = [
    ("pelvis_height", 1, "pelvis origin height above the ground", "world", "m"),
    ("pelvis_lateral", 1, "pelvis y: distance off the forward axis", "world", "m"),
    ("heading", 2, "cos and sin of the pelvis yaw", "world", "1"),
    ("pelvis_gravity", 3, "unit gravity direction as seen by the pelvis (which way is down)", "pelvis", "1"),
    ("torso_gravity", 3, "unit gravity direction as seen by the torso", "torso", "1"),
    ("body_position", 3 * (N_BODIES - 1), f"centre of mass of {', '.join(BODY_NAMES[1:])} relative to the "
     "pelvis' (paper q)", "heading", "m"),
    ("body_velocity", 3 * N_BODIES, f"centre-of-mass velocity of the {N_BODIES} bodies, pelvis first (paper q̇)",
     "heading", "m/s"),
    ("body_angular_velocity", 3 * N_BODIES, f"angular velocity of the {N_BODIES} bodies, pelvis first (paper q̂)",
     "heading", "rad/s"),
    ("joint_rotation", N_ACTUATED, "each joint angle normalised to its limits, -1 at lower, +1 at upper (paper α)",
     "joint", "1"),
    ("joint_velocity", N_ACTUATED, "each joint's angular rate", "joint", "rad/s"),
    ("average_velocity", 2, "pelvis x, y velocity averaged over the last velocity_window physics steps "
     "(paper v̄)", "world", "m/s"),
    ("target_velocity", 1, "the speed to match along +x (paper v̂)", "world", "m/s"),
    ("ground_contact", N_BODIES, "1 if the body pressed on the ground during the last decision (paper G), "
     "pelvis first", "-", "1"),
]
OBSERVATION_SIZE = sum(size for _, size, _, _, _ in OBSERVATION_LAYOUT)
#: The one optional part, after the others: only with a gait clock (``env.gait_period`` > 0), so that
#: policies trained without one keep their observation. The phase φ = t / P mod 1 (t the time since
#: the episode began or the skill last switched, P the period) is what the ``gait_contact`` reward
#: term reads: the left foot swings for φ in [0, swing_seconds / P), the right foot half a period later.
CLOCK_PART = ("gait_clock", 2, "sin and cos of the gait clock's phase 2π t / gait_period, t since the "
              "episode began or the skill last switched (only with env.gait_period > 0)", "-", "1")
CLOCK_AT = OBSERVATION_SIZE  # where the clock's sin and cos lie, when there is one
CLOCK_SLICE = slice(CLOCK_AT, CLOCK_AT + CLOCK_PART[1])


def observation_size(gait_period):
    """The observation's length: ``OBSERVATION_SIZE``, and 2 more with a gait clock (period > 0 s)."""
    return OBSERVATION_SIZE + (CLOCK_PART[1] if gait_period > 0.0 else 0)


def fit_observation(obs, obs_dim):
    """``obs`` (..., n) as a policy of ``obs_dim`` inputs reads it: unchanged when n = obs_dim; without
    the gait clock for a policy trained without one (obs_dim = OBSERVATION_SIZE, n = that + 2: the
    clock is the last part, so a stand policy that never saw a clock acts in the walk's env);
    otherwise ValueError in one line."""
    n = obs.shape[-1]
    if n == obs_dim:
        return obs
    if obs_dim == OBSERVATION_SIZE and n == OBSERVATION_SIZE + CLOCK_PART[1]:
        return obs[..., :OBSERVATION_SIZE]
    raise ValueError(f"the policy observes {obs_dim} values, this observation has {n}: make its env with the "
                     f"env.gait_period it was trained with ({OBSERVATION_SIZE} values without a gait clock, "
                     f"{OBSERVATION_SIZE + CLOCK_PART[1]} with one)")


def _slices(layout):
    slices, start = {}, 0
    for name, size, *_ in layout:
        slices[name] = slice(start, start + size)
        start += size
    return slices


#: Where each named part of the observation lies, e.g. ``obs[OBSERVATION_SLICES["joint_velocity"]]``.
OBSERVATION_SLICES = _slices(OBSERVATION_LAYOUT)
#: The first index of each part, as a namedtuple the kernels read as constants: ``out[AT.heading + 1]``.
AT = namedtuple("ObservationStart", list(OBSERVATION_SLICES))(*(part.start for part in OBSERVATION_SLICES.values()))


def observation_table():
    """The observation layout as a Markdown table (docs/environment.md holds a copy; a test checks)."""
    rows = ["| index | name | meaning | frame | units |", "|---|---|---|---|---|"]
    starts = dict(OBSERVATION_SLICES, gait_clock=CLOCK_SLICE)
    for name, size, meaning, frame, units in OBSERVATION_LAYOUT + [CLOCK_PART]:
        start = starts[name].start
        index = f"{start}" if size == 1 else f"{start}-{start + size - 1}"
        rows.append(f"| {index} | {name} | {meaning} | {frame} | {units} |")
    return "\n".join(rows)


#: Each agent's ``pose`` row: what the rewards, the termination rules and ``info`` read besides the
#: observation, (name, size, meaning). ``POSE`` holds each part's first column.
POSE_LAYOUT = [
    ("pelvis_position", 3, "pelvis origin x, y, z (world, m)"),
    ("pelvis_velocity", 3, "pelvis origin velocity x, y, z (world, m/s)"),
    ("pelvis_up", 1, "z component of the pelvis' up axis (1 upright)"),
    ("torso_up", 1, "z component of the torso's up axis"),
    ("pelvis_forward", 1, "x component of the pelvis' forward axis (1 facing +x)"),
]
POSE_SLICES = _slices(POSE_LAYOUT)
POSE_SIZE = sum(size for _, size, _ in POSE_LAYOUT)
POSE = namedtuple("PoseStart", list(POSE_SLICES))(*(part.start for part in POSE_SLICES.values()))

#: Scratch space for observing: the dynamics ``Data`` and each body's centre of mass, its velocity
#: and angular velocity (world axes).
ObservationWorkspace = namedtuple("ObservationWorkspace", ["data", "com", "com_velocity", "omega"])


@njit(cache=True, inline="always")
def observation_workspace(tree, n_bodies):
    return ObservationWorkspace(make_data(tree), np.zeros((n_bodies, 3)), np.zeros((n_bodies, 3)),
                                np.zeros((n_bodies, 3)))


@njit(cache=True, inline="always")
def _observe_body(tree, workspace, q, v, rules, out, pose):
    """Fill one agent's observation parts that come from its configuration q and velocity v (all
    but ``average_velocity``, ``target_velocity`` and ``ground_contact``, from the episode's
    bookkeeping: ``observe_agent``), and its ``pose`` row."""
    data, com, com_velocity, omega = workspace
    forward_kinematics_kernel(tree, data, q, v)
    # Scalar indexing into arrays bound once: slices and lookups inside the loops would each cost
    # Numba a reference count. body_v is each body's spatial velocity (ω; v_O) in world
    # coordinates about the world origin (physics.dynamics).
    R_world, p_world, body_v, com_world = data.R_world, data.p_world, data.v, data.com_world
    bodies = rules.bodies
    pelvis, torso = bodies[0], bodies[1]
    yaw = math.atan2(R_world[pelvis, 1, 0], R_world[pelvis, 0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    out[AT.pelvis_height] = p_world[pelvis, 2]
    out[AT.pelvis_lateral] = p_world[pelvis, 1]
    out[AT.heading] = c
    out[AT.heading + 1] = s
    for r in range(3):  # gravity direction -ẑ in body coordinates: -(row 2 of R)
        out[AT.pelvis_gravity + r] = -R_world[pelvis, 2, r]
        out[AT.torso_gravity + r] = -R_world[torso, 2, r]
    n = bodies.shape[0]
    for j in range(n):
        b = bodies[j]
        com[j, 0], com[j, 1], com[j, 2] = com_world[b, 0], com_world[b, 1], com_world[b, 2]
        omega[j, 0], omega[j, 1], omega[j, 2] = body_v[b, 0], body_v[b, 1], body_v[b, 2]
        com_velocity[j, 0], com_velocity[j, 1], com_velocity[j, 2] = velocity_at_point(body_v[b], com_world[b])
    for j in range(1, n):  # positions relative to the pelvis' COM, in heading axes
        _in_heading(c, s, com[j, 0] - com[0, 0], com[j, 1] - com[0, 1], com[j, 2] - com[0, 2], out,
                    AT.body_position + 3 * (j - 1))
    for j in range(n):
        _in_heading(c, s, com_velocity[j, 0], com_velocity[j, 1], com_velocity[j, 2], out, AT.body_velocity + 3 * j)
        _in_heading(c, s, omega[j, 0], omega[j, 1], omega[j, 2], out, AT.body_angular_velocity + 3 * j)
    joint_dofs, joint_q, lower, upper = rules.joint_dofs, rules.joint_q, rules.joint_lower, rules.joint_upper
    for u in range(joint_dofs.shape[0]):
        out[AT.joint_rotation + u] = 2.0 * (q[joint_q[u]] - lower[u]) / (upper[u] - lower[u]) - 1.0
        out[AT.joint_velocity + u] = v[joint_dofs[u]]
    for r in range(3):
        pose[POSE.pelvis_position + r] = p_world[pelvis, r]
    pose[POSE.pelvis_velocity], pose[POSE.pelvis_velocity + 1], pose[POSE.pelvis_velocity + 2] = velocity_at_point(
        body_v[pelvis], p_world[pelvis])  # the pelvis origin's velocity
    pose[POSE.pelvis_up] = R_world[pelvis, 2, 2]
    pose[POSE.torso_up] = R_world[torso, 2, 2]
    pose[POSE.pelvis_forward] = R_world[pelvis, 0, 0]


@njit(cache=True, inline="always")
def _in_heading(c, s, x, y, z, out, at):
    """out[at:at + 3] = the world vector (x, y, z) in heading axes (turned by -yaw about z)."""
    out[at] = c * x + s * y
    out[at + 1] = -s * x + c * y
    out[at + 2] = z


@njit(cache=True, inline="always")
def _average_velocity(history, steps, window, control_dt):
    """v̄ = (p_now - p_then) / (m Δt) (m/s, world x and y): the pelvis' displacement over the last
    m = min(steps, window) decisions of Δt = control_dt (m = 1 at an episode's start, v̄ = 0).
    ``history`` holds the pelvis x, y at the last window + 1 decisions, oldest first."""
    span_steps = min(steps, window)
    span = max(span_steps, 1) * control_dt
    oldest = history[window - span_steps]
    return (history[window, 0] - oldest[0]) / span, (history[window, 1] - oldest[1]) / span


@no_refcount_jit  # compiled once, not inlined: both restart_kernel and _finish_agents call it
def observe_agent(tree, workspace, q, v, body_contact, rules, history, steps, clock_steps, target, out, pose):
    """Fill one agent's whole observation row and pose row; returns its average velocity v̄.
    ``steps``: decisions in the episode; ``clock_steps``: since the gait clock started."""
    _observe_body(tree, workspace, q, v, rules, out, pose)
    average_x, average_y = _average_velocity(history, steps, rules.window, rules.control_dt)
    out[AT.average_velocity] = average_x
    out[AT.average_velocity + 1] = average_y
    out[AT.target_velocity] = target
    for j in range(rules.bodies.shape[0]):
        out[AT.ground_contact + j] = body_contact[rules.bodies[j]]
    if rules.gait_period > 0.0:
        angle = 2.0 * math.pi * gait_phase(clock_steps * rules.control_dt, rules.gait_period)
        out[CLOCK_AT] = math.sin(angle)
        out[CLOCK_AT + 1] = math.cos(angle)
    return average_x, average_y


