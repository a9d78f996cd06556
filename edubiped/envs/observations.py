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
from physics.compile import no_refcount_jit
from physics.dynamics import forward_kinematics_kernel, make_data
from physics.spatial import velocity_at_point

# ---------------------------------------------------------------------------------------------
# Observations
# ---------------------------------------------------------------------------------------------
#: The observation, part by part: (name, size, meaning, frame, units). The one source: the slices,
#: the offsets the kernels write at (``AT``) and the table in docs/environment.md derive from it.
#: "heading" = world axes turned by the pelvis' yaw, so the observation does not change when the
#: biped turns about the vertical. "command" = world axes turned by the commanded heading ψ̂, which
#: starts each episode at 0 (facing +x) and turns at the commanded turn rate; the commanded path
#: starts at the pelvis and follows ψ̂ (``follow_command``). With no turn commanded these are the
#: world's axes and the forward axis. To add a part: add its row here and write it in ``_observe_body``
#: (or ``observe_agent``) at ``AT.<name>``; a test checks that every part is written.
N_BODIES = len(BODY_NAMES)
OBSERVATION_LAYOUT = [
    ("pelvis_height", 1, "pelvis origin height above the ground", "world", "m"),
    ("pelvis_lateral", 1, "distance of the pelvis off the commanded path, across the commanded heading "
     "(pelvis y when nothing turns)", "command", "m"),
    ("heading", 2, "cos and sin of the pelvis yaw from the commanded heading (the pelvis yaw when nothing "
     "turns)", "command", "1"),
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
    ("average_velocity", 2, "pelvis velocity along and across the commanded heading, averaged over the last "
     "velocity_window physics steps (paper v̄)", "command", "m/s"),
    ("target_velocity", 1, "the commanded speed along the commanded heading (paper v̂)", "command", "m/s"),
    ("ground_contact", N_BODIES, "1 if the body pressed on the ground during the last decision (paper G), "
     "pelvis first", "-", "1"),
]
OBSERVATION_SIZE = sum(size for _, size, _, _, _ in OBSERVATION_LAYOUT)
#: The optional parts, after the others and in this order, each only where the env has it, so that
#: policies trained without one keep their observation:
#: - the gait clock (``env.gait_period`` > 0): the phase φ = t / P mod 1 (t the time since the
#:   episode began or the skill last switched, P the period) is what the ``gait_contact`` reward term
#:   reads: the left foot swings for φ in [0, swing_seconds / P), the right foot half a period later;
#: - the commanded turn rate (``env.turn_rate`` set): the rate at which the commanded heading turns.
CLOCK_PART = ("gait_clock", 2, "sin and cos of the gait clock's phase 2π t / gait_period, t since the "
              "episode began or the skill last switched (only with env.gait_period > 0)", "-", "1")
TURN_PART = ("turn_rate", 1, "the commanded turn rate of the heading, counter-clockwise seen from above "
             f"(only with env.turn_rate set; at {OBSERVATION_SIZE} without a gait clock)", "world", "rad/s")
OPTIONAL_PARTS = (CLOCK_PART, TURN_PART)
CLOCK_AT = OBSERVATION_SIZE  # where the clock's sin and cos lie, when there is one
CLOCK_SLICE = slice(CLOCK_AT, CLOCK_AT + CLOCK_PART[1])


def observation_parts(gait_clock, turning):
    """The optional parts an observation has, in order: the clock with ``gait_clock``, the turn
    rate with ``turning``."""
    return [part for part, present in zip(OPTIONAL_PARTS, (gait_clock, turning)) if present]


def observation_size(gait_period, turning=False):
    """The observation's length: ``OBSERVATION_SIZE``, 2 more with a gait clock (period > 0 s) and 1
    more with a commanded turn rate."""
    return OBSERVATION_SIZE + sum(part[1] for part in observation_parts(gait_period > 0.0, turning))


def parts_of_size(n):
    """(gait clock, turn rate): which optional parts an observation of length ``n`` has; ValueError in
    one line for a length no biped observation has."""
    for gait_clock in (False, True):
        for turning in (False, True):
            if OBSERVATION_SIZE + sum(p[1] for p in observation_parts(gait_clock, turning)) == n:
                return gait_clock, turning
    raise ValueError(f"an observation of {n} values is not the biped's ({OBSERVATION_SIZE} values, 2 more "
                     "with a gait clock, 1 more with a turn rate)")


def optional_starts(gait_clock, turning):
    """{name: first index} of the optional parts an observation has."""
    starts, at = {}, OBSERVATION_SIZE
    for name, size, *_ in observation_parts(gait_clock, turning):
        starts[name] = at
        at += size
    return starts


