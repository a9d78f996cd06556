"""Several skills trained in conjunction, one PPO policy per skill (seed paper §5.5), and the baseline.

A multi-skill run (a configuration with a ``[multiskill]`` table, ``edubiped/configs/multiskill.toml``)
drives one ``BipedVecEnv`` whose agents each have an active skill, set by a ``ControllerAgent`` with
the paper's DecisionHeuristic (``edubiped.envs.controller``). With ``policy = "per_skill"`` every skill
has its own ``SkillPolicy``: actor-critic, optimiser, observation normaliser, return scale and (in the
env) curriculum. At each step agent k acts with the policy of its active skill σ_k, and the step's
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
import time
from pathlib import Path

import numpy as np
import torch

from curriculum import Curriculum
from edubiped import config as config_module
from edubiped.config import ConfigError
from edubiped.envs.observations import fit_observation
from edubiped.rl.checkpoints import CheckpointError, atomic_torch_save, find_checkpoint, load_checkpoint_file
from edubiped.rl.evaluation import run_episodes
from edubiped.rl.metrics import progress_line
from edubiped.rl.runs import load_run_config
from edubiped.rl.ppo import (ActorCritic, RunningObsNormalizer, TrainedPolicy, apply_log_std_schedule,
                             batched_values, compute_gae, explained_variance, numpy_to_tensors, ppo_update,
                             scheduled_log_std, tensors_to_numpy)
from edubiped.rl.symmetry import symmetry_maps
from edubiped.envs import BipedVecEnv
from edubiped.envs.controller import FOOT_EVENTS, ControllerAgent, HeuristicInput
from edubiped.envs.skills import PER_SKILL_ENV_KEYS, SKILL_TABLE
from edubiped.rl import checkpoints

FORMAT = "edubiped-multiskill-v1"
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
# One skill's learner
# ================================================================================================
class SkillPolicy:
    """One policy's PPO state: actor-critic, Adam, observation normaliser, return scale, counters."""

    def __init__(self, name, obs_dim, act_dim, ppo, device="cpu"):
        self.name, self.ppo, self.device = name, dict(ppo), torch.device(device)
        self.model = ActorCritic(obs_dim, act_dim, ppo["num_layers"], ppo["hidden_units"], ppo["activation"],
                                 ppo["init_log_std"]).to(self.device)
        if scheduled_log_std(ppo, 0) is not None:  # σ follows the schedule: not a trained parameter
            self.model.log_std.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=ppo["learning_rate"], eps=ppo["adam_eps"])
        self.normalizer = RunningObsNormalizer(obs_dim, ppo["obs_clip"], ppo["normalize"])
        self.return_stats = RunningObsNormalizer(1, clip=10.0, enabled=ppo["normalize_reward"])
        self.env_steps = 0  # steps this policy has learned from
        self.updates = 0

    def state_dict(self):
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "normalizer": self.normalizer.state_dict(), "return_stats": self.return_stats.state_dict(),
                "env_steps": self.env_steps, "updates": self.updates, "ppo": self.ppo}

    def load_state_dict(self, state, weights_only=False):
        self.model.load_state_dict(state["model"])
        self.normalizer.load_state_dict(state["normalizer"])
        if weights_only:
            return
        self.optimizer.load_state_dict(state["optimizer"])
        self.return_stats.load_state_dict(state["return_stats"])
        self.env_steps, self.updates = int(state["env_steps"]), int(state["updates"])


