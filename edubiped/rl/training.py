"""Training runs on disk: the one training loop (``train_run``, for one skill or several), its
checkpoints, resume and a run's evaluation (``evaluate_run``, over ``rl/evaluation.py``'s records).

The run folder ``results/<run-id>/``::

    config.toml            the resolved configuration (every key, defaults filled in)
    metrics.csv            one row per PPO update
    checkpoints/latest.pt  written after every update (what --resume continues from)
    checkpoints/best.pt    the update with the best mean episode return so far
    checkpoints/step_<N>.pt  every run.checkpoint_interval env steps; the newest run.keep_checkpoints kept
    plots/*.png            learning curves, made at the end (or by `edubiped plot`)
    .lock                  while a trainer holds the folder: its PID, host, start time (runlock.py)

Every file is written whole or not at all (``edubiped.files``), so a run in progress can be read. A
multi-skill run (a ``[multiskill]`` table) writes the same folder, every policy in one checkpoint and
a ``curriculum_<skill>.csv`` per skill (``rl/multiskill.py``); the folder's own helpers (its path,
preparation, configuration, signals) are ``rl/runs.py``.

The CLI in ``edubiped/cli/train.py`` is a thin layer over the functions here, so tests and notebooks can call
them directly.
"""
import signal
import threading
from pathlib import Path

import numpy as np
import torch

from curriculum import Curriculum, CurriculumMonitor
from edubiped import config as config_module
from edubiped.envs import BipedVecEnv
from edubiped.envs.rewards import ramped_cadence_exponent
from edubiped.envs.toy import PointMassVecEnv
from edubiped.files import RESUME_HINT, atomic_write_text
from edubiped.rl.checkpoints import (CheckpointError, add_inputs, check_compatible, check_network, find_checkpoint,
                                     holds_skills, load_checkpoint, load_policy, policy_state, save_checkpoint)
from edubiped.rl.evaluation import run_episodes
from edubiped.rl.events import EventMirror
from edubiped.rl.metrics import MetricsLog, progress_line
from edubiped.rl.multiskill import MultiSkillRun, is_multiskill
from edubiped.rl.ppo import PPOTrainer
from edubiped.rl.runs import (RunError, Terminated, apply_threads, load_run_config, prune_step_checkpoints,
                              raise_terminated)
from edubiped.rl.symmetry import symmetry_maps

# -- environments --------------------------------------------------------------------------------
def _make_biped(num_agents, skill, env_config, seed, curriculum=None):
    return BipedVecEnv(num_agents=num_agents, skill=skill, config=env_config, seed=seed, curriculum=curriculum)


def _make_toy(num_agents, skill, env_config, seed):
    return PointMassVecEnv(num_agents=num_agents, skill=skill, config=env_config, seed=seed)


# run.env -> factory(num_agents, skill, env_config, seed). Tests or courses may add entries.
ENV_FACTORIES = {"biped": _make_biped, "toy": _make_toy}


def check_device(config):
    """A ConfigError in one line, before anything runs, where ``run.device`` names a device torch lacks."""
    if config["run"]["device"] == "cuda" and not torch.cuda.is_available():
        raise config_module.ConfigError("run.device = \"cuda\" but torch sees no CUDA device; use cpu")


def make_env(config, seed=None, num_agents=None, assisted=True):
    """Build the vector env named by ``run.env`` from the ``[env]`` table; the biped with its
    Balance Assistant curriculum when ``[curriculum]`` is enabled and ``assisted`` (evaluation never is).

    ``skill`` and ``num_agents`` are passed as arguments, every other ``[env]`` key in ``config=``,
    where the env validates it (a ValueError listing the valid keys becomes a ConfigError here).
    """
    check_device(config)
    env_table = dict(config["env"])
    skill = env_table.pop("skill")
    agents = env_table.pop("num_agents")
    if num_agents is not None:
        agents = num_agents
    factory = ENV_FACTORIES[config["run"]["env"]]
    extra = {}
    if config["run"]["env"] == "biped" and assisted and config["curriculum"]["enabled"]:
        extra["curriculum"] = Curriculum(config["curriculum"])
    try:
        return factory(agents, skill, env_table, seed, **extra)
    except RunError:
        raise
    except ValueError as error:
        raise config_module.ConfigError(f"[env]: {error}") from None


