"""Reward terms of the seed paper (section 5.2.2 and the RobotAgent utilities of section 10.3).

Each term is a small function ``term(state, k)`` giving agent k's *signed* contribution before
weighting: bonuses are >= 0, penalties <= 0. A skill's reward is

    r_k = Σ_term  weight_term · term(state, k)        (weights >= 0, from the configuration)

The paper's eq. 3:  r = E_v + E_u + E_p + E_t - D_limb - D_a - D_l - D_h  (walk), and an extra
penalty D_T when an agent is terminated early. ``WALK`` and ``STAND`` below are the weights of the
paper's two listings; ``info["reward_terms"]`` holds each weighted term, so they sum to the reward.

``RewardState`` gathers what the terms read; every array field has one entry per agent. A term is
declared once, with ``@reward_term``: its function's name is its name in ``TERMS``, its weight key in
the configuration and its column in ``info["reward_terms"]``; ``evaluate_terms`` (a loop over
``TERMS``, which Numba compiles written out, one direct call per term) and everything after it
derive from ``TERMS``. Adding a term that reads what ``RewardState`` already holds is one edit: a
decorated function in this file (docs/environment.md shows one).

The terms are compiled with Numba, so the environment evaluates them inside its own compiled step
(they are still plain functions: call them from Python with a ``RewardState`` of NumPy arrays, or use
``compute`` for every agent at once). They work on one agent's numbers, not on arrays, and are
inlined (``inline="always"``) into the code that calls them: array expressions and one compiled
piece per term would each cost seconds of compiling on the first run.
"""
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import overload


class RewardState(NamedTuple):
    average_velocity: np.ndarray  # (N, 2) m/s: pelvis velocity along, across the commanded heading, averaged
    target_velocity: np.ndarray  # (N,) m/s: the commanded speed along the commanded heading
    yaw_rate: np.ndarray  # (N,) rad/s: the pelvis' angular velocity about the vertical
    turn_rate: np.ndarray  # (N,) rad/s: the commanded turn rate
    pelvis_up: np.ndarray  # (N,) z component of the pelvis' up axis (1 upright, -1 upside down)
    torso_up: np.ndarray  # (N,) same for the torso
    pelvis_forward: np.ndarray  # (N,) the pelvis' forward axis along the commanded heading (1 facing it)
    pelvis_height: np.ndarray  # (N,) m
    pelvis_lateral: np.ndarray  # (N,) m: the distance off the commanded path (pelvis y when nothing turns)
    pelvis_speed: np.ndarray  # (N,) m/s: the pelvis' horizontal speed at the decision (not averaged)
    feet_contact: np.ndarray  # (N, 2) bool: left, right foot on the ground
    touchdown_alternates: np.ndarray  # (N,) bool: a foot touched down and it was not the last one to
    touchdown_air_time: np.ndarray  # (N, 2) s: left, right foot's time in the air if it touched down now, else 0
    hip_pitch_velocity: np.ndarray  # (N, 2) rad/s: left, right hip pitch rates
    actions: np.ndarray  # (N, nu) in [-1, 1]
    previous_actions: np.ndarray  # (N, nu) the decision before's actions (0, the middle of each range, at a start)
    time_alive: np.ndarray  # (N,) s since the episode began
    clock_phase: np.ndarray  # (N,) the gait clock's phase φ in [0, 1) (gait_phase; 0 at the start or a switch)
    terminated: np.ndarray  # (N,) bool: ended early this step (fell)
    height_threshold: float  # m: the pelvis height under which the height penalty starts
    episode_seconds: float  # s: the time limit, to scale the time-alive bonus
    swing_seconds: float  # s: the air time a step should last (air_time, gait_contact)
    gait_period: float  # s: the gait clock's stride period (gait_contact; 0 = no clock)
    cadence_exponent: float = 0.0  # α of clock_period: > 0, the stride and its swing follow the commanded speed


