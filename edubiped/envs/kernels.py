"""The compiled work of one env decision, before and after the physics call.

``begin_decision_kernel`` maps the actions to PD targets and counts the pushes down; after
``physics.step``, ``finish_agents_kernel`` observes every agent, detects touchdowns, applies the
termination rules, and ``reward_kernel`` sums the reward terms (``edubiped.envs.rewards``).
``restart_kernel`` starts new episodes.
"""
from collections import namedtuple

import numpy as np
from numba import njit, prange

import physics
from edubiped.envs import rewards
from edubiped.envs.observations import AT, POSE, follow_command, observation_workspace, observe_agent
from physics.compile import no_refcount_jit
from physics.model import Tree

# How the kernels stay cheap to call. Numba types a namedtuple argument with Python code on every
# call (about 0.1 µs a field: 5 µs for the model's tree of 45), a plain tuple in C; so the kernels
# take their namedtuples as plain tuples of fields and rebuild them, which costs nothing compiled.
# And the per-agent helpers are inlined (``inline="always"``): a call that passes the tree and the
# rules costs Numba a reference count on each of their arrays, for every agent.

#: The constants the decision kernels read: the biped's layout and the configuration's rules.
DecisionRules = namedtuple("DecisionRules", [
    "bodies",  # (8,) body indices of biped.BODY_NAMES, pelvis first
    "feet",  # (2,) positions of the left and right foot in ``bodies``
    "joint_dofs", "joint_lower", "joint_upper",  # (nu,) actuated degrees of freedom, their limits (rad)
    "joint_q",  # (nu,) where each actuated joint's angle is in q
    "hip_pitch",  # (2,) positions of the left and right hip pitch among the actuated joints
    "action_low", "action_high",  # (nu,) rad: the ends of each joint's action range
    "control_dt",  # s per decision
    "window",  # decisions the average velocity spans
    "random_pushes",  # bool: push_force > 0
    # Per skill s (the env's skills, indexed by each agent's active skill ``agent_skill[k]``):
    "termination_height",  # (S,) m
    "min_torso_up",  # (S,) cos(termination_angle): the torso's up axis z below this ends the episode
    "terminate_on_contact",  # bool
    "episode_steps",  # decisions before truncation
    "height_threshold", "episode_seconds",  # m, s: read by the reward terms
    "swing_seconds",  # s: the air time a step should last (the air_time and gait_contact terms)
    "gait_period",  # s: the gait clock's stride period (0 = no clock, and no gait_clock observed)
    "cadence_exponent",  # α of rewards.clock_period: 0, the period is gait_period; > 0, it follows the speed
    "clock_pauses",  # bool: the clock stands still while the commanded speed and turn rate are 0 (a stand)
    "turn_at",  # where the observation holds the commanded turn rate (-1: it does not)
    "yaw_smoothing",  # Δt / τ: the share of a decision in the yaw rate's running average (TURN_AVERAGE_SECONDS)
    # the skills' reward compositions (rewards.skill_weight_tables): the union of their terms
    # (positions in TERMS), and per skill the union rows of its terms, their weights, their count
    "term_positions", "skill_term_rows", "skill_term_weights", "skill_term_counts",
])

#: One decision's results per agent, written by ``finish_agents_kernel`` and ``reward_kernel`` into
#: arrays made once.
DecisionOutput = namedtuple("DecisionOutput", [
    "reward",  # (N,)
    "term_values",  # (len(rewards.TERMS), N): every term, unweighted
    "weighted_terms",  # (configured terms, N): weight · term, in the configuration's order
    "fell",  # (N,) bool: terminated by the termination rules
    "unstable",  # (N,) bool: the physics blew up
    "truncated",  # (N,) bool: the time limit, or unstable
    "done",  # (N,) bool: fell or truncated
    "time",  # (N,) s since the episode began
    # what the reward terms read besides ``pose`` (see rewards.RewardState):
    "average_velocity",  # (N, 2) m/s
    "feet_contact",  # (N, 2) bool
    "touchdown_alternates",  # (N,) bool
    "touchdown_air_time",  # (N, 2) s: per foot, how long it was in the air if it touched down now, else 0
    "hip_pitch_velocity",  # (N, 2) rad/s
    "clock_phase",  # (N,) the gait clock's phase in [0, 1), 0 when the episode began or the skill switched
    "path_lateral",  # (N,) m: the pelvis' drift off the commanded path, across the commanded heading
    "pelvis_speed",  # (N,) m/s: the pelvis' horizontal speed at the decision
    "yaw_rate",  # (N,) rad/s: the pelvis' yaw rate, its running average over about TURN_AVERAGE_SECONDS
])

