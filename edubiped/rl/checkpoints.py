"""Checkpoints: save atomically, load safely (``weights_only=True``), explain problems in one line.

A checkpoint is a dict of tensors and plain Python types only, one format for every run
(``FORMAT``): the trainer's ``state_dict()`` (``policies``: per policy name its model and optimiser
state_dicts, normaliser and return statistics, counters and ``[ppo]`` table; the RNG states, step
counters, the rollout's carry-over, the env's own state if it exposes ``get_state()``, the steering's
of a multi-skill run) plus ``format``, ``config`` (the resolved configuration), ``skill`` (the run's
skill; None for a multi-skill run) and ``env``. A policy file (``export_policy``, what
``edubiped/policies/`` ships) is the same format with only what acting needs: each policy's model,
normaliser and ``[ppo]`` table. Nothing else is ever unpickled, so a checkpoint from a stranger cannot
run code. Files written in the earlier formats of single-skill (``edubiped-ppo-v1``) and multi-skill
runs (``edubiped-multiskill-v1``) load as this one (``upgrade``).
"""
from pathlib import Path

import numpy as np
import torch

from edubiped.envs.observations import CLOCK_PART, TURN_PART, fit_observation, parts_of_size
from edubiped.files import RESUME_HINT, atomic_write
from edubiped.rl.ppo import ActorCritic, RunningObsNormalizer, TrainedPolicy

FORMAT = "edubiped-run-v2"
SINGLE_SKILL_V1 = "edubiped-ppo-v1"  # a run of one policy: its model, optimiser, ... at the top level
MULTISKILL_V1 = "edubiped-multiskill-v1"  # per-policy states, the controller and the schedule at the top
CLOCK_SIZE = CLOCK_PART[1]  # the gait clock's part of the observation (sin, cos)
TURN_SIZE = TURN_PART[1]  # the commanded turn rate's


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, explained in one line."""


def atomic_torch_save(obj, path, hint=RESUME_HINT):
    """Write to a temp file in the same folder, then os.replace (``edubiped.files.atomic_write``):
    a crash or a full disk never leaves half a file or a temp file; a failure is a WriteError."""
    return atomic_write(path, lambda tmp: torch.save(obj, tmp), hint)


def make_checkpoint(trainer, config, env_name):
    """The trainer's state with what a reader needs: format, configuration, skill, env."""
    skill = None if "multiskill" in config else config["env"]["skill"]
    return dict(trainer.state_dict(), format=FORMAT, config=config, skill=skill, env=env_name)


def save_checkpoint(path, trainer, config, env_name):
    atomic_torch_save(make_checkpoint(trainer, config, env_name), path)