def standing_state(n, **fields):
    """A ``RewardState`` of ``n`` agents standing still and upright on both feet, facing +x, asked to
    walk straight on at 1 m/s, with every field given in ``fields`` instead (for tests and exercises)::

        s = standing_state(2, pelvis_height=np.array([0.9, 0.4]))
        TERMS["height"](s, 1)   # -0.5: the pelvis 0.4 m below the 0.8 m threshold, over 0.8
    """
    state = dict(
        average_velocity=np.zeros((n, 2)), target_velocity=np.ones(n), yaw_rate=np.zeros(n), turn_rate=np.zeros(n),
        pelvis_up=np.ones(n), torso_up=np.ones(n),
        pelvis_forward=np.ones(n), pelvis_height=np.full(n, 0.95), pelvis_lateral=np.zeros(n),
        pelvis_speed=np.zeros(n),
        feet_contact=np.ones((n, 2), bool), touchdown_alternates=np.zeros(n, bool),
        touchdown_air_time=np.zeros((n, 2)), hip_pitch_velocity=np.zeros((n, 2)), actions=np.zeros((n, 14)),
        previous_actions=np.zeros((n, 14)),
        time_alive=np.zeros(n), clock_phase=np.zeros(n), terminated=np.zeros(n, bool), height_threshold=0.8,
        episode_seconds=30.0, swing_seconds=0.4, gait_period=0.0, cadence_exponent=0.0)
    unknown = set(fields) - set(state)
    if unknown:
        raise ValueError(f"unknown RewardState field(s) {sorted(unknown)}; valid: {', '.join(RewardState._fields)}")
    state.update(fields)
    return RewardState(**state)


#: Every term by name, in declaration order (the rows of ``evaluate_terms``).
TERMS = {}
_SEALED = False


def reward_term(function):
    """Declare a reward term ``function(state, k) -> float``: compile it (inlined where it is used)
    and register it in ``TERMS`` under its name, which is also its weight key. Only in this file:
    ``evaluate_terms`` is compiled over the terms declared here, and a term added later would be in
    ``TERMS`` but never evaluated."""
    if _SEALED:
        raise RuntimeError(f"reward term {function.__name__!r}: declare reward terms in edubiped/envs/rewards.py "
                           "(the env's compiled step is built over the terms declared there)")
    term = njit(cache=True, inline="always")(function)
    TERMS[function.__name__] = term
    return term


@reward_term
def velocity(s, k):
    """E_v = -|v̄_x - v̂|: match the commanded speed (m/s) with the averaged velocity along the commanded
    heading (+x when nothing turns)."""
    return -abs(s.average_velocity[k, 0] - s.target_velocity[k])


@reward_term
def turn(s, k):
    """-|ω_z - ω̂|: match the commanded turn rate (rad/s) with the pelvis' yaw rate.

    With the forward term (facing the commanded heading) and the deviation (off the commanded path),
    the joystick walk's way to turn: Rudin et al. 2022's yaw-rate tracking, as an absolute error."""
    return -abs(s.yaw_rate[k] - s.turn_rate[k])


@reward_term
def lateral_velocity(s, k):
    """-|v̄_y|: the averaged velocity across the commanded heading (m/s), which E_v leaves free.

    In the stand's reward, so that it stays where it stands instead of stepping aside."""
    return -abs(s.average_velocity[k, 1])


STILLNESS_SPEED = 0.2  # m/s: the pelvis speed at which the stillness bonus has fallen to e^-1


@reward_term
def stillness(s, k):
    """exp(-(|v_xy| / 0.2 m/s)²): 1 with the pelvis at rest, e^-1 at 0.2 m/s in any direction (|v_xy| its
    horizontal speed at the decision, m/s).

    The averaged velocity of E_v and the lateral term forgives a stand that shifts its weight from
    foot to foot and steps in place, for it averages out over the window; this term does not. A bonus
    (Rudin et al. 2022's tracking kernel), not a penalty: as -|v_xy| with weight 4, a stand just
    switched from a 1 m/s walk earned about -4.5 a step, less than falling at once (-1), and the
    stand and walk trained beside it fell three times as often after 2M steps as at the start."""
    return np.exp(-(s.pelvis_speed[k] / STILLNESS_SPEED) ** 2)


@reward_term
def upright(s, k):
    """E_u = ½ (up_pelvis · ẑ + up_torso · ẑ): 1 standing upright, 0 lying flat, -1 upside down."""
    return 0.5 * (s.pelvis_up[k] + s.torso_up[k])


@reward_term
def forward(s, k):
    """Forward bonus = forward_pelvis · ĥ: 1 facing the commanded heading ĥ (+x when nothing turns), -1
    facing back."""
    return s.pelvis_forward[k]