# ================================================================================================
# The trainer
# ================================================================================================
class MultiSkillTrainer:
    """Every policy of a multi-skill run, the env, the controller and the counters: all a checkpoint
    restores (module docstring). ``train_one_update()`` runs one round and returns its metrics row."""

    def __init__(self, env, config, seed=0, rollout_threads=None):
        self.env, self.config, self.rollout_threads = env, config, rollout_threads
        self.table = check_multiskill(config)
        self.ppo = dict(config["ppo"])
        self.num_envs = env.num_envs
        self.obs_dim = int(env.single_observation_space.shape[0])
        self.act_dim = int(env.single_action_space.shape[0])
        torch.manual_seed(seed)
        np.random.seed(seed)
        self.generator = torch.Generator().manual_seed(seed)  # action noise and minibatch order, all policies
        self.names = policy_names(self.table)
        self.policies = [SkillPolicy(name, self.obs_dim, self.act_dim, skill_ppo(config, name))
                         for name in self.names]
        self.owner_of_skill = policy_of_skill(self.table)
        # Yu et al. 2018's mirror-symmetry loss for the policies whose symmetry_weight > 0 (one set of maps)
        self.symmetry = symmetry_maps(self.obs_dim, self.act_dim) if any(
            policy.ppo.get("symmetry_weight", 0.0) > 0.0 for policy in self.policies) else None
        self.controller = make_controller(env, self.table, seed)
        env.reset(seed=seed)
        self.allowed = skills_at(self.table, 0)
        assign_start_skills(env, self.controller, self.allowed)
        self.obs = env.observation()
        self.segment_length = np.zeros(self.num_envs, np.int64)
        self.discounted_return = np.zeros(self.num_envs)
        self.env_steps = 0
        self.updates = 0  # rounds
        self.best_return = -float("inf")
        self.interrupted = None

    def done(self):
        return self.env_steps >= self.ppo["max_steps"]

    def learning_rate(self, policy, env_steps=None):
        """``policy``'s learning rate after ``env_steps`` (default: the run's so far)."""
        lr = policy.ppo["learning_rate"]
        if policy.ppo["learning_rate_schedule"] == "linear":
            lr *= max(1.0 - (self.env_steps if env_steps is None else env_steps) / self.ppo["max_steps"], 0.0)
        return lr

    def _schedule(self):
        """The setup's skills for this round; a change moves agents off the skills no longer trained
        (between rounds, where every segment ends anyway)."""
        allowed = skills_at(self.table, self.env_steps)
        if allowed != self.allowed:
            self.allowed = allowed
            self.controller.set_allowed(allowed)
            self.controller.move_to_allowed()
            self.obs = self.env.observation()

    @torch.no_grad()
    def collect(self, num_steps):
        """``num_steps`` decisions of every agent, each acting with its active skill's policy. Returns
        the (T, N) grid: raw observations, the observation after each step as the acting policy saw it
        (``final_obs`` at a truncation), actions, rewards, the acting policy, termination, segment ends."""
        env, n, policies = self.env, self.num_envs, self.policies
        grid = {"obs": torch.zeros(num_steps, n, self.obs_dim), "next_obs": torch.zeros(num_steps, n, self.obs_dim),
                "actions": torch.zeros(num_steps, n, self.act_dim), "log_probs": torch.zeros(num_steps, n),
                "rewards": torch.zeros(num_steps, n), "owner": torch.zeros(num_steps, n, dtype=torch.long),
                "skill": torch.zeros(num_steps, n, dtype=torch.long),
                "terminated": torch.zeros(num_steps, n, dtype=torch.bool),
                "segment_ends": torch.zeros(num_steps, n, dtype=torch.bool),
                "discounted_returns": torch.zeros(num_steps, n, dtype=torch.float64)}
        episode_returns, episode_lengths, falls, switches = [], [], 0, 0
        speed_error = np.zeros((2, len(env.skills)))  # Σ |v_x − v̂| and the count, per skill
        for t in range(num_steps):
            skill = env.agent_skill.copy()
            owner = self.owner_of_skill[skill]
            obs = torch.from_numpy(self.obs)
            noise = torch.randn((n, self.act_dim), generator=self.generator)
            actions = torch.zeros(n, self.act_dim)
            log_probs = torch.zeros(n)
            for p in np.unique(owner):  # one forward pass per policy in play, never one per agent
                rows = torch.from_numpy(np.flatnonzero(owner == p))
                model = policies[p].model
                mean = model.actor_mean(policies[p].normalizer.normalize(obs[rows]))
                std = model.log_std.exp()
                actions[rows] = mean + std * noise[rows]
                log_probs[rows] = torch.distributions.Normal(mean, std).log_prob(actions[rows]).sum(-1)
            next_obs, reward, term, trunc, info = env.step(actions.clamp(-1.0, 1.0).numpy())
            term = np.asarray(term, bool)
            trunc = np.asarray(trunc, bool) & ~term
            done = term | trunc
            seen_next = np.asarray(next_obs, np.float32).copy()  # s_{t+1} as the acting policy sees it
            if trunc.any():
                seen_next[trunc] = np.asarray(info["final_obs"], np.float32)[trunc]
            switched = self.controller.decide(done)  # may hand agents to another skill, no reset
            handed_over = self.owner_of_skill[env.agent_skill] != owner
            self.discounted_return = self.discounted_return * self.ppo["gamma"] + np.asarray(reward, np.float64)
            grid["discounted_returns"][t] = torch.from_numpy(self.discounted_return)
            self.segment_length += 1
            ends = done | handed_over | (self.segment_length >= self.ppo["time_horizon"])
            self.segment_length[ends] = 0
            self.discounted_return[done | handed_over] = 0.0
            grid["obs"][t], grid["next_obs"][t] = obs, torch.from_numpy(seen_next)
            grid["actions"][t], grid["log_probs"][t] = actions, log_probs
            grid["rewards"][t] = torch.from_numpy(np.asarray(reward, np.float32))
            grid["owner"][t], grid["skill"][t] = torch.from_numpy(owner), torch.from_numpy(skill)
            grid["terminated"][t], grid["segment_ends"][t] = torch.from_numpy(term), torch.from_numpy(ends)
            np.add.at(speed_error[0], skill, np.abs(info["pelvis_velocity"][:, 0] - info["target_velocity"]))
            np.add.at(speed_error[1], skill, 1.0)
            if np.any(info.get("_episode", False)):
                mask = np.asarray(info["_episode"], bool)
                episode_returns += np.asarray(info["episode"]["r"])[mask].tolist()
                episode_lengths += np.asarray(info["episode"]["l"])[mask].tolist()
            falls += int(np.sum(info["fell"]))
            switches += int(switched.sum())
            self.obs = env.observation()  # the targets as the controller set them
        grid["segment_ends"][-1] = True  # the round ends every segment: bootstrap from V(s_T)
        grid.update(episode_returns=episode_returns, episode_lengths=episode_lengths, falls=falls, switches=switches,
                    speed_error=speed_error)
        return grid

    def train_one_update(self):
        """One round: collect, then every policy with steps in it updates on its own steps."""
        start = time.perf_counter()
        self._schedule()
        in_play = np.unique(self.owner_of_skill[[self.env.skills.index(name) for name in self.allowed]])
        for policy in self.policies:  # σ over the run's steps, as the learning rate
            apply_log_std_schedule([policy.model], {**policy.ppo, "max_steps": self.ppo["max_steps"]}, self.env_steps)
        num_steps = max(1, math.ceil(self.ppo["buffer_size"] * len(in_play) / self.num_envs))
        update_threads = torch.get_num_threads()
        if self.rollout_threads:
            torch.set_num_threads(min(self.rollout_threads, update_threads))
        grid = self.collect(num_steps)
        torch.set_num_threads(update_threads)
        rollout_seconds = time.perf_counter() - start
        start = time.perf_counter()
        advantages, returns, values = self.advantages(grid)
        # The counters move once every policy has updated (a Ctrl-C before leaves them, and latest.pt,
        # at the last whole round); the learning rates are those of the steps after this round.
        env_steps, updates = self.env_steps + num_steps * self.num_envs, self.updates + 1
        episodes = grid["episode_returns"]
        row = {"update": updates, "env_steps": env_steps, "episodes": len(episodes),
               "mean_return": float(np.mean(episodes)) if episodes else float("nan"),
               "mean_length": float(np.mean(grid["episode_lengths"])) if episodes else float("nan"),
               "falls": grid["falls"], "switches": grid["switches"], "skills_in_training": len(self.allowed)}
        for s, name in enumerate(self.env.skills):
            total, count = grid["speed_error"][:, s]
            row[f"{name}/steps"] = int(count)
            row[f"{name}/speed_error"] = total / count if count else float("nan")
            row[f"{name}/mean_reward"] = float(grid["rewards"][grid["skill"] == s].mean()) if count else float("nan")
        for p, policy in enumerate(self.policies):
            row.update(self._update_policy(p, policy, grid, advantages, returns, values, env_steps))
        self.env_steps, self.updates = env_steps, updates
        update_seconds = time.perf_counter() - start
        row.update(rollout_seconds=rollout_seconds, update_seconds=update_seconds,
                   steps_per_second=num_steps * self.num_envs / (rollout_seconds + update_seconds))
        return row

    def advantages(self, grid, update_return_stats=True):
        """(advantages, value targets, values), each (T, N), of a collected grid: every step valued by
        the critic of the policy that acted, V_{p_t}(s_t) and V_{p_t}(s_{t+1}), rewards scaled by that
        policy's return scale, then one ``compute_gae`` (module docstring)."""
        owner = grid["owner"]
        values, next_values = torch.zeros_like(grid["rewards"]), torch.zeros_like(grid["rewards"])
        rewards = grid["rewards"].clone()
        for p, policy in enumerate(self.policies):
            mask = owner == p
            if not mask.any():
                continue
            norm = policy.normalizer.normalize
            values[mask] = batched_values(policy.model, norm(grid["obs"][mask]))
            next_values[mask] = batched_values(policy.model, norm(grid["next_obs"][mask]))
            if policy.ppo["normalize_reward"]:  # each policy scales by the std of its own discounted returns
                if update_return_stats:
                    policy.return_stats.update(grid["discounted_returns"][mask].reshape(-1, 1))
                scale = 1.0 / math.sqrt(float(policy.return_stats.var[0]) + 1e-8)
                rewards[mask] = (rewards[mask] * scale).clamp(-10.0, 10.0)
        grid["scaled_rewards"], grid["next_values"] = rewards, next_values
        advantages, returns = compute_gae(rewards, values, next_values, grid["terminated"], grid["segment_ends"],
                                          self.ppo["gamma"], self.ppo["lambd"])
        return advantages, returns, values

    def _update_policy(self, p, policy, grid, advantages, returns, values, env_steps):
        """PPO on the steps policy ``p`` took (only those), then its normaliser; its metrics.
        ``env_steps``: the run's steps after this round (the learning rate's schedule)."""
        mask = grid["owner"] == p
        count = int(mask.sum())
        prefix = f"{policy.name}/"
        if count == 0:
            return {prefix + "learned_steps": 0}
        lr = self.learning_rate(policy, env_steps)
        for group in policy.optimizer.param_groups:
            group["lr"] = lr
        device = policy.device
        batch = {"obs": policy.normalizer.normalize(grid["obs"][mask]).to(device),
                 "actions": grid["actions"][mask].to(device), "log_probs": grid["log_probs"][mask].to(device),
                 "advantages": advantages[mask].to(device), "returns": returns[mask].to(device),
                 "values": values[mask].to(device)}
        ppo = policy.ppo
        symmetry, weight = {}, ppo.get("symmetry_weight", 0.0)
        if weight > 0.0:  # mirror the raw observations, then this policy's (frozen) normaliser
            mirrored = self.symmetry.mirror_observations(grid["obs"][mask])
            batch["mirrored_obs"] = policy.normalizer.normalize(mirrored).to(device)
            symmetry = {"symmetry_weight": weight, "action_mirror": self.symmetry.action(device)}
        policy.model.train()
        stats = ppo_update(policy.model, policy.optimizer, batch, ppo["num_epoch"], min(ppo["batch_size"], count),
                           ppo["epsilon"], ppo["beta"], ppo["value_loss_coef"], ppo["max_grad_norm"],
                           ppo["clip_value_loss"], ppo["normalize_advantage"], self.generator, **symmetry)
        policy.model.eval()
        policy.normalizer.update(grid["obs"][mask])
        policy.env_steps += count
        policy.updates += 1
        return {prefix + "learned_steps": count, prefix + "updates": policy.updates, prefix + "learning_rate": lr,
                prefix + "policy_loss": stats.get("policy_loss", float("nan")),
                prefix + "value_loss": stats.get("value_loss", float("nan")),
                prefix + "approx_kl": stats.get("approx_kl", float("nan")),
                prefix + "explained_variance": explained_variance(values[mask], returns[mask]),
                prefix + "action_std": float(policy.model.log_std.detach().exp().mean()),
                prefix + "nan_stopped": stats["nan_stopped"],
                **({prefix + "symmetry_loss": stats.get("symmetry_loss", float("nan"))} if weight > 0.0 else {})}

    # -- checkpoints: every policy, the env, the controller and the counters ---------------------
    def state_dict(self):
        return {"format": FORMAT, "policies": {policy.name: policy.state_dict() for policy in self.policies},
                "controller": numpy_to_tensors(self.controller.state_dict()),
                "env_state": numpy_to_tensors(self.env.get_state()), "generator": self.generator.get_state(),
                "torch_rng": torch.get_rng_state(), "last_obs": torch.from_numpy(self.obs.copy()),
                "segment_length": torch.from_numpy(self.segment_length.copy()),
                "discounted_return": torch.from_numpy(self.discounted_return.copy()),
                "allowed": list(self.allowed), "env_steps": self.env_steps, "updates": self.updates,
                "best_return": self.best_return, "obs_dim": self.obs_dim, "act_dim": self.act_dim,
                "num_envs": self.num_envs, "skills": list(self.env.skills)}

    def load_state_dict(self, state):
        missing = sorted(set(self.names) - set(state["policies"]))
        if missing:
            raise CheckpointError(f"the checkpoint has no policy for {missing}; it holds {sorted(state['policies'])}")
        for policy in self.policies:
            policy.load_state_dict(state["policies"][policy.name])
        self.controller.load_state_dict(tensors_to_numpy(state["controller"]))
        if int(state["num_envs"]) == self.num_envs:
            self.env.set_state(tensors_to_numpy(state["env_state"]))
            self.obs = state["last_obs"].numpy().copy()
            self.segment_length = state["segment_length"].numpy().copy()
            self.discounted_return = state["discounted_return"].numpy().copy()
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        self.allowed = tuple(state["allowed"])
        self.env_steps, self.updates = int(state["env_steps"]), int(state["updates"])
        self.best_return = float(state["best_return"])