#: τ (s) of the yaw rate's running average that the ``turn`` reward term reads, ω̄ ← ω̄ + (Δt / τ)(ω_z - ω̄):
#: the pelvis swings about the vertical with every stride (the shipped walk, straight on: mean |ω_z|
#: 0.27 rad/s), and averaged over half a stride what is left is 0.047 rad/s, under the commands' 0.1.
TURN_AVERAGE_SECONDS = 0.5


@njit(cache=True)
def restart_kernel(tree_fields, agents, start_noise, q, v, body_contact, rules_fields, drive_target,
                   external_force, history, steps, episode_return, last_touchdown, feet_before, foot_air_time,
                   push_left, target, turn, command, yaw_average, clock_phase, obs, pose):
    """Start the episodes of ``agents``, already reset in the scene to the ready stance at rest:
    add ``start_noise[k]`` (joint angles, rad, then rates, rad/s) to the actuated joints, PD targets
    at the middle of the action ranges, no push, the start position all through ``history``, the
    commanded path from there along +x, no step, return or touchdown yet; then observe them
    (``obs``, ``pose``)."""
    tree, rules = Tree(*tree_fields), DecisionRules(*rules_fields)
    workspace = observation_workspace(tree, rules.bodies.shape[0])
    low, high = rules.action_low, rules.action_high
    for k in agents:
        for u in range(rules.joint_dofs.shape[0]):
            q[k, rules.joint_q[u]] += start_noise[k, 0, u]
            v[k, rules.joint_dofs[u]] = start_noise[k, 1, u]
        for j in range(low.shape[0]):
            drive_target[k, j] = 0.5 * (low[j] + high[j])
        external_force[k] = 0.0
        push_left[k] = 0.0
        for i in range(rules.window + 1):  # element by element: an array assignment would
            history[k, i, 0], history[k, i, 1] = q[k, 0], q[k, 1]  # compile numba's shape checks
        steps[k] = 0
        episode_return[k] = 0.0
        last_touchdown[k] = -1
        feet_before[k] = False
        foot_air_time[k] = 0.0
        command[k, 0], command[k, 1], command[k, 2] = 0.0, q[k, 0], q[k, 1]
        yaw_average[k] = 0.0
        clock_phase[k] = 0.0
        observe_agent(tree, workspace, q[k], v[k], body_contact[k], rules, history[k], steps[k], clock_phase[k], target[k],
                      command[k], turn[k], obs[k], pose[k])


@njit(cache=True)
def begin_decision_kernel(actions, rules_fields, clipped, drive_target, push_left, next_push, external_force,
                          push_due):
    """Before the physics of a decision: clip the actions to [-1, 1] (into ``clipped``) and set the
    PD targets, target = low + ½(a + 1)(high - low) (rad, within each joint's action range); count
    down the pushes under way (s), ending those that are over, and with random pushes on, the waits
    for the next one. Returns how many agents are due a random push (flagged in ``push_due``)."""
    rules = DecisionRules(*rules_fields)
    low, high = rules.action_low, rules.action_high
    pelvis = rules.bodies[0]
    due = 0
    for k in range(actions.shape[0]):
        for j in range(actions.shape[1]):
            a = min(max(actions[k, j], -1.0), 1.0)
            clipped[k, j] = a
            drive_target[k, j] = low[j] + 0.5 * (a + 1.0) * (high[j] - low[j])
        push_due[k] = False
        if push_left[k] > 0.0:
            push_left[k] -= rules.control_dt
            if push_left[k] <= 0.0:
                external_force[k, pelvis] = 0.0
        elif rules.random_pushes:
            next_push[k] -= rules.control_dt
            if next_push[k] <= 0.0:
                push_due[k] = True
                due += 1
    return due


@njit(cache=True, inline="always")
def _touchdowns(left, right, feet_before, last_touchdown, air_time, touchdown_air_time, dt):
    """A foot touches down when it is on the ground now and was not at the last decision. Returns
    (whether this touchdown alternates: a foot landed and the other was the last to land, which
    foot landed last: 0 left, 1 right, -1 none yet; both landing at once changes nothing) and
    records the feet in ``feet_before`` (left, right). ``air_time`` (s) counts each foot's time off
    the ground in decisions of ``dt`` s; at a touchdown ``touchdown_air_time`` gets it (else 0)."""
    down_left = left and not feet_before[0]
    down_right = right and not feet_before[1]
    alternates = (down_left and last_touchdown == 1) or (down_right and last_touchdown == 0)
    if down_left and not down_right:
        last_touchdown = 0
    elif down_right and not down_left:
        last_touchdown = 1
    feet_before[0] = left
    feet_before[1] = right
    for side in range(2):
        on_ground, landed = (left, down_left) if side == 0 else (right, down_right)
        touchdown_air_time[side] = air_time[side] if landed else 0.0
        air_time[side] = 0.0 if on_ground else air_time[side] + dt
    return alternates, last_touchdown