@reward_term
def phase_bonus(s, k):
    """E_p = 1 on a step where a foot touches down and the other foot was the last to touch down
    (one foot after the other), else 0."""
    return 1.0 if s.touchdown_alternates[k] else 0.0


@reward_term
def phase_penalty(s, k):
    """-1 while both feet are on the ground (the paper's phase bonus used as a penalty)."""
    return -1.0 if s.feet_contact[k, 0] and s.feet_contact[k, 1] else 0.0


@reward_term
def air_time(s, k):
    """Σ_feet [min(t_air, 2 t_s) - t_s] at each touchdown: a step whose foot was in the air t_air >= t_s
    (s, swing_seconds; where the clock's cadence follows the commanded speed, its swing at that speed,
    swing_seconds P(v̂) / P₀) earns, a shorter one (a shuffle) costs. Rudin et al. 2022's
    feet-air-time reward, capped at 2 t_s so that standing on one leg does not pay."""
    swing = s.swing_seconds
    if s.cadence_exponent > 0.0 and s.gait_period > 0.0:  # the clock's swing lasts its share of a shorter stride
        swing *= clock_period(s.gait_period, s.cadence_exponent, s.target_velocity[k]) / s.gait_period
    total = 0.0
    for side in range(2):
        t_air = s.touchdown_air_time[k, side]
        if t_air > 0.0:
            total += min(t_air, 2.0 * swing) - swing
    return total


@reward_term
def flight(s, k):
    """-1 while both feet are off the ground: walking has no flight phase (running and hopping do)."""
    return -1.0 if not s.feet_contact[k, 0] and not s.feet_contact[k, 1] else 0.0


@njit(cache=True, inline="always")
def gait_phase(clock_time, gait_period):
    """φ = t / P mod 1: where in its stride of P s (gait_period) the gait clock is t s after it started
    (the episode's start, or the last switch of skill: a walk begun from a stand starts its stride
    as at an episode's start)."""
    return (clock_time / gait_period) % 1.0


#: m/s: the speed at which the clock's period is env.gait_period when the cadence follows the
#: commanded speed (env.gait_cadence_exponent > 0), and the slowest it follows.
CADENCE_REFERENCE_SPEED = 1.0
CADENCE_SLOWEST = 0.25


@njit(cache=True, inline="always")
def clock_period(gait_period, cadence_exponent, speed):
    """P(v̂) = P₀ (v₀ / max(|v̂|, v_min))^α (s): the stride period at the commanded speed v̂ (m/s), P₀ =
    gait_period at v₀ = CADENCE_REFERENCE_SPEED. People lengthen and quicken their stride together,
    cadence growing about as the square root of speed (α = 0.5); α = 0 keeps P₀ at every speed."""
    return gait_period * (CADENCE_REFERENCE_SPEED / max(abs(speed), CADENCE_SLOWEST)) ** cadence_exponent


def ramped_cadence_exponent(env_config, env_steps):
    """α of ``clock_period`` in training after ``env_steps`` env steps: α_n = α · min(n / N, 1), from 0
    to ``gait_cadence_exponent`` α over the run's first ``gait_cadence_ramp`` N env steps (N = 0: α
    throughout). A walk trained at a stride a second (α = 0) meets a cadence that departs from it a
    little at a time instead of at once.

    >>> ramped_cadence_exponent({"gait_cadence_exponent": 1.0, "gait_cadence_ramp": 400}, 100)
    0.25
    """
    exponent, ramp = float(env_config.get("gait_cadence_exponent", 0.0)), int(env_config.get("gait_cadence_ramp", 0))
    return exponent if ramp <= 0 else exponent * min(env_steps / ramp, 1.0)


@reward_term
def gait_contact(s, k):
    """Σ_feet ±½: +½ for a foot whose contact is the clock's (the left swings for φ < t_s / P, the right
    half a stride later, else stands), -½ for one that is not; 0 without a clock (P = 0). The periodic
    reward of Siekmann et al. 2021 ("Sim-to-Real Learning of All Common Bipedal Gaits via Periodic
    Reward Composition") in its simplest, binary form: it sets the cadence to 1 / P strides a second."""
    if s.gait_period <= 0.0:
        return 0.0
    phase = s.clock_phase[k]
    swing_share = s.swing_seconds / s.gait_period
    total = 0.0
    for side in range(2):
        swings = (phase + 0.5 * side) % 1.0 < swing_share
        total += 0.5 if s.feet_contact[k, side] != swings else -0.5
    return total