def trainer_ppo(config):
    """The ``[ppo]`` table the trainer gets: as written, but on the toy env (a point mass, no mirror
    image) without the mirror-symmetry loss, as it runs without the curriculum (``make_env``), so a
    biped config also runs there."""
    ppo = dict(config["ppo"])
    if config["run"]["env"] == "toy":
        ppo["symmetry_weight"] = 0.0
    return ppo


def make_trainer(config, env, rollout_threads=None):
    """The ``PPOTrainer`` of a single-skill ``config`` on ``env``, with the biped's mirror maps where
    ``ppo.symmetry_weight`` > 0 (a ConfigError in one line on an env that has none)."""
    ppo = trainer_ppo(config)
    obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    mirror = symmetry_maps(obs_dim, act_dim) if ppo.get("symmetry_weight", 0.0) > 0.0 else None
    return PPOTrainer(env, ppo, seed=config["run"]["seed"], device=config["run"]["device"],
                      rollout_threads=rollout_threads, mirror=mirror, policies={config["env"]["skill"]: ppo})


# -- training: one loop for one skill or many ------------------------------------------------------
class SingleSkillRun:
    """What ``train_run`` needs of a run of one skill: the env, a ``PPOTrainer``, and how its
    checkpoints, starting weights, curriculum columns and progress line look. A multi-skill run
    (``multiskill.MultiSkillRun``) answers the same calls."""

    def __init__(self, config, rollout_threads):
        self.config, self.skill = config, config["env"]["skill"]
        seed = config["run"]["seed"]
        self.env = make_env(config, seed=seed)
        self.trainer = make_trainer(config, self.env, rollout_threads)

    def curriculum_files(self):
        """{skill: the file its lesson changes go to} (none without a curriculum)."""
        return {name: "curriculum.csv" for name in getattr(self.env, "curricula", {})}

    def curriculum_columns(self):
        controller = self.env.curriculum
        return {"lesson": float(np.mean(controller.lessons())), "assist_scale": float(np.mean(controller.scales()))}

    def save(self, path):
        save_checkpoint(path, self.trainer, self.config, self.config["run"]["env"])

    def restore(self, path):
        checkpoint = load_checkpoint(path)
        if holds_skills(checkpoint):
            raise CheckpointError(f"{path} is a multi-skill run's checkpoint, not this {self.skill} run's")
        check_compatible(checkpoint, self.trainer.obs_dim, self.trainer.act_dim, self.skill, path=str(path))
        self.trainer.load_state_dict(dict(checkpoint, policies={self.skill: policy_state(checkpoint, self.skill, path)}))

    def start_from(self, sources, results_dir):
        """Weights and normaliser from one run folder or ``.pt`` (``sources``: it, or a list of one);
        yields a line to show."""
        source = (sources[0] if sources else None) if isinstance(sources, (list, tuple)) else sources
        if source is None:
            return
        trainer = self.trainer
        path = find_checkpoint(source, "latest", results_dir)
        # a policy trained without a gait clock, a turn rate or a varying speed may start a run with them
        checkpoint = load_checkpoint(path)
        state = add_inputs(policy_state(checkpoint, self.skill, path), trainer.obs_dim)
        check_compatible(dict(checkpoint, obs_dim=state["obs_dim"]), trainer.obs_dim, trainer.act_dim,
                         None if holds_skills(checkpoint) else self.skill, path=str(path))
        check_network(state["model"], trainer.model, path, lambda layers, units: (
            f"add --set ppo.num_layers={layers} --set ppo.hidden_units={units}"))
        trainer.policies[0].load_state_dict(state, weights_only=True)
        yield f"initialised weights and normaliser from {path}"

    def progress_line(self, row):
        return progress_line(row, self.config["ppo"]["max_steps"])


def run_of(config, rollout_threads=None):
    """The run a configuration asks for: ``multiskill.MultiSkillRun`` where it has a ``[multiskill]``
    table, else a ``SingleSkillRun``."""
    return (MultiSkillRun if is_multiskill(config) else SingleSkillRun)(config, rollout_threads)