@njit(cache=True, inline="always")
def _fell(pelvis_height, torso_up, non_foot_contact, rules, skill):
    """The paper's early termination: the pelvis below termination_height, the torso tilted beyond
    termination_angle (both those of the agent's active ``skill``), or (with terminate_on_contact) a
    body other than the feet on the ground."""
    return (pelvis_height < rules.termination_height[skill] or torso_up < rules.min_torso_up[skill]
            or (rules.terminate_on_contact and non_foot_contact))


@no_refcount_jit
def _finish_agents(first, last, tree_fields, rules_fields, out_fields, workspace, blown_up_row, q, v, status,
                   body_contact, history, steps, target, turn, command, yaw_average, clock_phase, last_touchdown,
                   feet_before, foot_air_time, obs, pose, agent_skill, switch_step):
    """After the physics of a decision, for agents first..last-1: count the decision, record the
    pelvis position in ``history``, advance the commanded path (``follow_command``), observe (``obs``,
    ``pose``), detect touchdowns, apply the
    termination rules and the time limit, and gather what the reward terms read (``out``, a
    DecisionOutput). A blown-up agent (status not OK) keeps its last good observation and is
    truncated, not terminated: not its fault (``reward_kernel`` gives it reward 0)."""
    tree, rules, out = Tree(*tree_fields), DecisionRules(*rules_fields), DecisionOutput(*out_fields)
    bodies, hip_pitch, window = rules.bodies, rules.hip_pitch, rules.window
    left_foot, right_foot = bodies[rules.feet[0]], bodies[rules.feet[1]]
    time, fell, unstable, truncated, done = out.time, out.fell, out.unstable, out.truncated, out.done
    average_velocity, feet_contact = out.average_velocity, out.feet_contact
    touchdown_alternates, hip_pitch_velocity = out.touchdown_alternates, out.hip_pitch_velocity
    for k in range(first, last):
        unstable[k] = status[k] != physics.OK
        steps[k] += 1
        time[k] = steps[k] * rules.control_dt
        at_rest = rules.clock_pauses and target[k] == 0.0 and turn[k] == 0.0
        if rules.gait_period > 0.0 and not at_rest:  # (at rest the phase keeps its value)
            if rules.cadence_exponent > 0.0:  # a decision's share of the stride at the commanded speed
                period = rewards.clock_period(rules.gait_period, rules.cadence_exponent, target[k])
                clock_phase[k] = (clock_phase[k] + rules.control_dt / period) % 1.0
            else:  # the gait clock restarts at a switch of skill
                clock_steps = steps[k] - max(switch_step[k], 0)
                clock_phase[k] = rewards.gait_phase(clock_steps * rules.control_dt, rules.gait_period)
        out.clock_phase[k] = clock_phase[k]
        for i in range(window):  # one decision older, the newest position last
            history[k, i, 0], history[k, i, 1] = history[k, i + 1, 0], history[k, i + 1, 1]
        history[k, window, 0], history[k, window, 1] = q[k, 0], q[k, 1]
        follow_command(command[k], turn[k], q[k, 0], q[k, 1], rules.control_dt)
        row = blown_up_row if unstable[k] else obs[k]  # a blown-up agent's observation goes to scratch
        average_velocity[k, 0], average_velocity[k, 1], out.path_lateral[k] = observe_agent(
            tree, workspace, q[k], v[k], body_contact[k], rules, history[k], steps[k], clock_phase[k], target[k],
            command[k], turn[k], row, pose[k])
        # the pelvis' ω_z (heading axes keep the world's z), averaged
        yaw_average[k] += rules.yaw_smoothing * (row[AT.body_angular_velocity + 2] - yaw_average[k])
        out.yaw_rate[k] = yaw_average[k]
        out.pelvis_speed[k] = np.hypot(row[AT.body_velocity], row[AT.body_velocity + 1])  # heading axes: z is z
        for side in range(2):  # the rates as the policy sees them (float32)
            hip_pitch_velocity[k, side] = row[AT.joint_velocity + hip_pitch[side]]
        left, right = body_contact[k, left_foot], body_contact[k, right_foot]
        feet_contact[k, 0], feet_contact[k, 1] = left, right
        touchdown_alternates[k], last_touchdown[k] = _touchdowns(left, right, feet_before[k], last_touchdown[k],
                                                                 foot_air_time[k], out.touchdown_air_time[k],
                                                                 rules.control_dt)
        non_foot_contact = False
        for b in bodies:
            if b != left_foot and b != right_foot and body_contact[k, b]:
                non_foot_contact = True
        fell[k] = not unstable[k] and _fell(pose[k, POSE.pelvis_position + 2], pose[k, POSE.torso_up],
                                            non_foot_contact, rules, agent_skill[k])
        truncated[k] = unstable[k] or (steps[k] >= rules.episode_steps and not fell[k])
        done[k] = fell[k] or truncated[k]