@reward_term
def time_alive(s, k):
    """E_t = t / T: a small bonus that grows with the time alive t (s), up to 1 at the time limit T."""
    return min(s.time_alive[k] / s.episode_seconds, 1.0)


@reward_term
def limb(s, k):
    """-D_limb = -min(0.5, 0.1 |q̇_hip,left + q̇_hip,right|): legs should swing in anti-phase
    (opposite hip pitch rates, rad/s); at most 0.5, as the paper's ``_limbPenalty``."""
    return -min(0.5, 0.1 * abs(s.hip_pitch_velocity[k, 0] + s.hip_pitch_velocity[k, 1]))


@reward_term
def effort(s, k):
    """-D_a = -mean(a²) over the actuated joints: discourages high actuation and shaky motion."""
    total = 0.0
    for a in s.actions[k]:
        total += a * a
    return -total / s.actions.shape[1]


@reward_term
def action_rate(s, k):
    """-mean((a - a_prev)²) over the actuated joints: the actions' change since the last decision.

    a_prev is the last decision's actions (0, the middle of each joint's range, at an episode's
    start); a change moves the joint's PD target by the same share of its range. A stand rewarded for keeping still learned to tap its feet at the decision rate (about ten
    lift-offs a second): each tap moves its targets and back between two decisions, which this
    charges and a still stand does not pay. Rudin et al. 2022's action-rate penalty, as a mean over
    the joints like the effort term."""
    total = 0.0
    for j in range(s.actions.shape[1]):
        change = s.actions[k, j] - s.previous_actions[k, j]
        total += change * change
    return -total / s.actions.shape[1]


@reward_term
def joints_at_limit(s, k):
    """-D_l = -(fraction of actions with |a| > 0.95): joints driven to their range's end."""
    at_limit = 0
    for a in s.actions[k]:
        at_limit += abs(a) > 0.95
    return -at_limit / s.actions.shape[1]


@reward_term
def height(s, k):
    """-D_h = -max(0, h_threshold - h_pelvis) / h_threshold: the pelvis sinking below a height (m)."""
    return -max(0.0, s.height_threshold - s.pelvis_height[k]) / s.height_threshold


@reward_term
def deviation(s, k):
    """-|y_pelvis|: distance (m) off the commanded path (the forward axis when nothing turns)."""
    return -abs(s.pelvis_lateral[k])


@reward_term
def termination(s, k):
    """-D_T = -1 on the step an agent is terminated before its episode's end."""
    return -1.0 if s.terminated[k] else 0.0


_SEALED = True  # every term is declared above: TERMS is complete


def evaluate_terms(s, values):
    """Every term of ``TERMS``, unweighted: ``values[i, k]`` is the i-th term for agent k.

    From Python this loop runs as written; in compiled code (the env's step) Numba runs the same loop
    written out, one line per term, which ``_evaluate_terms_compiled`` generates from ``TERMS``.
    """
    for k in range(values.shape[1]):
        for i, term in enumerate(TERMS.values()):
            values[i, k] = term(s, k)


@overload(evaluate_terms, inline="always")
def _evaluate_terms_compiled(s, values):
    """Numba cannot loop over a table of functions, so it compiles this one, generated from ``TERMS``
    when it compiles: ``values[i, k] = <i-th term>(s, k)`` for every term (direct calls, inlined)."""
    lines = ["def evaluate(s, values):", "    for k in range(values.shape[1]):"]
    lines += [f"        values[{i}, k] = {name}(s, k)" for i, name in enumerate(TERMS)]
    namespace = dict(TERMS)
    exec("\n".join(lines), namespace)
    return namespace["evaluate"]


#: The paper's walk reward (its listing, section 5.2.2), plus the deviation penalty of 10.3.
#: The paper gives the terms, not their weights. These keep a standing agent's reward positive
#: (-1 + 1 + 0.5 = +0.5 per step at v̄ = 0, v̂ = 1), so that falling early never pays: with
#: E_v <= 0 dominating, a learner finds that ending the episode quickly is the best it can do.
#: ``paper.toml`` trains with it (``reward = "paper_walk"``).
PAPER_WALK = {"velocity": 1.0, "upright": 1.0, "forward": 0.5, "phase_bonus": 0.5, "time_alive": 1.0,
              "limb": 0.2, "effort": 0.05, "joints_at_limit": 0.1, "height": 1.0, "deviation": 0.2,
              "termination": 1.0}
