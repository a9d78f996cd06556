"""Several skills trained in conjunction, one PPO policy per skill (seed paper §5.5), and the baseline.

A multi-skill run (a configuration with a ``[multiskill]`` table, ``edubiped/configs/multiskill.toml``)
drives one ``BipedVecEnv`` whose agents each have an active skill, set by a ``ControllerAgent`` with
the paper's DecisionHeuristic (``edubiped.envs.controller``). With ``policy = "per_skill"`` every skill
has its own policy (an ``edubiped.rl.ppo.Learner``): actor-critic, optimiser, observation normaliser,
return scale and (in the env) curriculum. At each step agent k acts with the policy of its active skill σ_k, and the step's
transition belongs to that policy alone, so each policy learns only from the steps taken while its
skill was active. With ``policy = "shared"`` (the paper's first attempt, the baseline) one policy acts
for every skill; it sees the target speed in its observation, and the reward is switched with the skill.

A switch hands the agent to the other policy *without a reset*. For the policy it leaves, its segment
ends there as a truncation, bootstrapped from its own value of the state it left, never as a
termination (the future was not lost, it was handed over):

    δ_t = r_t + γ V_{p_t}(s_{t+1}) (1 − d_t) − V_{p_t}(s_t)        p_t: the policy that acted at t
    A_t = δ_t + γ λ (1 − e_t) A_{t+1}                              e_t = 1 at a termination, a truncation,
                                                                   a time-horizon cut, a switch, the rollout's end

so a single ``compute_gae`` over the (T, N) grid of a rollout gives every policy its own advantages:
the recursion never crosses from one policy's steps into another's (e_t = 1 at every hand-over).
V_{p_t}(s_{t+1}) is evaluated on the observation as the old policy saw it (its skill's target speed),
the next policy starts from the same state with its own target speed.

A rollout (a *round*) is ``buffer_size`` env steps per policy in play; then each policy updates on its
own steps only (PPO, ``edubiped.rl.ppo.ppo_update``), and none of its steps is ever seen by another.

The paper's three setups (``setup``): all skills from the start (``together``); ``staged_skills`` alone
up to ``stage_steps`` env steps, then all (``staged``); each skill alone for ``stage_steps`` in turn
(``one_at_a_time``; with stage_steps >= max_steps the first skill is the only one, the paper's "setting
the stepCount of one skill to the maximum stepCount"). ``skills_at(multiskill, env_steps)`` is the
schedule.
"""
import math
from pathlib import Path

import numpy as np
import torch

from curriculum import Curriculum
from edubiped import config as config_module
from edubiped.config import ConfigError
from edubiped.rl.checkpoints import CheckpointError, find_checkpoint
from edubiped.rl.evaluation import run_episodes
from edubiped.rl.metrics import progress_line
from edubiped.rl.runs import load_run_config
from edubiped.rl.ppo import PPOTrainer
from edubiped.rl.symmetry import symmetry_maps
from edubiped.envs import BipedVecEnv
from edubiped.envs.controller import FOOT_EVENTS, ControllerAgent, HeuristicInput
from edubiped.envs.skills import PER_SKILL_ENV_KEYS, SKILL_TABLE
from edubiped.rl import checkpoints

SHARED = "shared"  # the baseline's one policy
#: [ppo] keys the trainer reads once for the whole run (a round, its returns, its length), so that
#: ``multiskill.policy_ppo`` cannot set them per policy.
RUN_WIDE_PPO_KEYS = ("gamma", "lambd", "buffer_size", "time_horizon", "max_steps")


