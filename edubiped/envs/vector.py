"""The locomotion agent of the seed paper (its RobotAgent, sections 5.1-5.2.3) as Gymnasium envs.

``BipedVecEnv(num_agents=8)`` is the paper's scene: several agents, all stepped by one physics call,
following Gymnasium's vector-env conventions (batched arrays, SAME_STEP autoreset, the ended
episode's last observation in ``info["final_obs"]``). ``BipedEnv`` is one agent as a
``gymnasium.Env``, registered as ``EduBiped-Walk-v0`` and ``EduBiped-Stand-v0``.

One env step (a *decision*): the 14 actions in (-1, 1) are mapped to (0, 1) and then to a target
angle inside each joint's action range (``edubiped.biped.ACTION_RANGES``); the PD drives pull toward
the targets for ``decision_period`` physics steps of ``physics_dt`` (defaults 6 x 5 ms = 30 ms, a
33 Hz control rate, as in Yu et al. 2018); then observations, reward terms and termination.
"""
import math
import types
from collections import namedtuple

import gymnasium
import numba
import numpy as np

import physics
from edubiped import biped
from edubiped.envs import rewards
from edubiped.envs.assistance import Assistance
from edubiped.envs.config import resolve_config
from edubiped.envs.kernels import (
    TURN_AVERAGE_SECONDS, DecisionOutput, DecisionRules, begin_decision_kernel, finish_agents_kernel, finish_agents_parallel_kernel,
    restart_kernel, reward_kernel,
)
from edubiped.envs.observations import (
    CLOCK_SLICE, OBSERVATION_SLICES, POSE, POSE_SIZE, POSE_SLICES, observation_size, optional_starts,
)
from edubiped.envs.skills import PER_SKILL_ENV_KEYS, check_skill
from physics.compile import entry_point


NO_SWITCH = -(2 ** 40)  # ``_switch_step`` of an agent that has not switched skill in its episode


#: The agents' state between decisions, one row per agent: every array the kernels carry from one
#: decision to the next and a checkpoint keeps (``BipedVecEnv.get_state``), in one record, as
#: ``physics.Scene`` holds the physics'.
AgentState = namedtuple("AgentState", (
    "agent_skill",     # (N,) the active skill, an index into the env's skills
    "history",         # (N, window + 1, 2) pelvis x, y at the last decisions (the velocity window)
    "steps",           # (N,) decisions in the episode
    "switch_step",     # (N,) the decision of the episode at which the skill last switched (NO_SWITCH: none)
    "episode_return",  # (N,) the episode's return so far
    "target",          # (N,) the commanded speed along the commanded heading, m/s
    "turn",            # (N,) the commanded turn rate, rad/s (counter-clockwise seen from above)
    "command",         # (N, 3) the commanded heading ψ̂ (rad) and a point x, y (m) of the commanded path
    "next_command",    # (N,) s until a new command is drawn (env.command_interval > 0)
    "yaw_average",     # (N,) rad/s the pelvis' yaw rate, averaged (kernels.TURN_AVERAGE_SECONDS)
    "clock_phase",     # (N,) the gait clock's phase in [0, 1)
    "last_touchdown",  # (N,) the decision of the last touchdown (-1: none yet)
    "feet_before",     # (N, 2) left and right foot on the ground at the last decision
    "foot_air_time",   # (N, 2) s each foot has been off the ground
    "push_left",       # (N,) s the push under way has left
    "next_push",       # (N,) s until the next random push
    "obs",             # (N, observation size) float32, the last observation
    "pose",            # (N, POSE_SIZE) the pelvis's pose and the feet's, as observed
    "start_x",         # (N,) pelvis x at the episode's start, for the distance walked
    "skill_shares",    # (N, skills, 4) each skill's share of the episode: time, distance, return, ∫ v̂ dt
    "last_x",          # (N,) pelvis x at the last decision, for the distance of one decision
    "previous_actions",  # (N, nu) the last decision's actions, clipped (the action_rate term); 0 at a start
))