def load_checkpoint_file(path):
    """The dict a checkpoint file holds, loaded with ``weights_only=True`` (nothing in it can run
    code), in any of the formats this package wrote; CheckpointError in one line otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # truncated file, not a torch file, or a forbidden pickle
        reason = str(error).strip().splitlines()[0][:120] if str(error).strip() else type(error).__name__
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupt or not an edubiped checkpoint ({reason})") from None
    if not isinstance(checkpoint, dict) or checkpoint.get("format") not in (FORMAT, SINGLE_SKILL_V1, MULTISKILL_V1):
        raise CheckpointError(f"checkpoint {str(path)!r} is not an edubiped checkpoint (format {FORMAT})")
    return checkpoint


#: The top-level keys of a single-skill checkpoint of format edubiped-ppo-v1 that are its policy's.
V1_POLICY_KEYS = ("model", "optimizer", "normalizer", "return_stats")


def upgrade(checkpoint):
    """A checkpoint of an earlier format as one of ``FORMAT`` (the same tensors, regrouped): a
    single-skill run's policy moves under ``policies[skill]``, a multi-skill run's controller and
    schedule under ``steering``."""
    if checkpoint.get("format") == SINGLE_SKILL_V1:
        config = checkpoint.get("config") or {}
        name = checkpoint.get("skill") or (config.get("env") or {}).get("skill") or "policy"
        policy = {key: checkpoint[key] for key in V1_POLICY_KEYS if key in checkpoint}
        policy.update(env_steps=int(checkpoint.get("env_steps", 0)), updates=int(checkpoint.get("updates", 0)),
                      ppo=config.get("ppo") or {})
        rest = {key: value for key, value in checkpoint.items() if key not in V1_POLICY_KEYS}
        return dict(rest, format=FORMAT, policies={name: policy}, steering=None)
    if checkpoint.get("format") == MULTISKILL_V1:
        rest = {key: value for key, value in checkpoint.items() if key not in ("controller", "allowed")}
        steering = {"controller": checkpoint["controller"], "allowed": checkpoint["allowed"]}
        return dict(rest, format=FORMAT, steering=steering, skill=None)
    return checkpoint


def load_checkpoint(path):
    """Load, upgrade (``upgrade``) and sanity-check a checkpoint or policy file; raises
    CheckpointError with a one-line reason."""
    checkpoint = upgrade(load_checkpoint_file(path))
    for key in ("policies", "obs_dim", "act_dim", "config"):
        if key not in checkpoint:
            raise CheckpointError(f"checkpoint {str(path)!r} is incomplete: it has no {key!r}")
    for name, policy in checkpoint["policies"].items():
        for key in ("model", "normalizer", "ppo"):
            if key not in policy:
                raise CheckpointError(f"checkpoint {str(path)!r} is incomplete: its {name} policy has no {key!r}")
    return checkpoint


def holds_skills(checkpoint):
    """Whether a loaded checkpoint is a multi-skill run's (policies for several skills), not one
    skill's policy (a single-skill run's, or one exported of a multi-skill run)."""
    return checkpoint.get("skill") is None and "multiskill" in checkpoint["config"]


def policy_state(checkpoint, name=None, path="checkpoint"):
    """One policy of a loaded checkpoint, with the checkpoint's ``obs_dim``: the one named ``name``,
    or the only one it holds; CheckpointError in one line otherwise."""
    policies = checkpoint["policies"]
    if name in policies:
        state = policies[name]
    elif len(policies) == 1:
        state = next(iter(policies.values()))
    else:
        raise CheckpointError(f"{path} holds the policies {', '.join(sorted(policies))}: name one of them")
    return dict(state, obs_dim=int(checkpoint["obs_dim"]))


def check_compatible(checkpoint, obs_dim, act_dim, skill=None, path="checkpoint"):
    """Refuse a checkpoint made for another observation size, action size or skill."""
    if int(checkpoint["obs_dim"]) != int(obs_dim):
        hint = ""
        env = (checkpoint.get("config") or {}).get("env") or {}
        if abs(int(checkpoint["obs_dim"]) - int(obs_dim)) == CLOCK_SIZE:  # the gait clock, one side only
            period = float(env.get("gait_period", 0.0))
            hint = f" (it was trained with env.gait_period = {period:g}: add --set env.gait_period={period:g})"
        elif abs(int(checkpoint["obs_dim"]) - int(obs_dim)) == TURN_SIZE:  # the turn rate, one side only
            hint = (f" (it was trained with env.turn_rate = {env['turn_rate']!r})" if env.get("turn_rate") is not None
                    else " (it was trained without env.turn_rate)")
        raise CheckpointError(
            f"{path} expects observations of size {checkpoint['obs_dim']}, but this env gives {obs_dim}{hint}"
        )
    if int(checkpoint["act_dim"]) != int(act_dim):
        raise CheckpointError(f"{path} has {checkpoint['act_dim']} actions, but this env has {act_dim}")
    if skill is not None and checkpoint.get("skill") not in (None, skill):
        raise CheckpointError(f"{path} was trained for skill {checkpoint['skill']!r}, not {skill!r}")


def network_shape(model_state):
    """(hidden layers, units per layer) of an ActorCritic's actor, from its state_dict."""
    weights = [tensor for key, tensor in model_state.items() if key.startswith("actor_mean.") and key.endswith(".weight")]
    return len(weights) - 1, int(weights[0].shape[0])  # the last is the head


def check_network(model_state, model, path, fix):
    """Refuse weights (``model_state``) for a network of another shape than ``model``, in one line
    that ends with ``fix(layers, units)``: how to configure a network that fits them."""
    theirs, ours = network_shape(model_state), network_shape(model.state_dict())
    if theirs != ours:
        raise CheckpointError(f"{path} holds a network of {theirs[0]} layers of {theirs[1]}, this one has "
                              f"{ours[0]} of {ours[1]}: {fix(*theirs)}")


#: A normaliser variance under which an input never varied in training: the normaliser's ε (1e-8,
#: ``RunningObsNormalizer``) dominates it, and any change of the input reads as ±clip.
UNVARIED_VARIANCE = 1e-8


