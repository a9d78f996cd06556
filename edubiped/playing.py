"""What ``edubiped play`` plays: the policies of a run, or the shipped ones, and the env they need.

``choose(run, skill, ...)`` decides it: a multi-skill RUN plays each skill's policy, switched by the
player's speed axis (``edubiped.envs.player_env.PlayerSkillEnv``); no RUN plays the shipped stand and
walk together where both ship, else the policy shipped for ``skill``, else the zero action (the
ready stance); a single-skill RUN plays its one policy. It returns a ``Playable``: the env factory,
the policy (or the policies by skill), the skill to start in, and what to tell the player. The
viewer and its play loop are ``edubiped.render.player``; the command is ``edubiped.cli.play``.
"""
import math
from dataclasses import dataclass, field

import numpy as np

from curriculum import Curriculum
from edubiped.config import ConfigError, load_config
from edubiped.envs import BipedEnv, BipedVecEnv
from edubiped.envs.config import resolve_config
from edubiped.envs.observations import fit_observation
from edubiped.envs.player_env import PlayerSkillEnv
from edubiped.envs.skills import PER_SKILL_ENV_KEYS, SKILL_TABLE
from edubiped.render.player import (
    DEFAULT_SCHEDULE_SECONDS, DEFAULT_SPEED_SCHEDULE, DRIVE_SCHEDULE, DRIVE_SCHEDULE_SECONDS,
)
from edubiped.rl import multiskill
from edubiped.rl import checkpoints
from edubiped.rl.checkpoints import CheckpointError, find_checkpoint

MULTISKILL_SHIPPED = ("stand", "walk")  # the shipped multi-skill biped: both policies, in the skill keys' order
#: What a training env does that a game leaves to the player: random pushes (the player's is `p`) and
#: new commands drawn every few seconds (the player's are the arrow keys).
PLAYER_ENV = {"push_force": 0.0, "command_interval": 0.0}
#: Decisions in a live game's episode (the most env.episode_steps allows, hours): a player plays on
#: until a fall or ``r``, where the training's time limit (1,000 decisions, 30 s) would end the game.
LIVE_EPISODE_STEPS = 1_000_000


class UnknownSkill(ConfigError):
    """A skill to play that the run has no policy for (``--skill``), in one line."""


class ZeroPolicy:
    """Always the zero action: every joint at the middle of its target range."""

    def __init__(self, action_space):
        self.action_shape = action_space.shape
        self.metadata = {}

    def act(self, obs, deterministic=True):
        return np.zeros(self.action_shape, dtype=np.float32)


def env_factory(skill, policy_metadata, assist=False, episode_steps=None):
    """make_env(render_mode) for BipedEnv, with the [env] table the policy was trained with (and
    ``episode_steps``, if given); with ``assist``, the Balance Assistant at its first lesson (full
    help), its forces drawn as arrows."""
    config = policy_metadata.get("config") or {}
    env_table = dict(config.get("env", {}))
    env_table.pop("skill", None)
    env_table.pop("num_agents", None)  # play drives one agent
    env_table.update(PLAYER_ENV)
    if episode_steps is not None:
        env_table["episode_steps"] = episode_steps
    curriculum = Curriculum(dict(config.get("curriculum", {}), enabled=True)) if assist else None

    extra = {"curriculum": curriculum} if assist else {}

    def make_env(render_mode):
        return BipedEnv(skill=skill, config=env_table or None, render_mode=render_mode, **extra)

    return make_env


def shipped_multiskill():
    """{skill: TrainedPolicy} of the shipped stand and walk policies, or None unless both ship."""
    paths = {skill: checkpoints.shipped_policy_path(skill) for skill in MULTISKILL_SHIPPED}
    if any(path is None for path in paths.values()):
        return None
    return {skill: checkpoints.load_policy(str(path)) for skill, path in paths.items()}


def load_multiskill(run):
    """{skill: TrainedPolicy} of a multi-skill run (``edubiped.rl.multiskill``), or None when RUN is
    a single-skill run or checkpoint; CheckpointError in one line when there is nothing at RUN."""
    path = find_checkpoint(run)
    try:
        if not checkpoints.holds_skills(checkpoints.load_checkpoint(path)):
            return None  # one skill's policy
    except CheckpointError:
        return None  # not a checkpoint: load_policy says what it is
    return multiskill.load_skill_policies(path)


def episode_steps_for(env_table, seconds):
    """At least the decisions of ``seconds`` (so a recording is not cut by the episode's end)."""
    resolved = resolve_config("walk", {k: v for k, v in env_table.items() if k in ("physics_dt", "decision_period",
                                                                                    "episode_steps")})
    needed = math.ceil(seconds / (resolved["physics_dt"] * resolved["decision_period"])) + 1
    return max(int(resolved["episode_steps"]), needed)