def save_checkpoint(path, trainer, config):
    atomic_torch_save(dict(trainer.state_dict(), config=config, env="biped"), path)


def load_checkpoint(path):
    """A multi-skill checkpoint (``weights_only``), or CheckpointError in one line."""
    return load_checkpoint_file(path, FORMAT, "a multi-skill checkpoint")


def export_skill_policy(path_or_run, out_path, skill=None, checkpoint="best", results_dir="results"):
    """``edubiped export-policy``: of a multi-skill run, the policy of ``skill`` in the slim
    single-policy format of ``checkpoints.export_policy`` (what edubiped/policies/ holds); of a
    single-skill run (``skill`` None), that run's. Returns the size in bytes; CheckpointError in one
    line for a missing or unknown skill."""
    path = find_checkpoint(path_or_run, checkpoint, results_dir)
    try:
        run = load_checkpoint(path)
    except CheckpointError:
        if skill is not None:
            raise CheckpointError(f"{path} is a single-skill run: export it without a skill") from None
        return checkpoints.export_policy(path, out_path)
    skills = list(run["config"]["multiskill"]["skills"])
    if skill not in skills:
        raise CheckpointError(f"{path} is a multi-skill run: name the skill to export, one of {', '.join(skills)}")
    names = policy_names(run["config"]["multiskill"])
    policy = run["policies"][names[policy_of_skill(run["config"]["multiskill"])[skills.index(skill)]]]
    data = {"format": checkpoints.FORMAT, "model": policy["model"], "normalizer": policy["normalizer"],
            "obs_dim": run["obs_dim"], "act_dim": run["act_dim"], "skill": skill, "env": "biped",
            "config": dict(run["config"], ppo=policy["ppo"]), "env_steps": int(policy["env_steps"])}
    atomic_torch_save(data, out_path)
    return Path(out_path).stat().st_size