def fit_observation(obs, obs_dim):
    """``obs`` (..., n) as a policy of ``obs_dim`` inputs reads it: unchanged when n = obs_dim; else
    without the optional parts the policy never saw (a stand trained without a gait clock acts in
    the walk's env, a walk trained without turning in a turning one); ValueError in one line where
    the policy reads a part this observation lacks."""
    n = obs.shape[-1]
    if n == obs_dim:
        return obs
    mine, theirs = parts_of_size(n), parts_of_size(obs_dim)
    missing = [part[0] for part, have, need in zip(OPTIONAL_PARTS, mine, theirs) if need and not have]
    if missing:
        raise ValueError(f"the policy observes {obs_dim} values, this observation has {n}: it lacks "
                         f"{' and '.join(missing)}; make the env with the env.gait_period and env.turn_rate "
                         "the policy was trained with")
    starts = optional_starts(*mine)
    columns = list(range(OBSERVATION_SIZE))
    for part, need in zip(OPTIONAL_PARTS, theirs):
        if need:
            columns += range(starts[part[0]], starts[part[0]] + part[1])
    return obs[..., columns]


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
    starts = dict({name: part.start for name, part in OBSERVATION_SLICES.items()}, **optional_starts(True, True))
    for name, size, meaning, frame, units in OBSERVATION_LAYOUT + list(OPTIONAL_PARTS):
        start = starts[name]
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
    ("pelvis_forward", 1, "the pelvis' forward axis along the commanded heading (1 facing it; the x component "
     "when nothing turns)"),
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
def _observe_body(tree, workspace, q, v, rules, command, out, pose):
    """Fill one agent's observation parts that come from its configuration q and velocity v (all
    but ``average_velocity``, ``target_velocity``, ``ground_contact`` and the optional parts, from
    the episode's bookkeeping: ``observe_agent``), and its ``pose`` row. ``command``: the agent's
    (ψ̂, path x, path y), the commanded heading (rad) and a point of the commanded path (m). Returns
    (the pelvis' offset off the commanded path in float64, m; cos ψ̂, sin ψ̂)."""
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
    # the commanded heading ĥ = (cos ψ̂, sin ψ̂) and its left n̂ = (-sin ψ̂, cos ψ̂): the commanded axes
    hc, hs = math.cos(command[0]), math.sin(command[0])
    out[AT.pelvis_height] = p_world[pelvis, 2]
    lateral = -hs * (p_world[pelvis, 0] - command[1]) + hc * (p_world[pelvis, 1] - command[2])
    out[AT.pelvis_lateral] = lateral
    out[AT.heading] = c * hc + s * hs  # cos(ψ - ψ̂)
    out[AT.heading + 1] = s * hc - c * hs  # sin(ψ - ψ̂)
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
    pose[POSE.pelvis_forward] = R_world[pelvis, 0, 0] * hc + R_world[pelvis, 1, 0] * hs
    return lateral, hc, hs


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


@njit(cache=True, inline="always")
def follow_command(command, turn, x, y, dt):
    """Advance one agent's commanded path by a decision of ``dt`` s: the heading ψ̂ = command[0]
    turns by ω̂ dt (``turn``, rad/s), and half way the path's point (command[1], command[2]) moves
    along the heading ĥ to the pelvis' foot point on it, P ← P + ((p - P)·ĥ) ĥ (p = (x, y), m). So the
    path turns as commanded from where the pelvis got to, and what is left of p - P, across ĥ, is
    the drift the ``deviation`` term charges. Projecting on the half-way heading, the direction of
    an arc's chord, keeps a pelvis that follows the commanded arc exactly on the path (projected on
    the turned heading it would drift by v ω dt² / 2 a decision). With ω̂ = 0 from the start, ψ̂ = 0
    and the path stays the forward axis (P on y = 0): the drift is the pelvis' y."""
    command[0] += 0.5 * turn * dt
    hc, hs = math.cos(command[0]), math.sin(command[0])
    along = (x - command[1]) * hc + (y - command[2]) * hs
    command[1] += along * hc
    command[2] += along * hs
    command[0] += 0.5 * turn * dt


@no_refcount_jit  # compiled once, not inlined: both restart_kernel and _finish_agents call it
def observe_agent(tree, workspace, q, v, body_contact, rules, history, steps, clock_phase, target, command, turn,
                  out, pose):
    """Fill one agent's whole observation row and pose row; returns its average velocity v̄ along
    and across the commanded heading ψ̂ = command[0] (m/s) and its offset off the commanded path (m). ``steps``: decisions in the episode;
    ``clock_phase``: the gait clock's phase in [0, 1); ``target``, ``turn``: the commanded speed (m/s)
    and turn rate (rad/s); ``command``: (ψ̂, the commanded path's point x, y)."""
    lateral, hc, hs = _observe_body(tree, workspace, q, v, rules, command, out, pose)
    world_x, world_y = _average_velocity(history, steps, rules.window, rules.control_dt)
    average_x, average_y = hc * world_x + hs * world_y, -hs * world_x + hc * world_y
    out[AT.average_velocity] = average_x
    out[AT.average_velocity + 1] = average_y
    out[AT.target_velocity] = target
    for j in range(rules.bodies.shape[0]):
        out[AT.ground_contact + j] = body_contact[rules.bodies[j]]
    if rules.gait_period > 0.0:
        angle = 2.0 * math.pi * clock_phase
        out[CLOCK_AT] = math.sin(angle)
        out[CLOCK_AT + 1] = math.cos(angle)
    if rules.turn_at >= 0:
        out[rules.turn_at] = turn
    return average_x, average_y, lateral