# ================================================================================================
# Configuration: the [multiskill] table checked against the skill table, and the schedule
# ================================================================================================
def check_multiskill(config):
    """The ``[multiskill]`` table of a resolved configuration, with its skill names checked: an unknown
    skill, a staged skill that has no policy (is not among ``skills``), an unknown foot event, or a
    run on another env than the biped is a ConfigError in one line."""
    table = config.get("multiskill")
    if table is None:
        raise ConfigError("not a multi-skill configuration: it has no [multiskill] table")
    for name in table["skills"]:
        if name not in SKILL_TABLE:
            raise ConfigError(f"multiskill.skills: unknown skill {name!r}; valid skills: {', '.join(SKILL_TABLE)}")
    for name in table["staged_skills"]:
        if name not in table["skills"]:
            raise ConfigError(f"multiskill.staged_skills names {name!r}, which has no policy; valid: the skills "
                              f"of multiskill.skills ({', '.join(table['skills'])})")
    if table["switch_at"] not in FOOT_EVENTS:
        raise ConfigError(f"multiskill.switch_at: unknown foot event {table['switch_at']!r}; valid: "
                          f"{', '.join(FOOT_EVENTS)}")
    if config["run"]["env"] != "biped":
        raise ConfigError(f"run.env = {config['run']['env']!r}: a multi-skill run needs the biped (run.env = \"biped\")")
    if config["run"]["device"] != "cpu":  # its rollouts, values and updates are CPU tensors
        raise ConfigError(f"run.device = {config['run']['device']!r}: a multi-skill run trains on the CPU; "
                          "set run.device = \"cpu\"")
    for name, keys in table["skill_env"].items():
        if name not in table["skills"]:
            raise ConfigError(f"multiskill.skill_env names {name!r}, which is not a skill of this run; valid: "
                              f"{', '.join(table['skills'])}")
        for key, value in keys.items():
            if key not in PER_SKILL_ENV_KEYS:
                raise ConfigError(f"multiskill.skill_env.{name}.{key}: {key} is one for every skill; set it in [env] "
                                  f"(per skill: {', '.join(PER_SKILL_ENV_KEYS)})")
            config_module.check_value("env", key, value)
    for name, keys in table["policy_ppo"].items():
        if name not in policy_names(table):
            raise ConfigError(f"multiskill.policy_ppo names {name!r}, which is not a policy of this run; valid: "
                              f"{', '.join(policy_names(table))}")
        for key, value in keys.items():
            if key in RUN_WIDE_PPO_KEYS:
                raise ConfigError(f"multiskill.policy_ppo.{name}.{key}: {key} is the run's, one for every policy; "
                                  f"set it in [ppo] (per policy: any [ppo] key but {', '.join(RUN_WIDE_PPO_KEYS)})")
            config_module.check_value("ppo", key, value)
    return table