def train_run(config, run_dir, resume=False, initialize_from=None, echo=print, make_plots_at_end=True,
              stop_after_updates=None, stop_at_env_steps=None, progress=None):
    """Train with a resolved ``config`` into ``run_dir``, one skill or many (a ``[multiskill]``
    table: one policy per skill); returns its ``PPOTrainer``.

    ``resume``: continue from ``checkpoints/latest.pt`` (the config must be the run's own).
    ``initialize_from``: a run folder or ``.pt`` whose weights and normaliser start this run; for a
    multi-skill run a list of ``POLICY=RUN``.
    ``stop_after_updates``: stop early after this many updates in this call (for tests).
    ``stop_at_env_steps``: stop once this many env steps are done (an experiment's evaluation point).
    ``progress``: an ``edubiped.progress.Progress``; each update's line goes to it (with the ETA)
    instead of ``echo``. Every metrics row is also written as TensorBoard events (``rl/events.py``).
    Ctrl-C or SIGTERM stops cleanly: the update under way is dropped, ``latest.pt`` holds the last
    completed one, and ``trainer.interrupted`` says which signal ("SIGINT", "SIGTERM"; else None).
    A file that cannot be written (a full disk) raises ``edubiped.files.WriteError`` in one line,
    with every checkpoint written before intact. A non-finite loss stops that update before its
    optimiser step and says so in one line; the last good weights are kept.
    """
    run_dir = Path(run_dir)
    (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    rollout_threads = apply_threads(config)
    check_device(config)
    run = run_of(config, rollout_threads)
    env, trainer = run.env, run.trainer
    trainer.interrupted = None
    latest = run_dir / "checkpoints" / "latest.pt"
    metrics = MetricsLog(run_dir / "metrics.csv")
    monitors = {name: CurriculumMonitor(run_dir / file, env.curricula[name].curriculum,
                                        write_text=lambda path, text: atomic_write_text(path, text, RESUME_HINT))
                for name, file in run.curriculum_files().items()}
    if resume:
        run.restore(latest)
        metrics.load(keep_up_to_update=trainer.updates)
        metrics.write()
        for monitor in monitors.values():
            monitor.load(up_to_env_step=env.total_steps)
        echo(f"resuming {run_dir.name} at update {trainer.updates}, {trainer.env_steps} env steps")
    else:
        config_module.write_toml(config, run_dir / "config.toml")
        for line in run.start_from(initialize_from, run_dir.parent):
            echo(line)
        for name, monitor in monitors.items():  # the file exists from the start: the first lesson at step 0
            monitor.start(name)

    interval = config["run"]["checkpoint_interval"]
    ramp = config["env"].get("gait_cadence_ramp", 0) > 0
    saved_update = logged_update = trainer.updates
    updates_this_call = 0
    main_thread = threading.current_thread() is threading.main_thread()  # signals reach only the main thread
    previous_handler = signal.signal(signal.SIGTERM, raise_terminated) if main_thread else None
    metrics.mirror = EventMirror(run_dir, after_step=trainer.env_steps if resume else None, echo=echo)
    if progress is not None:
        goal = config["ppo"]["max_steps"]
        progress.start(total=min(goal, stop_at_env_steps) if stop_at_env_steps else goal, done=trainer.env_steps)
    try:
        while not trainer.done():
            if stop_after_updates is not None and updates_this_call >= stop_after_updates:
                break
            if stop_at_env_steps is not None and trainer.env_steps >= stop_at_env_steps:
                break
            steps_before = trainer.env_steps
            if ramp:  # the gait clock's cadence exponent grown over the run's first steps
                env.set_cadence_exponent(ramped_cadence_exponent(config["env"], trainer.env_steps))
            row = trainer.train_one_update()
            updates_this_call += 1
            if monitors:  # the curriculum: lesson changes to its file, the state in metrics
                for change in env.pop_curriculum_changes():
                    monitors[change["skill"]].record(change["env_step"], change["skill"], change)
                row.update(run.curriculum_columns())
            row["wall_seconds"] = (metrics.rows[-1]["wall_seconds"] if metrics.rows else 0.0) + \
                row["rollout_seconds"] + row["update_seconds"]
            if any(row[key] for key in row if key.endswith("nan_stopped")):
                echo(f"warning: non-finite loss at update {trainer.updates}; update stopped, last good weights kept")
            improved = row["episodes"] > 0 and row["mean_return"] > trainer.best_return
            if improved:
                trainer.best_return = row["mean_return"]
            metrics.append(row)  # first the row, then the checkpoint: rows beyond it are dropped on resume
            logged_update = trainer.updates
            run.save(latest)
            saved_update = trainer.updates
            if improved:
                run.save(run_dir / "checkpoints" / "best.pt")
            if trainer.env_steps // interval > steps_before // interval:
                run.save(run_dir / "checkpoints" / f"step_{trainer.env_steps}.pt")
                prune_step_checkpoints(run_dir / "checkpoints", config["run"]["keep_checkpoints"])
            line = run.progress_line(row)
            if progress is not None:
                progress.update(trainer.env_steps, line)
            else:
                echo(line)
    except KeyboardInterrupt as stop:
        trainer.interrupted = "SIGTERM" if isinstance(stop, Terminated) else "SIGINT"
        if saved_update != trainer.updates:  # interrupted between the update and its save
            if logged_update != trainer.updates:
                metrics.append(row)
            run.save(latest)
        echo(f"interrupted ({trainer.interrupted}): checkpoints/latest.pt holds update {trainer.updates} "
             f"({trainer.env_steps} env steps); continue with --resume")
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous_handler)
        env.close()
        metrics.close()
    if make_plots_at_end and metrics.rows:
        try:
            from edubiped.rl.plots import make_plots

            make_plots(run_dir)
        except Exception as error:  # a plotting problem must not lose a finished training
            echo(f"warning: plots not made ({error})")
    return trainer