def add_inputs(state, obs_dim):
    """A policy made to start a run whose observation has inputs it never read: optional parts it
    was trained without (the gait clock's sin and cos, the commanded turn rate:
    ``edubiped.envs.observations.OPTIONAL_PARTS``) and inputs that never varied while it trained
    (the commanded speed of a walk trained at one speed). Each joins the first layer of actor and
    critic with zero weights, and the normaliser with variance 1 (mean 0 for a new part, the constant
    for an unvaried input), so the policy acts as before (to the float precision of a constant) until
    training teaches it to read them. Without that, a walk trained at 1 m/s and then asked for
    0.4-1.6 m/s reads its commanded speed through a variance of 10⁻¹¹ as ±10 (the normaliser's clip):
    its first round's episodes lasted 1.5 s, against 25 s at the end of its own training.

    ``state``: a checkpoint, or one policy of a multi-skill checkpoint, with ``obs_dim`` set; its
    optional parts are fitted where ``obs_dim`` has every optional part the policy reads and more
    (anything else is for ``check_compatible`` to refuse). Examples: the shipped stand (118 inputs)
    starting a stand policy in the walk's env with a clock (120); the shipped walk (120) starting a
    walk that turns (121)."""
    theirs, ours = int(state["obs_dim"]), int(obs_dim)
    model, normalizer = dict(state["model"]), dict(state["normalizer"])
    if theirs != ours:
        try:
            had, has = parts_of_size(theirs), parts_of_size(ours)
        except ValueError:
            return state
        if any(old and not new for old, new in zip(had, has)):
            return state
        # where each of the policy's inputs goes in the new observation
        columns = torch.as_tensor(fit_observation(np.arange(ours), theirs))
        for first_layer in ("actor_mean.0.weight", "critic.0.weight"):
            weight = model[first_layer]  # (hidden_units, inputs)
            model[first_layer] = weight.new_zeros(weight.shape[0], ours).index_copy(1, columns, weight)
        normalizer["mean"] = normalizer["mean"].new_zeros(ours).index_copy(0, columns, normalizer["mean"])
        normalizer["var"] = normalizer["var"].new_ones(ours).index_copy(0, columns, normalizer["var"])
    unvaried = normalizer["var"] < UNVARIED_VARIANCE
    if theirs == ours and not bool(unvaried.any()):
        return state
    for first_layer in ("actor_mean.0.weight", "critic.0.weight"):
        model[first_layer] = model[first_layer].masked_fill(unvaried, 0.0)
    normalizer["var"] = torch.where(unvaried, torch.ones_like(normalizer["var"]), normalizer["var"])
    return dict(state, model=model, normalizer=normalizer, obs_dim=ours)


def find_checkpoint(path_or_run, which="latest", results_dir="results"):
    """Resolve a run folder / run id / file to a checkpoint path. ``which``: latest, best or a path."""
    if which not in ("latest", "best"):
        return Path(which)
    candidate = Path(path_or_run)
    if candidate.is_file():
        return candidate
    for run_dir in (candidate, Path(results_dir) / str(path_or_run)):
        if (run_dir / "checkpoints").is_dir():
            return run_dir / "checkpoints" / f"{which}.pt"
    raise CheckpointError(f"no run or checkpoint at {str(path_or_run)!r} (looked in {results_dir}/ too)")


def load_policy(path_or_run, checkpoint="latest", results_dir="results", seed=0, skill=None):
    """A :class:`edubiped.rl.ppo.TrainedPolicy` from a run folder, run id or ``.pt`` file: its
    policy, or of a multi-skill run the policy named ``skill``.

    The result has ``act(obs, deterministic=True)`` and ``metadata`` (skill, obs_dim, act_dim,
    env_steps, config, env), which is what ``edubiped play`` and ``evaluate`` need.
    """
    path = find_checkpoint(path_or_run, checkpoint, results_dir)
    return trained_policy(load_checkpoint(path), path, seed, skill)


def trained_policy(data, path, seed=0, skill=None):
    """The :class:`edubiped.rl.ppo.TrainedPolicy` of a loaded checkpoint ``data`` (read from ``path``):
    its policy, or the one named ``skill``."""
    state = policy_state(data, skill or data.get("skill"), path)
    ppo = state["ppo"]
    model = ActorCritic(int(data["obs_dim"]), int(data["act_dim"]), ppo["num_layers"], ppo["hidden_units"],
                        ppo["activation"])
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as error:
        raise CheckpointError(f"{path}: weights do not match its own config ({str(error).splitlines()[0]})") from None
    normalizer = RunningObsNormalizer(int(data["obs_dim"]))
    normalizer.load_state_dict(state["normalizer"])
    metadata = {"skill": data.get("skill") or skill, "obs_dim": int(data["obs_dim"]), "act_dim": int(data["act_dim"]),
                "env_steps": int(data.get("env_steps", 0)), "config": data["config"], "env": data.get("env"),
                "path": str(path)}
    return TrainedPolicy(model, normalizer, metadata, seed=seed, fit_observation=fit_observation)


#: What a shipped policy keeps of each policy of a training checkpoint: enough to act, nothing to
#: resume from (no optimiser, RNG or env state).
POLICY_KEYS = ("model", "normalizer", "ppo", "env_steps")