#: The walk skill's reward: the paper's with a gait. Its phase bonus pays per touchdown, so a
#: shuffle earns most; in its place the air time pays steps of swing_seconds and more and costs
#: shorter ones, the flight term keeps a foot down, and the deviation weighs more (measured in
#: docs/results.md: at 3M steps 2.2 strides per second per foot instead of 6.4). ``gait_contact``
#: is 0 without a gait clock (env.gait_period = 0); with one the walk follows it. The velocity term
#: weighs 2: with 1 a walk that balances in 3M steps goes 0.46 m/s, with 2 0.57 (the same run
#: otherwise: walk.toml's clock, network and noise schedule, curriculum off; docs/results.md).
WALK = {**{name: weight for name, weight in PAPER_WALK.items() if name != "phase_bonus"},
        "velocity": 2.0, "deviation": 0.5, "air_time": 2.0, "flight": 1.0, "gait_contact": 1.0}
#: The stand policy's reward (paper listing, section 5.2.2), and the sideways velocity, which E_v
#: leaves free. Not enough alone: stands trained beside the clock walker drifted aside at 0.26 m/s
#: without it, 0.23 with it (the shipped biped's second stage, docs/results.md).
STAND = {"upright": 1.0, "forward": 0.5, "time_alive": 1.0, "velocity": 1.0, "lateral_velocity": 1.0,
         "effort": 0.05, "height": 1.0, "termination": 1.0}
#: The stand held upright and still: the stand's terms with the height charged ten times as much
#: (under env.height_threshold), the averaged velocities twice, a bonus for a pelvis at rest at
#: each decision (stillness) and a cost on the actions' change (action_rate), for a stand that does
#: not crouch and comes to rest after a walk. Without stillness such a stand held 99% of its height
#: but stepped in place at 0.26 m/s, its averaged velocity half that; with it, 96% and still
#: 0.22 m/s, its feet tapping about ten times a second, its actions changing by a mean (Δa)² of
#: 0.37-0.41 a decision (the shipped stand's 0.10-0.17; docs/results.md, "A stand rewarded for
#: keeping still"): weighted 2, such chatter costs about 0.8 a decision, σ = 0.08 noise 0.03.
#: Trained beside the walk (joystick_stand.toml, ``multiskill.skill_env``).
UPRIGHT_STAND = {**STAND, "height": 10.0, "velocity": 2.0, "lateral_velocity": 2.0, "stillness": 2.0,
                 "action_rate": 2.0}
#: The walk under a player's commands (joystick.toml): the walk's reward, and the turn rate tracked.
#: Its velocity, forward and deviation terms are the walk's, measured along and across the commanded
#: heading, so they also hold the biped to the turning path.
JOYSTICK = {**WALK, "turn": 1.0}
#: The joystick walk's speed tracked harder, for a walk that already follows commands
#: (joystick_stand.toml): the velocity term weighs 4. The joystick walk went 0.75 and 1.23 m/s asked
#: 0.5 and 1.5 with 2, 0.65 and 1.35 with 4 (2M steps more). From a walk trained at one speed it
#: does not work: every step of a walk that cannot yet follow a command cost more than it earned, and
#: in joystick.toml its episodes lasted 6-8 s through 1.6M steps (docs/results.md, "Speeds that follow
#: the command").
JOYSTICK_TRACKING = {**JOYSTICK, "velocity": 4.0}
#: The reward compositions by name: ``[env] reward = "paper_walk"`` picks one (a table of weights
#: gives any other).
COMPOSITIONS = {"walk": WALK, "paper_walk": PAPER_WALK, "stand": STAND, "joystick": JOYSTICK,
                "joystick_tracking": JOYSTICK_TRACKING, "upright_stand": UPRIGHT_STAND}