def agent_state(n, window, observation_size, skills, start_skill, nu):
    """A fresh ``AgentState`` of ``n`` agents, all in skill ``start_skill``."""
    return AgentState(
        agent_skill=np.full(n, start_skill, np.int64), history=np.zeros((n, window + 1, 2)),
        steps=np.zeros(n, np.int64), switch_step=np.full(n, NO_SWITCH), episode_return=np.zeros(n),
        target=np.zeros(n), turn=np.zeros(n), command=np.zeros((n, 3)), next_command=np.zeros(n), yaw_average=np.zeros(n), clock_phase=np.zeros(n),
        last_touchdown=np.full(n, -1), feet_before=np.zeros((n, 2), bool),
        foot_air_time=np.zeros((n, 2)), push_left=np.zeros(n), next_push=np.zeros(n),
        obs=np.zeros((n, observation_size), np.float32), pose=np.zeros((n, POSE_SIZE)), start_x=np.zeros(n),
        skill_shares=np.zeros((n, skills, 4)), last_x=np.zeros(n), previous_actions=np.zeros((n, nu)))


class BipedVecEnv:
    """N biped agents in one scene, stepped by one physics call (see the module docstring).

    Follows Gymnasium's vector-env conventions with ``autoreset_mode`` SAME_STEP: when an agent's
    episode ends, the observation returned for it already starts its next episode, and
    ``info["final_obs"][i]`` (with mask ``info["_final_obs"]``) is the ended episode's last one.
    Agent i is seeded with ``seed + i``, so it follows the same trajectory as a ``BipedEnv``
    seeded with ``seed + i``.

    A step is compiled kernels around the physics call (``begin_decision_kernel`` before it,
    ``finish_agents_kernel`` and ``reward_kernel`` after), so no Python runs per agent except to
    draw the random numbers of an agent that starts a new episode or a random push.

    Skills (``edubiped.envs.skills``): every agent starts in ``skill``; with ``skills`` (names, ``skill``
    among them) each agent has its own active skill, ``agent_skill[k]`` (an index into ``skills``),
    changed by ``set_skill(agents, name)`` without a reset. Its reward composition and termination
    rule are those of its active skill: the kernels read per-skill tables indexed by it, so an env of
    one skill computes exactly what it always did. The skills share every other ``[env]`` key but
    those of ``PER_SKILL_ENV_KEYS``, which ``skill_config`` {skill: {key: value}} may set per skill
    (over ``config``).
    ``curriculum``: one ``curriculum.Curriculum`` (for every skill) or {skill: Curriculum}: a
    ``GlobalCurriculumController`` and a ``BalanceAssistant`` per skill, an agent assisted at the scale of
    its active skill's curriculum.
    """

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_agents=8, skill="walk", config=None, seed=None, autoreset=True, curriculum=None,
                 skills=None, skill_config=None):
        if isinstance(num_agents, bool) or not isinstance(num_agents, (int, np.integer)) or num_agents < 1:
            raise ValueError(f"num_agents must be an integer >= 1, got {num_agents!r}")
        overrides = {key: value for key, value in (config or {}).items() if key != "skill"}
        skill_config = skill_config or {}
        skill = (config or {}).get("skill", skill)
        config = resolve_config(skill, dict(config or {}, **skill_config.get(skill, {})))
        self.skill = config["skill"]  # the skill every agent starts in
        skills = (self.skill,) if skills is None else tuple(check_skill(name) for name in skills)
        if self.skill not in skills or len(set(skills)) != len(skills):
            raise ValueError(f"skills {skills!r} must name each skill once, {self.skill!r} among them")
        # every skill with its own defaults under the same overrides
        skill_configs = {name: config if name == self.skill else
                         resolve_config(name, dict(overrides, **skill_config.get(name, {}))) for name in skills}
        self.num_envs = int(num_agents)
        self.autoreset = autoreset
        self.model = biped.build(friction=config["friction"])
        tree = self.model.tree
        self.scene = physics.make_scene(self.model, self.num_envs)
        self.action_low, self.action_high = biped.action_ranges(self.model)
        self._bodies = np.array([self.model.body_index(name) for name in biped.BODY_NAMES], np.int64)
        self._joint_dofs = tree.actuated_dof.copy()
        self._joint_q = tree.q_index[tree.dof_body[self._joint_dofs]]
        self._pelvis = self._bodies[0]
        self._tree_fields = tuple(tree)
        self.skills = skills
        self._set_skill_configs(skill_configs)  # also sets the kernels' rules and outputs
        self.control_dt = self._rules.control_dt
        self.observation_size = observation_size(config["gait_period"], self._turning)  # fixed for the env's life
        self.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.observation_size,), np.float32)
        self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (self.model.nu,), np.float32)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, self.num_envs)
        n = self.num_envs
        self.state = agent_state(n, self._rules.window, self.observation_size, len(self.skills),
                                 skills.index(self.skill), self.model.nu)
        self._actions = np.zeros((n, self.model.nu))  # this decision's actions, clipped to [-1, 1]
        self._push_due = np.zeros(n, bool)
        self._start_noise = np.zeros((n, 2, len(self._joint_dofs)))  # joint angles, rates at reset
        self._rngs = [np.random.default_rng(i) for i in range(n)]
        self._all_agents = np.arange(n)
        self._stand_q = biped.ready_stance(self.model)
        self.total_steps = 0  # env steps taken, all agents together
        # The Balance Assistant curriculum of each skill (``curriculum`` package, envs/assistance.py)
        self.assistance = Assistance(curriculum, self.skills, self.skill, self.model, self.scene, n, self._pelvis)

    @property
    def config(self):
        """The resolved configuration (``resolve_config``) of the starting skill, read-only: the
        kernels read their rules from it when it is set. Change it by setting a new one (a resolved
        configuration with the same physics_dt, decision_period, velocity_window), which sets the
        rules of the next decisions (in an env of one skill, also the skill; in an env of several, it
        replaces its skill's configuration); an item assignment on this view raises TypeError
        instead of doing nothing. ``skill_configs`` has every skill's."""
        return types.MappingProxyType(self._skill_configs[self.skill])

    @config.setter
    def config(self, config):
        if len(self.skills) == 1:
            self.skill, self.skills = config["skill"], (config["skill"],)
            self._set_skill_configs({self.skill: config})
        else:
            check_skill(config["skill"])
            if config["skill"] not in self.skills:
                raise ValueError(f"skill {config['skill']!r} is not one of this env's skills {list(self.skills)}")
            self._set_skill_configs(dict(self._skill_configs, **{config["skill"]: config}))

    @property
    def skill_configs(self):
        """{skill: its resolved configuration}, in the order of ``skills`` (read-only views)."""
        return {name: types.MappingProxyType(config) for name, config in self._skill_configs.items()}

    def set_cadence_exponent(self, exponent):
        """Set α of the gait clock's period (``env.gait_cadence_exponent``, every skill's) for the next
        decisions, as a training's ramp asks (``rewards.ramped_cadence_exponent``); the episodes under
        way go on, their clocks from the phase they reached."""
        exponent = float(exponent)
        if exponent == self._rules.cadence_exponent:
            return
        self._skill_configs = {name: {**config, "gait_cadence_exponent": exponent}
                               for name, config in self._skill_configs.items()}
        self._rules = self._rules._replace(cadence_exponent=exponent)
        self._rules_fields = tuple(self._rules)

    def _set_skill_configs(self, configs):
        """Set every skill's resolved configuration and, from them, the kernels' rules (per-skill
        termination and reward tables, indexed by ``agent_skill``) and output arrays."""
        names = tuple(configs)
        first = configs[names[0]]
        for name, other in configs.items():
            differing = [key for key in first if key not in ("skill",) + PER_SKILL_ENV_KEYS
                         and other[key] != first[key]]
            if differing:
                raise ValueError(f"skills {names[0]!r} and {name!r} differ in {differing}; the skills of one env "
                                 f"share every [env] key but {', '.join(PER_SKILL_ENV_KEYS)}")
        turning = any(each["turn_rate"] is not None for each in configs.values())
        if hasattr(self, "observation_size") and observation_size(first["gait_period"], turning) != self.observation_size:
            raise ValueError(f"env.gait_period = {first['gait_period']!r} and env.turn_rate = {first['turn_rate']!r} "
                             f"would change the observation's size ({self.observation_size}); make a new env to "
                             "turn the gait clock or the turn command on or off")
        self._turning = turning
        self._skill_configs = dict(configs)
        config = first
        self._entry_points = {}  # kernel -> compiled function (see _compiled); new rules, new types maybe
        tree = self.model.tree
        control_dt = config["physics_dt"] * config["decision_period"]
        per_skill = list(configs.values())
        self._reward_terms, term_positions, term_rows, term_weights, term_counts = rewards.skill_weight_tables(
            [each["reward"] for each in per_skill])
        self._rules = DecisionRules(
            bodies=self._bodies,
            feet=np.array([biped.BODY_NAMES.index(name) for name in biped.FOOT_NAMES], np.int64),
            joint_dofs=self._joint_dofs, joint_lower=tree.lower[self._joint_dofs].copy(),
            joint_upper=tree.upper[self._joint_dofs].copy(), joint_q=self._joint_q,
            hip_pitch=np.array([self.model.actuated_names.index(f"hip_{side}_pitch") for side in ("left", "right")],
                               np.int64),
            action_low=self.action_low, action_high=self.action_high, control_dt=control_dt,
            window=math.ceil(config["velocity_window"] / config["decision_period"]),
            random_pushes=config["push_force"] > 0.0,
            termination_height=np.array([float(each["termination_height"]) for each in per_skill]),
            min_torso_up=np.array([math.cos(math.radians(each["termination_angle"])) for each in per_skill]),
            terminate_on_contact=config["terminate_on_contact"], episode_steps=config["episode_steps"],
            height_threshold=float(config["height_threshold"]), swing_seconds=float(config["swing_seconds"]),
            gait_period=float(config["gait_period"]), cadence_exponent=float(config["gait_cadence_exponent"]),
            clock_pauses=bool(config["gait_clock_pauses"]),
            turn_at=optional_starts(config["gait_period"] > 0.0, turning).get("turn_rate", -1),
            yaw_smoothing=min(1.0, control_dt / TURN_AVERAGE_SECONDS),
            episode_seconds=config["episode_steps"] * control_dt,
            term_positions=term_positions, skill_term_rows=term_rows, skill_term_weights=term_weights,
            skill_term_counts=term_counts)
        n = self.num_envs
        self._out = DecisionOutput(
            reward=np.zeros(n), term_values=np.zeros((len(rewards.TERMS), n)),
            weighted_terms=np.zeros((len(term_positions), n)), fell=np.zeros(n, bool),
            unstable=np.zeros(n, bool), truncated=np.zeros(n, bool), done=np.zeros(n, bool),
            time=np.zeros(n), average_velocity=np.zeros((n, 2)), feet_contact=np.zeros((n, 2), bool),
            touchdown_alternates=np.zeros(n, bool), touchdown_air_time=np.zeros((n, 2)), hip_pitch_velocity=np.zeros((n, 2)),
            clock_phase=np.zeros(n), path_lateral=np.zeros(n), yaw_rate=np.zeros(n),
            pelvis_speed=np.zeros(n))
        self._rules_fields, self._out_fields = tuple(self._rules), tuple(self._out)

    # -- state ----------------------------------------------------------------------------------

    @property
    def agent_skill(self):
        """(N,) each agent's active skill, an index into ``skills`` (``state.agent_skill``)."""
        return self.state.agent_skill

    def get_state(self):
        """Everything needed to continue bit for bit: the physics scene, the episode bookkeeping
        and the agents' random-number states (plain arrays and dicts, for a checkpoint)."""
        return {
            "scene": {name: getattr(self.scene, name).copy() for name in self.scene._fields},
            "env": {name: value.copy() for name, value in self.state._asdict().items()},
            "rng": [rng.bit_generator.state for rng in self._rngs],
            "total_steps": self.total_steps,
            **self.assistance.state_dict(),
        }

    def set_state(self, state):
        """Restore what ``get_state`` returned (from a run with the same number of agents)."""
        for name, value in state["scene"].items():
            getattr(self.scene, name)[...] = value
        for name, value in state["env"].items():  # checkpoints before AgentState named them _history, ...
            name = name.lstrip("_") if name != "_return" else "episode_return"
            getattr(self.state, name)[...] = value
        for rng, rng_state in zip(self._rngs, state["rng"]):
            rng.bit_generator.state = rng_state
        self.total_steps = int(state.get("total_steps", 0))
        self.assistance.load_state_dict(state)

    def _restart(self, agents):
        """Start a new episode for ``agents`` (an index array) and observe them: the ready stance
        with uniform noise on the joint angles and rates, a command (speed and turn rate), the wait
        for the first random push and for the next command, drawn from each agent's own generator."""
        config = self.config
        noise = config["reset_noise"]
        noise_shape = self._start_noise.shape[1:]
        scene = self.scene
        for k in agents:  # one generator per agent: these draws stay in Python
            rng = self._rngs[k]
            self._start_noise[k] = rng.uniform(-noise, noise, noise_shape)  # the angles' draws, then the rates'
            self._draw_command(k, rng, draw_push=True)
            physics.reset_copy(scene, k, self._stand_q)  # at rest: restart_kernel adds the noise
        agents = np.ascontiguousarray(agents, dtype=np.int64)  # one type, so one compiled function
        self._compiled(restart_kernel, self._tree_fields, agents, self._start_noise, scene.q, scene.v,
                       scene.body_contact, self._rules_fields, scene.drive_target, scene.external_force,
                       self.state.history, self.state.steps, self.state.episode_return, self.state.last_touchdown, self.state.feet_before,
                       self.state.foot_air_time, self.state.push_left, self.state.target, self.state.turn,
                       self.state.command, self.state.yaw_average, self.state.clock_phase, self.state.obs,
                       self.state.pose)
        self.state.start_x[agents] = self.state.last_x[agents] = scene.q[agents, 0]
        self.state.skill_shares[agents] = 0.0
        self.state.previous_actions[agents] = 0.0  # the PD targets restart at the middle of their ranges
        self.state.switch_step[agents] = NO_SWITCH

    def reset(self, seed=None, options=None):
        """Reset every agent: ``(obs (N, D) float32, info)``. ``seed`` seeds agent i with seed + i."""
        if seed is not None:
            self._rngs = [np.random.default_rng(seed + i) for i in range(self.num_envs)]
        self._restart(self._all_agents)
        nobody = np.zeros(self.num_envs, bool)
        info = self._info(nobody, nobody.copy(), {}, np.zeros(self.num_envs))
        return self.state.obs.copy(), info

    # -- step -----------------------------------------------------------------------------------
    def check_actions(self, actions):
        """``actions`` as a C-ordered, writable float64 (N, nu) array (always the same numba type,
        so the step's kernel keeps one compiled entry point), or ValueError for a wrong shape, NaN
        or inf. (The step clips them to [-1, 1].)"""
        actions = np.ascontiguousarray(actions, dtype=np.float64)
        if not actions.flags.writeable:
            actions = actions.copy()
        expected = (self.num_envs, self.model.nu)
        if actions.shape != expected:
            raise ValueError(f"actions must have shape {expected}, got {actions.shape}")
        if not np.isfinite(actions).all():
            bad = sorted(set(np.argwhere(~np.isfinite(actions))[:, 0].tolist()))
            raise ValueError(f"actions contain NaN or inf (agents {bad}); actions must be finite, in [-1, 1]")
        return actions

    def step(self, actions):
        """Apply one decision to every agent: ``(obs, reward, terminated, truncated, info)``."""
        actions = self.check_actions(actions)
        scene, config, out = self.scene, self.config, self._out
        if config["command_interval"] > 0.0:
            self._new_commands()
        if self._compiled(begin_decision_kernel, actions, self._rules_fields, self._actions, scene.drive_target,
                          self.state.push_left, self.state.next_push, scene.external_force, self._push_due):
            self._start_random_pushes()
        assistance = self.assistance
        if assistance.enabled:  # the servo's targets and gains; the physics applies them every sub-step
            assistance.apply(self.state.steps * self.control_dt, self.state.target, self.state.agent_skill, self._since_switch())
        physics.step(self.model, scene, config["physics_dt"], config["decision_period"])
        self.total_steps += self.num_envs
        agents_args = (self._tree_fields, self._rules_fields, self._out_fields, scene.q, scene.v, scene.status,
                       scene.body_contact, self.state.history, self.state.steps, self.state.target, self.state.turn,
                       self.state.command, self.state.yaw_average, self.state.clock_phase, self.state.last_touchdown,
                       self.state.feet_before, self.state.foot_air_time, self.state.obs, self.state.pose, self.state.agent_skill,
                       self.state.switch_step)
        threads = numba.get_num_threads()
        # Few agents: one thread. Right after the physics' parallel region a second one costs more
        # than it saves (8 agents: 25 µs serial, 36 µs in chunks on 2 threads; even at 16).
        if self.num_envs < 16 or threads == 1:
            self._compiled(finish_agents_kernel, 0, self.num_envs, *agents_args)
        else:
            self._compiled(finish_agents_parallel_kernel, min(threads, self.num_envs), *agents_args)
        n_done = self._compiled(reward_kernel, self._rules_fields, self._out_fields, self._actions,
                                self.state.previous_actions, self.state.target, self.state.turn, self.state.pose,
                                self.state.episode_return, self.state.agent_skill)
        help_cost = assistance.charge(out.reward, self.state.episode_return, self.state.agent_skill) if assistance.enabled else None
        if assistance.enabled and len(self.skills) > 1:
            x = self.state.pose[:, POSE.pelvis_position]
            assistance.add_decision(self.state.skill_shares, self.state.agent_skill, self.control_dt, x - self.state.last_x,
                                    out.reward, self.state.target)
            self.state.last_x[:] = x
        terminated, truncated, done = out.fell.copy(), out.truncated.copy(), out.done.copy()
        info = self._info(out.fell.copy(), out.unstable.copy(),
                          dict(zip(self._reward_terms, out.weighted_terms.copy())), out.time.copy())
        if help_cost is not None:
            info["reward_terms"]["help"] = -help_cost
        info["episode"] = {"r": self.state.episode_return.copy(), "l": self.state.steps.copy()}
        info["_episode"] = done
        if assistance.enabled:
            info["assist_scale"] = self.assist_scales().copy()
            info["assist_wrench"] = assistance.assistant.applied.copy()
            if n_done:
                x = self.state.pose[:, POSE.pelvis_position]
                assistance.episodes_ended(np.flatnonzero(done), self.total_steps, self.state.steps * self.control_dt,
                                          x - self.state.start_x, self.state.episode_return, self.state.target, self.state.skill_shares)
        if self.autoreset and n_done:
            info["final_obs"] = self.state.obs.copy()
            info["_final_obs"] = done.copy()
            self._restart(np.flatnonzero(done))
        return self.state.obs.copy(), out.reward.astype(np.float32), terminated, truncated, info

    def _since_switch(self):
        """Each agent's time since its last switch of skill (s; large where it never switched)."""
        return (self.state.steps - self.state.switch_step) * self.control_dt

    def assist_scales(self):
        """The Balance Assistant's scale for each agent (N,): its active skill's curriculum's (0 for a
        skill without one; ``Assistance.scales``)."""
        return self.assistance.scales(self.state.steps * self.control_dt, self.state.agent_skill, self._since_switch())

    # The curricula of the skills, their assistants, and those of the starting skill (None without one).
    curricula = property(lambda self: self.assistance.controllers)
    assistants = property(lambda self: self.assistance.assistants)
    curriculum = property(lambda self: self.assistance.controller)
    assistant = property(lambda self: self.assistance.assistant)

    def pop_curriculum_changes(self):
        """The lesson changes since the last call (for ``curriculum.CurriculumMonitor``)."""
        return self.assistance.pop_changes()

    def _compiled(self, kernel, *args):
        """``kernel(*args)`` through the machine code found for it the first time
        (``physics.compile.entry_point``): numba's type dispatch for the tree, rules and outputs
        (some 90 values) costs several µs a call. Only for kernels whose arguments keep their types
        for the env's lifetime: the env's own arrays and tuples of them, and the actions as
        ``check_actions`` returns them."""
        function = self._entry_points.get(kernel)
        if function is None:
            function = self._entry_points[kernel] = entry_point(kernel, args)
        return function(*args)

    def _draw_command(self, k, rng, draw_push=False):
        """Agent k's command from its generator ``rng``: the speed (a number, or drawn from the
        [low, high] of its skill's target_velocity), with ``draw_push`` the wait for its first
        random push, then the turn rate (turn_rate, likewise) and the wait for its next command.
        The draws come in that order, each only where its key asks for one, so that an env without
        turning or new commands draws what it always drew."""
        config = self._skill_configs[self.skills[self.state.agent_skill[k]]]
        target = config["target_velocity"]
        self.state.target[k] = rng.uniform(*target) if isinstance(target, (list, tuple)) else target
        if draw_push:
            self.state.next_push[k] = rng.exponential(config["push_interval"])
        turn = config["turn_rate"]
        self.state.turn[k] = rng.uniform(*turn) if isinstance(turn, (list, tuple)) else (turn or 0.0)
        if config["command_interval"] > 0.0:
            self.state.next_command[k] = rng.uniform(0.5, 1.5) * config["command_interval"]

    def _new_commands(self):
        """Count down the waits for a new command; draw one for the agents whose wait is over."""
        self.state.next_command[:] -= self.control_dt
        for k in np.flatnonzero(self.state.next_command <= 0.0):  # one agent now and then
            self._draw_command(k, self._rngs[k])

    def _start_random_pushes(self):
        """Push the agents due a random push: a random horizontal direction, each agent's own
        generator, then the wait (s) for its next push."""
        force = self.config["push_force"]
        for k in np.flatnonzero(self._push_due):  # rare: one agent now and then
            rng = self._rngs[k]
            angle = rng.uniform(0.0, 2.0 * np.pi)
            self.push(k, (force * np.cos(angle), force * np.sin(angle), 0.0), self.config["push_duration"])
            self.state.next_push[k] = rng.exponential(self.config["push_interval"])

    def push(self, agent, force, duration=0.2):
        """Push agent's pelvis with a world-frame ``force`` (N, 3 values) for ``duration`` s."""
        force = np.asarray(force, dtype=np.float64)
        if force.shape != (3,) or not np.all(np.isfinite(force)):
            raise ValueError(f"push force must be 3 finite numbers (N), got {force!r}")
        self.scene.external_force[agent, self._pelvis] = force
        self.state.push_left[agent] = float(duration)

    def _info(self, fell, unstable, terms, time):
        """The step's ``info`` from fresh arrays (never the env's own, which the next step reuses)."""
        pose = self.state.pose
        return {
            "pelvis_position": pose[:, POSE_SLICES["pelvis_position"]].copy(),
            "pelvis_velocity": pose[:, POSE_SLICES["pelvis_velocity"]].copy(),
            "target_velocity": self.state.target.copy(), "turn_rate": self.state.turn.copy(),
            "commanded_heading": self.state.command[:, 0].copy(), "yaw_rate": self._out.yaw_rate.copy(),
            "fell": fell, "unstable": unstable,
            "reward_terms": terms, "time": time,
        }

    def set_target_velocity(self, speed, agents=None):
        """Change the target speed (m/s) now, for all agents or the given ones (the player's input);
        ``speed`` is one number or one per agent given."""
        self.state.target[slice(None) if agents is None else agents] = np.asarray(speed, dtype=float)

    @property
    def turning(self):
        """Whether the agents observe a commanded turn rate (``env.turn_rate`` set)."""
        return self._turning

    def set_turn_rate(self, rate, agents=None):
        """Change the commanded turn rate (rad/s, counter-clockwise seen from above) now, for all
        agents or the given ones (the player's input): the commanded heading turns at it from the
        next decision. ``rate`` is one number or one per agent given."""
        self.state.turn[slice(None) if agents is None else agents] = np.asarray(rate, dtype=float)

    def set_skill(self, agents, skill, target_velocity=None):
        """Make ``skill`` the active skill of ``agents`` (an index array, a mask or None for all) now,
        without a reset: from the next decision their reward and termination are the skill's. The
        target speed becomes ``target_velocity`` (a number or one per agent), or if None the skill's
        own (the middle of a [low, high] range); the turn rate becomes the skill's own likewise (0 for
        a skill not asked to turn)."""
        check_skill(skill)
        if skill not in self.skills:
            raise ValueError(f"skill {skill!r} is not one of this env's skills; valid: {', '.join(self.skills)}")
        agents = slice(None) if agents is None else agents
        switching = np.zeros(self.num_envs, bool)
        switching[agents] = self.state.agent_skill[agents] != self.skills.index(skill)
        self.state.switch_step[switching] = self.state.steps[switching]  # a transition starts (its extra help)
        self.state.clock_phase[switching] = 0.0  # and the gait clock starts its stride again
        self.state.agent_skill[agents] = self.skills.index(skill)
        if target_velocity is None:
            target = self._skill_configs[skill]["target_velocity"]
            target_velocity = sum(target) / 2 if isinstance(target, (list, tuple)) else target
        self.set_target_velocity(target_velocity, agents)
        turn = self._skill_configs[skill]["turn_rate"]
        self.set_turn_rate(sum(turn) / 2 if isinstance(turn, (list, tuple)) else (turn or 0.0), agents)

    def pelvis_positions(self):
        """(N, 3) each agent's pelvis position now (world, m): after a step, an agent whose episode
        ended and was reset is at its new episode's start."""
        return self.state.pose[:, POSE_SLICES["pelvis_position"]].copy()

    def active_skills(self):
        """Each agent's active skill by name, (N,) array of str."""
        return np.asarray(self.skills)[self.state.agent_skill]

    def observation(self):
        """The agents' observations now, with the target speed as it is now: what the last step
        returned, but with the target speed entry of agents whose target changed since (a switch),
        and the gait clock at phase 0 for those that switched skill at this decision."""
        obs = self.state.obs.copy()
        obs[:, OBSERVATION_SLICES["target_velocity"]] = self.state.target[:, None]
        if self._rules.turn_at >= 0:
            obs[:, self._rules.turn_at] = self.state.turn
        if self.config["gait_period"] > 0.0:  # and the gait clock, restarted for those that switched now
            obs[self.state.switch_step == self.state.steps, CLOCK_SLICE] = (0.0, 1.0)  # sin, cos of phase 0
        return obs

    @property
    def feet_contact(self):
        """(N, 2) bool: the left and right foot on the ground at the last decision."""
        return self._out.feet_contact.copy()

    def close(self):
        pass