def export_policy(path_or_run, out_path, checkpoint="best", results_dir="results", skill=None):
    """Write the slim policy file of a run, or of a multi-skill run the policy of ``skill`` (its
    weights and observation normaliser, the run's configuration as ``single_skill_config`` of the
    skill), atomically to ``out_path``; returns its size in bytes."""
    path = find_checkpoint(path_or_run, checkpoint, results_dir)
    data = load_checkpoint(path)
    if holds_skills(data):
        skills = list(data["config"]["multiskill"]["skills"])
        if skill not in skills:
            raise CheckpointError(f"{path} is a multi-skill run: name the skill to export, one of {', '.join(skills)}")
    elif skill not in (None, data.get("skill")):
        raise CheckpointError(f"{path} is a run of the {data.get('skill')} skill: export it without a skill")
    skill = skill or data.get("skill")
    state = policy_state(data, skill, path)
    policy = {key: state[key] for key in POLICY_KEYS if key in state}
    config = dict(data["config"], ppo=state["ppo"])
    if holds_skills(data):
        config = single_skill_config(config, skill)
    atomic_torch_save({"format": FORMAT, "policies": {skill: policy}, "obs_dim": data["obs_dim"],
                       "act_dim": data["act_dim"], "config": config, "skill": skill,
                       "env": data.get("env"), "env_steps": int(state.get("env_steps", data.get("env_steps", 0)))},
                      out_path)
    return Path(out_path).stat().st_size


def single_skill_config(config, skill):
    """A multi-skill run's configuration as the single-skill run of ``skill`` it amounts to, for that
    skill's exported policy: ``[env]`` with the skill's ``multiskill.skill_env`` over it and
    ``env.skill`` the skill, a turn rate of 0 for a skill not asked to turn where another skill turns
    (its observation has the turn rate all the same), and no ``[multiskill]``. Whatever reads a
    policy's env from its file (``edubiped play``, the examples, ``edubiped.pretrained``) then reads
    the env it acted in."""
    table = config["multiskill"]
    skill_env = table.get("skill_env") or {}
    env = dict(config["env"], **skill_env.get(skill, {}), skill=skill)
    turning = any(each.get("turn_rate") is not None for each in [config["env"], *skill_env.values()])
    if turning and env.get("turn_rate") is None:
        env["turn_rate"] = 0.0
    return {**{key: value for key, value in config.items() if key != "multiskill"}, "env": env}


def shipped_policy_path(skill):
    """The policy shipped with the package for ``skill`` (edubiped/policies/<skill>.pt), or None."""
    path = Path(__file__).resolve().parent.parent / "policies" / f"{skill}.pt"
    return path if path.is_file() else None


# -- the env a policy needs: read from its metadata (the configuration it was trained with) ---------
def gait_period(policy):
    """The gait clock (env.gait_period, s; 0 = none) that ``policy`` was trained with, read from its
    ``metadata`` (a bare callable has none): the env it runs in must observe the same clock."""
    config = (getattr(policy, "metadata", None) or {}).get("config") or {}
    return float((config.get("env") or {}).get("gait_period", 0.0))


def env_config(policy):
    """The env keys ``policy`` needs beyond the defaults: {"gait_period": P} (its gait clock, s; 0 =
    none, the observation without the clock), its ``gait_cadence_exponent`` where its clock followed
    the commanded speed and ``gait_clock_pauses`` where it stood still at rest, and for a policy that observes a commanded turn rate {"turn_rate": 0.0}
    (straight on; set another, or turn with ``BipedVecEnv.set_turn_rate``)."""
    config = {"gait_period": gait_period(policy), **clock_keys(policy)}
    if observes_turn(policy):
        config["turn_rate"] = 0.0
    return config


def clock_keys(policy):
    """{"gait_cadence_exponent": α} where ``policy`` was trained with its clock's period following
    the commanded speed (``edubiped.envs.rewards.clock_period``), and {"gait_clock_pauses": True}
    where its clock stood still at rest, else {}: the env it runs in must run its clock the same way."""
    config = (getattr(policy, "metadata", None) or {}).get("config") or {}
    env = config.get("env") or {}
    exponent = float(env.get("gait_cadence_exponent", 0.0))
    return {**({"gait_cadence_exponent": exponent} if exponent > 0.0 else {}),
            **({"gait_clock_pauses": True} if env.get("gait_clock_pauses") else {})}


def observes_turn(policy):
    """Whether ``policy``'s observation has the commanded turn rate (``observations.TURN_PART``): a
    stand trained beside a walk that turns has it too (a bare callable: no)."""
    obs_dim = (getattr(policy, "metadata", None) or {}).get("obs_dim")
    try:
        return obs_dim is not None and parts_of_size(int(obs_dim))[1]
    except ValueError:
        return False