# -- evaluation ------------------------------------------------------------------------------------
def checkpoint_episodes(run_dir, checkpoint="latest", episodes=10, seed=1, num_agents=None, deterministic=True,
                        env_changes=None, on_step=None):
    """``episodes`` unassisted episodes of a run's checkpoint in an env of its configuration (its
    ``[env]`` changed by ``env_changes``): (the policy, then ``run_episodes``' records, totals and
    gait figures)."""
    run_dir = Path(run_dir)
    config = load_run_config(run_dir)
    if env_changes:
        config = {**config, "env": {**config["env"], **env_changes}}
    policy = load_policy(run_dir, checkpoint)
    env = make_env(config, seed=seed, num_agents=num_agents or min(config["env"]["num_agents"], episodes),
                   assisted=False)  # always unassisted: what the policy does alone
    check_compatible({"obs_dim": policy.obs_dim, "act_dim": policy.act_dim, "skill": policy.skill},
                     env.single_observation_space.shape[0], env.single_action_space.shape[0],
                     config["env"]["skill"], path=policy.metadata["path"])
    max_decisions = 1_000_000 // env.num_envs + 1000  # a safety net for envs whose episodes never end
    records, totals, gait = run_episodes(env, lambda obs: policy.act(obs, deterministic), seed,
                                         gait=hasattr(env, "scene"), episodes=episodes, decisions=max_decisions,
                                         on_step=on_step)
    env.close()
    return policy, records, totals, gait


def evaluate_run(run_dir, episodes=10, seed=1, checkpoint="latest", num_agents=None, deterministic=True,
                 progress=None):
    """Run the policy for ``episodes`` episodes, unassisted (``edubiped.rl.evaluation.run_episodes``:
    the agents go on until that many have ended); return a dict of means (NaN where the env lacks a
    key). ``progress`` (an ``edubiped.progress.Progress``) is told of every episode that ends.

    Distance per episode is the pelvis's displacement along +x (the target's direction), forward
    speed, as in every evaluation, that displacement over the time alive, averaged over episodes;
    falls count episodes that ended in a fall; reward terms are means per agent-decision. ``gait``:
    the gait figures of the biped's episodes (``edubiped.biped.gait``: pelvis height, flight, strides
    per second, phase, symmetry, effort).
    """
    if progress is not None:
        progress.start(total=episodes)
    ended = [0]

    def count(info, done):
        ended[0] += int(np.sum(done))
        if progress is not None and done.any():
            progress.update(min(ended[0], episodes))

    policy, records, totals, gait = checkpoint_episodes(run_dir, checkpoint, episodes, seed, num_agents,
                                                        deterministic, on_step=count)
    whole = ~records["cut"]
    k = int(whole.sum())
    mean = lambda name: float(np.mean(records[name][whole])) if k else float("nan")  # noqa: E731
    return {
        "run": Path(run_dir).name,
        "checkpoint": policy.metadata["path"],
        "env_steps_trained": policy.metadata["env_steps"],
        "assisted": False,  # evaluation never uses the Balance Assistant
        "episodes": k,
        "mean_return": mean("return"),
        "mean_episode_length": mean("length"),
        "falls": int(np.sum(records["fell"][whole])),
        "mean_forward_speed": mean("forward_speed"),
        "mean_distance": mean("distance"),
        "reward_terms": {name: total / max(totals["decisions"], 1) for name, total in totals["reward_terms"].items()},
        "gait": gait or {},
    }