def reward_table():
    """Every term with the first line of its docstring and its weights in each composition, as a
    Markdown table (docs/environment.md holds a copy; a test checks)."""
    rows = ["| term | formula | " + " | ".join(f"{c} weight" for c in COMPOSITIONS) + " |",
            "|---|---|" + "---|" * len(COMPOSITIONS)]
    for name, term in TERMS.items():
        formula = term.__doc__.strip().splitlines()[0].replace("|", "\\|")
        weights = " | ".join(str(composition.get(name, "-")) for composition in COMPOSITIONS.values())
        rows.append(f"| `{name}` | {formula} | {weights} |")
    return "\n".join(rows)


def check_weights(weights):
    """Raise ValueError for an unknown term or a negative weight, listing the valid terms."""
    for name, weight in weights.items():
        if name not in TERMS:
            raise ValueError(f"unknown reward term {name!r}; valid terms: {', '.join(TERMS)}")
        if not (isinstance(weight, (int, float)) and weight >= 0):
            raise ValueError(f"reward weight {name!r} must be a number >= 0, got {weight!r}")


def weight_table(weights):
    """``{term: weight}`` as the arrays ``weighted_sum`` reads: (positions of the terms in
    ``TERMS``, weights), both in the order of ``weights``."""
    positions = list(TERMS)
    return (np.array([positions.index(name) for name in weights], np.int64),
            np.array([float(weight) for weight in weights.values()]))


@njit(cache=True, inline="always")
def weighted_sum(term_positions, term_weights, s, values, weighted, reward):
    """r = Σ_i w_i · term_i(s) over the configured terms (from ``weight_table``), in their order.

    Fills ``values`` (every term, as ``evaluate_terms``), ``weighted[i]`` = w_i · term_i and
    ``reward`` (one entry per agent each).
    """
    evaluate_terms(s, values)
    for k in range(reward.shape[0]):
        reward[k] = 0.0
        for i in range(term_positions.shape[0]):
            weighted[i, k] = term_weights[i] * values[term_positions[i], k]
            reward[k] += weighted[i, k]


def skill_weight_tables(skill_weights):
    """The reward compositions of several skills (a list of {term: weight}, one per skill) as the
    arrays ``skill_weighted_sum`` reads: (``union``: the names of every term any skill uses, the
    first skill's in its order, then the others' new ones; their positions in ``TERMS``;
    ``rows[s, j]``: the union row of skill s's j-th term; ``weights[s, j]``; ``counts[s]``)."""
    union = []
    for weights in skill_weights:
        union += [name for name in weights if name not in union]
    width = max(len(weights) for weights in skill_weights)
    rows = np.zeros((len(skill_weights), width), np.int64)
    table = np.zeros((len(skill_weights), width))
    for s, weights in enumerate(skill_weights):
        rows[s, :len(weights)] = [union.index(name) for name in weights]
        table[s, :len(weights)] = [float(weight) for weight in weights.values()]
    positions = np.array([list(TERMS).index(name) for name in union], np.int64)
    counts = np.array([len(weights) for weights in skill_weights], np.int64)
    return union, positions, rows, table, counts


@njit(cache=True, inline="always")
def skill_weighted_sum(term_positions, skill_rows, skill_weights, skill_counts, agent_skill, s, values, weighted,
                       reward):
    """r_k = Σ_j w_{σ_k, j} · term_{σ_k, j}(s): agent k's reward by the composition of its own skill
    σ_k = ``agent_skill[k]``, summed in that skill's order (``skill_weight_tables``), so that an env of
    one skill adds exactly what ``weighted_sum`` adds.

    Fills ``values`` (every term), ``weighted[i, k]`` (one row per term of the union; 0 where σ_k's
    reward lacks the term) and ``reward``.
    """
    evaluate_terms(s, values)
    for k in range(reward.shape[0]):
        skill = agent_skill[k]
        reward[k] = 0.0
        for i in range(weighted.shape[0]):
            weighted[i, k] = 0.0
        for j in range(skill_counts[skill]):
            row = skill_rows[skill, j]
            weighted[row, k] = skill_weights[skill, j] * values[term_positions[row], k]
            reward[k] += weighted[row, k]


def compute(weights, state):
    """(reward (N,), {term: weighted value (N,)}): the weighted sum and its parts."""
    n = len(state.target_velocity)
    term_positions, term_weights = weight_table(weights)
    values = np.empty((len(TERMS), n))
    weighted = np.empty((len(weights), n))
    reward = np.empty(n)
    weighted_sum(term_positions, term_weights, state, values, weighted, reward)
    return reward, dict(zip(weights, weighted))