def load_skill_policies(path_or_run, checkpoint="latest", results_dir="results", seed=0):
    """{skill: TrainedPolicy} of a multi-skill run (the baseline: the same policy for every skill)."""
    path = find_checkpoint(path_or_run, checkpoint, results_dir)
    data = load_checkpoint(path)
    config = data["config"]
    table = config["multiskill"]
    loaded = {}
    for name, state in data["policies"].items():
        ppo = state["ppo"]
        model = ActorCritic(int(data["obs_dim"]), int(data["act_dim"]), ppo["num_layers"], ppo["hidden_units"],
                            ppo["activation"])
        model.load_state_dict(state["model"])
        normalizer = RunningObsNormalizer(int(data["obs_dim"]))
        normalizer.load_state_dict(state["normalizer"])
        loaded[name] = TrainedPolicy(model, normalizer, {
            "skill": name, "obs_dim": int(data["obs_dim"]), "act_dim": int(data["act_dim"]),
            "env_steps": int(data["env_steps"]), "config": config, "env": "biped", "path": str(path)}, seed=seed,
            fit_observation=fit_observation)
    names = policy_names(table)
    return {skill: loaded[names[p]] for skill, p in zip(table["skills"], policy_of_skill(table))}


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
        try:
            data = load_checkpoint(path)  # a multi-skill run's
        except CheckpointError:
            data = checkpoints.load_checkpoint(path)  # a single-skill run's, or its one-line error
        state = data  # a single-skill run's checkpoint holds one policy's model and normaliser
        if data.get("format") == FORMAT:
            if name not in data["policies"]:
                raise CheckpointError(f"{path} holds no {name!r} policy; it holds {sorted(data['policies'])}")
            state = dict(data["policies"][name], obs_dim=data["obs_dim"])
        state = checkpoints.add_inputs(state, trainer.obs_dim)  # new inputs (clock, turn) join at zero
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
    """A multi-skill run for ``training.train_run``: the env with every skill, a ``MultiSkillTrainer``,
    and how its checkpoints (every policy in one file), starting weights (``POLICY=RUN``), curriculum
    files (``curriculum_<skill>.csv``) and progress line look. ``rollout_threads``: torch's threads
    while collecting (``runs.apply_threads``)."""

    def __init__(self, config, rollout_threads=None):
        check_multiskill(config)  # one line for a bad table or device, before the env is built
        self.config = config
        seed = config["run"]["seed"]
        self.env = make_multiskill_env(config, seed=seed)
        self.trainer = MultiSkillTrainer(self.env, config, seed=seed, rollout_threads=rollout_threads)

    def curriculum_files(self):
        return {name: f"curriculum_{name}.csv" for name in self.env.curricula}

    def curriculum_columns(self):
        return {f"{name}/lesson": float(np.mean(controller.lessons()))
                for name, controller in self.env.curricula.items()}

    def save(self, path):
        save_checkpoint(path, self.trainer, self.config)

    def restore(self, path):
        self.trainer.load_state_dict(load_checkpoint(path))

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