def skills_at(table, env_steps):
    """The skills in training at ``env_steps`` under the setup of a ``[multiskill]`` table."""
    skills, setup, stage = tuple(table["skills"]), table["setup"], table["stage_steps"]
    if setup == "together":
        return skills
    if setup == "staged":
        return tuple(name for name in skills if name in table["staged_skills"]) if env_steps < stage else skills
    return (skills[min(env_steps // stage, len(skills) - 1)],)  # one_at_a_time


def policy_names(table):
    """The run's policies: one per skill, or the baseline's one shared policy."""
    return tuple(table["skills"]) if table["policy"] == "per_skill" else (SHARED,)


def policy_of_skill(table):
    """(S,) index of the policy that acts for each skill of ``table["skills"]``."""
    skills = table["skills"]
    return np.arange(len(skills)) if table["policy"] == "per_skill" else np.zeros(len(skills), np.int64)


def skill_ppo(config, name):
    """The ``[ppo]`` table of one policy: the run's, with the skill's own overrides (``Skill.ppo``),
    then the configuration's for this policy (``multiskill.policy_ppo``, e.g. a stand with a network
    of another size than the walk's)."""
    ppo = dict(config["ppo"])
    overrides = dict(SKILL_TABLE[name].ppo if name in SKILL_TABLE else {},
                     **config.get("multiskill", {}).get("policy_ppo", {}).get(name, {}))
    for key, value in overrides.items():
        ppo[key] = config_module.check_value("ppo", key, value)
    return ppo


def make_multiskill_env(config, seed=None, num_agents=None, assisted=True, episode_steps=None):
    """The biped with every skill of ``[multiskill]``, each with its own curriculum (the ``[curriculum]``
    table of the skill's shipped config, ``Skill.curriculum``) when ``curriculum.enabled`` and
    ``assisted``; agents start in the first skill of the schedule."""
    table = check_multiskill(config)
    env_table = {key: value for key, value in config["env"].items() if key not in ("skill", "num_agents")}
    if episode_steps is not None:
        env_table["episode_steps"] = episode_steps
    curricula = None
    if assisted and config["curriculum"]["enabled"]:
        curricula = {name: Curriculum(dict(config_module.load_config(SKILL_TABLE[name].curriculum)["curriculum"],
                                           enabled=True)) for name in table["skills"]}
    try:
        return BipedVecEnv(num_agents or config["env"]["num_agents"], skill=skills_at(table, 0)[0],
                           config=env_table, seed=seed, skills=table["skills"], curriculum=curricula,
                           skill_config=table["skill_env"])
    except ValueError as error:
        raise ConfigError(f"[env]: {error}") from None


def make_controller(env, table, seed, interval=None, switch_at=None):
    """The run's ControllerAgent: the heuristic input (probability p per decision, or a switch every
    U(a, b) s with ``interval``), its scope and switch timing."""
    source = HeuristicInput(env.skills, None if interval else table["switch_probability"], interval, seed=seed)
    return ControllerAgent(env, source, table["input_scope"], switch_at or table["switch_at"],
                           table["switch_timeout"])


def assign_start_skills(env, controller, allowed):
    """At the start: the agents spread over the allowed skills in turn (all on the first with a
    global input), target speeds drawn from each skill's range."""
    allowed = np.array([env.skills.index(name) for name in allowed])
    start = allowed[np.arange(env.num_envs) % len(allowed)] if controller.scope == "per_agent" else \
        np.full(env.num_envs, allowed[0])
    for index in np.unique(start):
        agents = np.flatnonzero(start == index)
        env.set_skill(agents, env.skills[index], controller.source.draw_targets(np.full(len(agents), index)))
    controller.set_allowed([env.skills[i] for i in allowed])
    controller.start()


# ================================================================================================
# The steering: which skill each agent does and which policy acts for it
# ================================================================================================
class SkillSteering:
    """What a multi-skill run adds to ``PPOTrainer``'s rollout (``edubiped.rl.ppo.collect_rollout``):
    after each step the ``ControllerAgent`` may switch agents to another skill (no reset), which may
    hand them to another policy (``owners``); between rounds the setup's schedule (``skills_at``)
    moves agents off skills no longer trained. It also keeps a round's skills, switches and per-skill
    speed errors for the metrics."""

    def __init__(self, env, table, seed):
        self.env, self.table = env, table
        self.owner_of_skill = policy_of_skill(table)
        self.controller = make_controller(env, table, seed)
        self.allowed = skills_at(table, 0)
        self._begin_round()

    def _begin_round(self):
        self.skills, self.switches = [], 0
        self.speed_error = np.zeros((2, len(self.env.skills)))  # Σ |v_x − v̂| and the count, per skill

    def start(self, seed):
        """After the env's reset: the agents spread over the first skills of the schedule."""
        assign_start_skills(self.env, self.controller, self.allowed)
        return self.observation()

    def observation(self):
        return np.asarray(self.env.observation(), dtype=np.float32)  # the targets as the controller set them

    def owners(self):
        """(N,) the policy that acts for each agent: its active skill's."""
        return self.owner_of_skill[self.env.agent_skill]

    def start_round(self, env_steps):
        """The setup's skills for the round at ``env_steps``: (policies in play, the observation if a
        change of schedule moved agents, else None). A change happens between rounds, where every
        segment ends anyway."""
        self._begin_round()
        obs = None
        allowed = skills_at(self.table, env_steps)
        if allowed != self.allowed:
            self.allowed = allowed
            self.controller.set_allowed(allowed)
            self.controller.move_to_allowed()
            obs = self.observation()
        in_play = np.unique(self.owner_of_skill[[self.env.skills.index(name) for name in self.allowed]])
        return len(in_play), obs

    def after_step(self, done, info):
        """The controller decides (it may switch agents, no reset): (the observation to act on next,
        the mask of agents it switched)."""
        skill = self.env.agent_skill.copy()  # the skills that acted
        self.skills.append(skill)
        np.add.at(self.speed_error[0], skill, np.abs(info["pelvis_velocity"][:, 0] - info["target_velocity"]))
        np.add.at(self.speed_error[1], skill, 1.0)
        switched = np.asarray(self.controller.decide(done), dtype=bool)
        self.switches += int(switched.sum())
        return self.observation(), switched

    def end_round(self, grid):
        """Adds the round's ``skill`` (T, N), ``switches`` and ``speed_error`` to the rollout's grid."""
        grid.update(skill=torch.from_numpy(np.stack(self.skills)), switches=self.switches,
                    speed_error=self.speed_error.copy())

    def round_columns(self, grid):
        """The metrics row's multi-skill columns: switches, the skills in training, per skill its
        steps, speed error |v_x − v̂| and mean reward."""
        row = {"switches": grid["switches"], "skills_in_training": len(self.allowed)}
        for s, name in enumerate(self.env.skills):
            total, count = grid["speed_error"][:, s]
            row[f"{name}/steps"] = int(count)
            row[f"{name}/speed_error"] = total / count if count else float("nan")
            row[f"{name}/mean_reward"] = float(grid["rewards"][grid["skill"] == s].mean()) if count else float("nan")
        return row

    def state_dict(self):
        return {"controller": self.controller.state_dict(), "allowed": list(self.allowed)}

    def load_state_dict(self, state):
        self.controller.load_state_dict(state["controller"])
        self.allowed = tuple(state["allowed"])


def make_multiskill_trainer(env, config, seed=0, rollout_threads=None):
    """The ``PPOTrainer`` of a multi-skill run: one policy per skill (or the baseline's one shared
    policy), each with its ``[ppo]`` table (``skill_ppo``), steered by a ``SkillSteering``; the biped's
    mirror maps where a policy has ``symmetry_weight`` > 0. Each policy learns only from the steps it
    took (module docstring)."""
    table = check_multiskill(config)
    names = policy_names(table)
    tables = {name: skill_ppo(config, name) for name in names}
    obs_dim, act_dim = int(env.single_observation_space.shape[0]), int(env.single_action_space.shape[0])
    mirror = symmetry_maps(obs_dim, act_dim) if any(t.get("symmetry_weight", 0.0) > 0.0 for t in tables.values()) \
        else None
    return PPOTrainer(env, config["ppo"], seed=seed, rollout_threads=rollout_threads, mirror=mirror, policies=tables,
                      steering=SkillSteering(env, table, seed))


def load_skill_policies(path_or_run, checkpoint="latest", results_dir="results", seed=0):
    """{skill: TrainedPolicy} of a multi-skill run (the baseline: the same policy for every skill)."""
    path = find_checkpoint(path_or_run, checkpoint, results_dir)
    data = checkpoints.load_checkpoint(path)
    if not checkpoints.holds_skills(data):
        raise CheckpointError(f"{path} is a policy of one skill ({data.get('skill')}), not a multi-skill run")
    table = data["config"]["multiskill"]
    loaded = {name: checkpoints.trained_policy(data, path, seed, skill=name) for name in data["policies"]}
    names = policy_names(table)
    by_skill = {}
    for skill, p in zip(table["skills"], policy_of_skill(table)):
        by_skill[skill] = loaded[names[p]]
        if by_skill[skill].skill == SHARED:  # the baseline's one policy acts for every skill
            by_skill[skill].skill = skill
    return by_skill


def initialize_policies(trainer, sources, results_dir="results"):
    """Start policies from trained weights and normalisers (their optimisers and counters start
    afresh): each of ``sources`` is ``POLICY=RUN``, RUN a single-skill run (or its ``.pt``) or a
    multi-skill run holding a policy of that name, e.g. ``walk=results/walk-3M``. Returns {policy:
    checkpoint path}; ConfigError or CheckpointError in one line for a bad entry."""
    loaded = {}
    for text in ([sources] if isinstance(sources, str) else sources):
        name, sep, source = str(text).partition("=")
        if not sep or name not in trainer.names or not source:
            raise ConfigError(f"--initialize-from {text!r}: a multi-skill run takes POLICY=RUN, e.g. "
                              f"walk=results/walk-3M, with POLICY one of {', '.join(trainer.names)}")
        path = find_checkpoint(source, "latest", results_dir)
        data = checkpoints.load_checkpoint(path)
        if checkpoints.holds_skills(data) and name not in data["policies"]:
            raise CheckpointError(f"{path} holds no {name!r} policy; it holds {sorted(data['policies'])}")
        # inputs it was trained without (the clock, the turn rate) or never saw vary join at zero weight
        state = checkpoints.add_inputs(checkpoints.policy_state(data, name, path), trainer.obs_dim)
        checkpoints.check_compatible(dict(data, obs_dim=state["obs_dim"]), trainer.obs_dim, trainer.act_dim,
                                     path=str(path))
        policy = trainer.policies[trainer.names.index(name)]
        checkpoints.check_network(state["model"], policy.model, path, lambda layers, units: (
            f"set multiskill.policy_ppo.{name} = {{num_layers = {layers}, hidden_units = {units}}}"))
        policy.load_state_dict(state, weights_only=True)
        loaded[name] = path
    return loaded


def is_multiskill(config):
    return "multiskill" in config


def trained_commands(policy, skill):
    """The commands ``policy`` was trained on for ``skill``, {env key: value} of target_velocity and
    turn_rate: its single-skill run's [env] table, or its multi-skill run's ``multiskill.skill_env``
    of the skill (the skill table's own where neither says)."""
    metadata = getattr(policy, "metadata", None) or {}
    config = metadata.get("config") or {}
    if metadata.get("skill") not in (None, skill):  # another skill's policy: nothing of this one's
        return {}
    if is_multiskill(config):
        table = (config["multiskill"].get("skill_env") or {}).get(skill) or {}
    else:
        table = config.get("env") or {}
    return {key: table[key] for key in ("target_velocity", "turn_rate") if key in table}


# ================================================================================================
# The run: what training.train_run, the one training loop, needs of a multi-skill run
# ================================================================================================
class MultiSkillRun:
    """A multi-skill run for ``training.train_run``: the env with every skill, its ``PPOTrainer``
    (``make_multiskill_trainer``), and how its checkpoints (every policy in one file), starting weights
    (``POLICY=RUN``), curriculum files (``curriculum_<skill>.csv``) and progress line look. ``rollout_threads``: torch's threads
    while collecting (``runs.apply_threads``)."""

    def __init__(self, config, rollout_threads=None):
        check_multiskill(config)  # one line for a bad table or device, before the env is built
        self.config = config
        seed = config["run"]["seed"]
        self.env = make_multiskill_env(config, seed=seed)
        self.trainer = make_multiskill_trainer(self.env, config, seed=seed, rollout_threads=rollout_threads)

    def curriculum_files(self):
        return {name: f"curriculum_{name}.csv" for name in self.env.curricula}

    def curriculum_columns(self):
        return {f"{name}/lesson": float(np.mean(controller.lessons()))
                for name, controller in self.env.curricula.items()}

    def save(self, path):
        checkpoints.save_checkpoint(path, self.trainer, self.config, "biped")

    def restore(self, path):
        data = checkpoints.load_checkpoint(path)
        if not checkpoints.holds_skills(data):
            raise CheckpointError(f"{path} is a single-skill run's checkpoint, not this multi-skill run's")
        try:
            self.trainer.load_state_dict(data)
        except ValueError as error:
            raise CheckpointError(f"{path}: {error}") from None

    def start_from(self, sources, results_dir):
        for name, path in initialize_policies(self.trainer, sources or (), results_dir).items():
            yield f"initialised the {name} policy's weights and normaliser from {path}"

    def progress_line(self, row):
        trainer = self.trainer
        per_policy = "  ".join(f"{name} {row.get(name + '/learned_steps', 0)} steps" for name in trainer.names)
        errors = "  ".join(f"{name} |v-v̂| {row[name + '/speed_error']:.2f}" for name in trainer.env.skills
                           if not math.isnan(row[name + "/speed_error"]))
        return progress_line(row, self.config["ppo"]["max_steps"],
                             f"  switches {row['switches']}  falls {row['falls']}  {per_policy}  {errors}")


# ================================================================================================
# Evaluation under heuristic switching, unassisted
# ================================================================================================
SETTLE_TOLERANCE = 0.1  # m/s: settled after a switch once the 1 s mean speed is this close to the new target


class SwitchTracker:
    """What ``evaluate_switching`` measures at each decision, beside the episodes: per skill the
    error |v̄ − v̂| of the forward speed v̄ averaged over the last second against the target v̂, and the
    time from a switch until v̄ settles within ``SETTLE_TOLERANCE`` of the new target (or the next
    switch or a fall comes first: unsettled)."""

    def __init__(self, env):
        self.env, n = env, env.num_envs
        self.window = max(1, round(1.0 / env.control_dt))
        self.speeds = np.zeros((n, self.window))  # the last second of forward speeds, a ring
        self.t, self.since_switch, self.settling = 0, np.zeros(n), np.zeros(n, bool)
        self.settle_times, self.unsettled = [], 0
        self.error_sum, self.error_count = np.zeros(len(env.skills)), np.zeros(len(env.skills))

    def step(self, info, done):
        """After a step, before the controller decides (the skills are those that acted)."""
        self.speeds[:, self.t % self.window] = info["pelvis_velocity"][:, 0]
        self.t += 1
        mean_speed = self.speeds[:, :min(self.t, self.window)].mean(axis=1)
        error = np.abs(mean_speed - info["target_velocity"])
        np.add.at(self.error_sum, self.env.agent_skill, error)
        np.add.at(self.error_count, self.env.agent_skill, 1.0)
        self.since_switch += self.env.control_dt
        settled_now = self.settling & (error < SETTLE_TOLERANCE)
        self.settle_times += self.since_switch[settled_now].tolist()
        self.settling &= ~settled_now
        self.unsettled += int(np.sum(self.settling & done))
        self.settling &= ~done
        self.speeds[done] = 0.0

    def switched(self, switched):
        """After the controller decided: the agents it switched start settling."""
        self.unsettled += int(np.sum(self.settling & switched))
        self.settling |= switched
        self.since_switch[switched] = 0.0


def evaluate_switching(run_dir, episodes=10, seconds=60.0, interval=(2.0, 4.0), seed=10_000, checkpoint="latest",
                       switch_at=None, deterministic=True):
    """Run a multi-skill run's policies unassisted under the heuristic input, a switch every
    t ~ U(interval) s per agent (with the run's own switch timing, or ``switch_at``), ``episodes``
    agents for ``seconds`` s each (an agent that falls starts again and goes on:
    ``edubiped.rl.evaluation.run_episodes`` over a fixed number of decisions). Returns a dict:
    switches, falls, ``falls_per_100_switches``; per skill ``<skill>/speed_error``, the mean over its
    decisions of |v̄ − v̂| (v̄: forward speed averaged over the last second, m/s); ``settle_seconds``,
    the mean time from a switch until |v̄ − v̂_new| < 0.1 m/s, over the switches that settled before
    the next switch or a fall, and ``settled_fraction``, their share (``SwitchTracker``)."""
    run_dir = Path(run_dir)
    config = load_run_config(run_dir)
    table = check_multiskill(config)
    policies = load_skill_policies(run_dir, checkpoint)
    probe_dt = config["env"].get("physics_dt", 0.005) * config["env"].get("decision_period", 6)
    steps = max(1, round(seconds / probe_dt))
    env = make_multiskill_env(config, seed=seed, num_agents=episodes, assisted=False, episode_steps=steps)
    controller = make_controller(env, table, seed, interval=interval, switch_at=switch_at)
    by_skill = [policies[name] for name in env.skills]

    def act(obs):  # each agent with its active skill's policy, one forward pass per skill in play
        actions = np.zeros((env.num_envs, env.single_action_space.shape[0]))
        for s in np.unique(env.agent_skill):
            rows = env.agent_skill == s
            actions[rows] = by_skill[s].act(obs[rows], deterministic)
        return actions

    tracker = SwitchTracker(env)
    records, _, _ = run_episodes(env, act, seed, decisions=steps, controller=controller, on_step=tracker.step,
                                 on_switch=tracker.switched,
                                 after_reset=lambda env: assign_start_skills(env, controller, table["skills"]))
    env.close()
    unsettled = tracker.unsettled + int(tracker.settling.sum())
    settle_times, switches, falls = tracker.settle_times, controller.switches, int(records["fell"].sum())
    result = {"run": run_dir.name, "episodes": episodes, "seconds": seconds, "switches": switches, "falls": falls,
              "falls_per_100_switches": 100.0 * falls / switches if switches else float("nan"),
              "settle_seconds": float(np.mean(settle_times)) if settle_times else float("nan"),
              "settled_fraction": len(settle_times) / (len(settle_times) + unsettled)
              if settle_times or unsettled else float("nan"),
              "timed_out_switches": controller.timed_out, "policy": table["policy"],
              "env_steps_trained": int(by_skill[0].metadata["env_steps"])}
    for s, name in enumerate(env.skills):
        count = tracker.error_count[s]
        result[f"{name}/speed_error"] = float(tracker.error_sum[s] / count) if count else float("nan")
    return result