@njit(cache=True)
def finish_agents_kernel(first, last, tree_fields, rules_fields, out_fields, q, v, status, body_contact,
                         history, steps, target, turn, command, yaw_average, clock_phase, last_touchdown,
                         feet_before, foot_air_time, obs, pose, agent_skill, switch_step):
    """``_finish_agents`` for agents first..last-1 with a fresh workspace: it allocates nothing
    itself, so it runs without Numba's reference counting (``physics.compile``)."""
    workspace = observation_workspace(Tree(*tree_fields), DecisionRules(*rules_fields).bodies.shape[0])
    _finish_agents(first, last, tree_fields, rules_fields, out_fields, workspace, np.empty(obs.shape[1], obs.dtype),
                   q, v, status, body_contact, history, steps, target, turn, command, yaw_average, clock_phase,
                   last_touchdown, feet_before, foot_air_time, obs, pose, agent_skill, switch_step)


@njit(cache=True, parallel=True)
def finish_agents_parallel_kernel(n_chunks, tree_fields, rules_fields, out_fields, q, v, status, body_contact,
                                  history, steps, target, turn, command, yaw_average, clock_phase, last_touchdown,
                                  feet_before, foot_air_time, obs, pose, agent_skill, switch_step):
    """``finish_agents_kernel`` for all agents, in ``n_chunks`` chunks spread over numba's threads.
    Compiled only when first used with several agents and threads, as the physics' parallel stepper."""
    n = q.shape[0]
    for chunk in prange(n_chunks):
        finish_agents_kernel(chunk * n // n_chunks, (chunk + 1) * n // n_chunks, tree_fields, rules_fields,
                             out_fields, q, v, status, body_contact, history, steps, target, turn, command,
                             yaw_average, clock_phase, last_touchdown, feet_before, foot_air_time, obs, pose, agent_skill,
                             switch_step)


@njit(cache=True)
def reward_kernel(rules_fields, out_fields, actions, previous_actions, target, turn, pose, episode_return, agent_skill):
    """The reward of every agent for the decision ``finish_agents_kernel`` judged, by the reward
    composition of its active skill (``edubiped.envs.rewards``; 0 for a blown-up agent), written to
    ``out`` and added to ``episode_return``; then ``actions`` become the ``previous_actions`` of the
    next decision. Returns how many agents' episodes ended."""
    rules, out = DecisionRules(*rules_fields), DecisionOutput(*out_fields)
    state = rewards.RewardState(
        average_velocity=out.average_velocity, target_velocity=target, yaw_rate=out.yaw_rate, turn_rate=turn,
        pelvis_up=pose[:, POSE.pelvis_up], torso_up=pose[:, POSE.torso_up], pelvis_forward=pose[:, POSE.pelvis_forward],
        pelvis_height=pose[:, POSE.pelvis_position + 2], pelvis_lateral=out.path_lateral,
        pelvis_speed=out.pelvis_speed, feet_contact=out.feet_contact, touchdown_alternates=out.touchdown_alternates,
        touchdown_air_time=out.touchdown_air_time, swing_seconds=rules.swing_seconds, gait_period=rules.gait_period,
        cadence_exponent=rules.cadence_exponent,
        hip_pitch_velocity=out.hip_pitch_velocity, actions=actions, previous_actions=previous_actions,
        time_alive=out.time, clock_phase=out.clock_phase,
        terminated=out.fell, height_threshold=rules.height_threshold, episode_seconds=rules.episode_seconds)
    reward, weighted = out.reward, out.weighted_terms
    rewards.skill_weighted_sum(rules.term_positions, rules.skill_term_rows, rules.skill_term_weights,
                               rules.skill_term_counts, agent_skill, state, out.term_values, weighted, reward)
    for k in range(reward.shape[0]):
        if out.unstable[k]:
            reward[k] = 0.0
            weighted[:, k] = 0.0
        episode_return[k] += reward[k]
        for j in range(actions.shape[1]):
            previous_actions[k, j] = actions[k, j]
    ended = 0
    for k in range(reward.shape[0]):
        ended += out.done[k]
    return ended