def multiskill_env_factory(policies, start_skill, assist=False, seconds=None, episode_steps=None):
    """make_env(render_mode) for the biped with every skill of ``policies`` driven by the player's
    speed axis (``edubiped.envs.player_env.PlayerSkillEnv``): a multi-skill run's env (its skills,
    [env] table, curricula with ``assist`` and timed switches), or for the shipped policies the
    walk policy's [env] table with skills stand and walk."""
    # the env of the policy with a gait clock, if one has: one without reads the observation
    # without the clock (edubiped.envs.observations.fit_observation)
    configs = [policy.metadata.get("config") or {} for policy in policies.values()]
    config = max(configs, key=lambda each: float((each.get("env") or {}).get("gait_period", 0.0)))
    if multiskill.is_multiskill(config):
        config = dict(config, env=dict(config["env"], **PLAYER_ENV))
        table = config["multiskill"]
        episode_steps = episode_steps_for(config["env"], seconds) if seconds else episode_steps

        def make_env(render_mode):
            vec = multiskill.make_multiskill_env(config, num_agents=1, assisted=assist, episode_steps=episode_steps)
            env = PlayerSkillEnv(vec, table["switch_at"], table["switch_timeout"])
            if start_skill in env.skills:  # the run's schedule starts in its first skill; the player in this one
                env.set_skill(start_skill)
            return env

        return make_env

    shared = ("skill", "num_agents") + PER_SKILL_ENV_KEYS  # each skill keeps its own reward and target
    env_table = {key: value for key, value in config.get("env", {}).items() if key not in shared}
    env_table.update(PLAYER_ENV)
    # ... and the commands its policy was trained on: a walk that turns, on a range of speeds
    skill_config = {name: multiskill.trained_commands(policy, name) for name, policy in policies.items()}
    if seconds or episode_steps:
        env_table["episode_steps"] = episode_steps_for(env_table, seconds) if seconds else episode_steps
    skills = tuple(policies)

    def make_env(render_mode):
        curricula = None
        if assist:  # each skill's Balance Assistant at its first lesson, as make_multiskill_env builds them
            curricula = {name: Curriculum(dict(load_config(SKILL_TABLE[name].curriculum)["curriculum"], enabled=True))
                         for name in skills}
        return PlayerSkillEnv(BipedVecEnv(1, skill=start_skill, skills=skills, config=env_table,
                                          autoreset=False, curriculum=curricula, skill_config=skill_config))

    return make_env


@dataclass
class Playable:
    """What to play: ``make_env(render_mode)``, the ``policy`` of ``skill`` (the one to start in),
    ``policies`` by skill for a multi-skill biped (else None), the episodes' ``seconds`` (None: until
    they end), the default schedule a recording follows (``DEFAULT_SPEED_SCHEDULE``, or
    ``DRIVE_SCHEDULE`` where the walk turns; "" for none), the decisions of a live episode
    (``LIVE_EPISODE_STEPS``; None: the env's), and ``notes`` for the player."""
    make_env: object
    policy: object
    skill: str
    policies: dict = None
    seconds: float = None
    default_schedule: str = ""
    episode_steps: int = None
    notes: list = field(default_factory=list)


def choose(run=None, skill=None, assist=False, seconds=None, recording=False, scripted=False):
    """The ``Playable`` for ``edubiped play [RUN] [--skill]`` (module docstring). ``seconds``: the
    episodes' length (a recording is not cut by the episode's end); recording, 10 s by default, and
    the multi-skill biped follows the default speed schedule (``DEFAULT_SCHEDULE_SECONDS``) unless
    its commands are ``scripted`` (``DRIVE_SCHEDULE`` for ``DRIVE_SCHEDULE_SECONDS`` where the walk
    turns, ``env.turn_rate`` set). CheckpointError for nothing at RUN, UnknownSkill (a ConfigError) for a skill the
    run does not have, ConfigError for an observation of another size, each in one line."""
    notes, default_schedule = [], ""
    live = None if recording or seconds is not None else LIVE_EPISODE_STEPS
    policies = load_multiskill(run) if run is not None else (shipped_multiskill() if skill is None else None)
    if run is None and policies is not None:
        turning = multiskill.trained_commands(policies["walk"], "walk").get("turn_rate") is not None
        notes.append("playing the shipped multi-skill biped (stand.pt and walk.pt): Up/Down start and stop it"
                     + (", Left/Right turn it" if turning else ""))
    if policies is not None:
        skill = skill or ("walk" if "walk" in policies else next(iter(policies)))
        if skill not in policies:
            raise UnknownSkill(f"{skill!r} is not a skill of {run}; its skills: {', '.join(policies)}")
        if recording and not scripted:
            turns = any(((getattr(each, "metadata", {}).get("config") or {}).get("env") or {}).get("turn_rate")
                        is not None for each in policies.values())
            default_schedule = DRIVE_SCHEDULE if turns else DEFAULT_SPEED_SCHEDULE
            if seconds is None:
                seconds = DRIVE_SCHEDULE_SECONDS if turns else DEFAULT_SCHEDULE_SECONDS
        seconds = 10.0 if recording and seconds is None else seconds
        playable = Playable(multiskill_env_factory(policies, skill, assist, seconds, live), policies[skill], skill,
                            policies, seconds, default_schedule, live, notes)
    else:
        if run is None:
            shipped = checkpoints.shipped_policy_path(skill or "walk")
            if shipped is not None:
                run = str(shipped)
                notes.append(f"playing the shipped {skill or 'walk'} policy ({shipped.name})")
        policy = checkpoints.load_policy(run) if run else None
        metadata = getattr(policy, "metadata", {}) if policy is not None else {}
        skill = skill or metadata.get("skill") or "walk"
        seconds = 10.0 if recording and seconds is None else seconds
        playable = Playable(env_factory(skill, metadata, assist, live), policy, skill, None, seconds, "", live,
                            notes)
    probe = playable.make_env(None)
    try:
        if playable.policy is None:
            playable.policy = ZeroPolicy(probe.action_space)
        for name, each in (playable.policies or {skill: playable.policy}).items():
            obs_dim = getattr(each, "metadata", {}).get("obs_dim")
            try:
                if obs_dim is not None:
                    fit_observation(np.zeros(probe.observation_space.shape, np.float32), obs_dim)
            except ValueError:
                raise ConfigError(
                    f"{run or 'the shipped ' + name + ' policy'} expects observations of size {obs_dim}, but the "
                    f"{name} env gives {probe.observation_space.shape[0]}: it was trained on another version of "
                    "the env") from None
    finally:
        if hasattr(probe, "close"):
            probe.close()
    return playable
