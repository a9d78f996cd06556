"""Evaluating policies on the biped: episodes run once, recorded per episode, then reduced.

``run_episodes(env, policy, ...)`` runs one episode per agent of a ``BipedVecEnv`` (unassisted: an
env built without a curriculum), with the policy's actions as given (a deterministic policy gives
the same episodes for the same seed on the same machine), and returns a record per episode::

    fell          the episode ended in a fall
    time_alive    s, until the fall or the time limit
    forward_speed m/s, the pelvis's displacement along +x (the target's direction) over time_alive
    drift         m, |displacement across the target| (along y) at the episode's end
    mean_abs_velocity  m/s, the mean over decisions of the pelvis's horizontal speed
    switches      skill switches made in the episode
    target_velocity  m/s, the target speed at the episode's end

and, with ``gait=True``, the gait figures of all episodes (``edubiped.biped.gait``). Pushes
(``push``: force N, duration s, every s, in a random horizontal direction) and switches between
stand and walk (``switch_every``: waits drawn uniformly from (low, high) s) are options. The
acceptance of the shipped policies (``edubiped.pretrained``) and the unassisted evaluation of an
experiment's slices (``edubiped.experiments.experiment``) are reductions over these records, so
that both speak of the same forward speed.
"""
import numpy as np

from edubiped.biped.gait import GaitRecorder
from edubiped.envs import BipedVecEnv
from edubiped.envs.config import resolve_config

#: Per-episode records of ``run_episodes``, in order.
RECORDS = ("fell", "time_alive", "forward_speed", "drift", "mean_abs_velocity", "switches", "target_velocity")


def unassisted_env(skill, episodes, seconds, config=None, skills=None):
    """A ``BipedVecEnv`` of ``episodes`` agents for episodes of at most ``seconds`` s, without the
    Balance Assistant: ``config`` the env keys beyond the skill's defaults (``episode_steps`` is set
    from ``seconds``), ``skills`` the skills an agent may switch between (default: ``skill`` alone)."""
    table = dict(config or {})
    defaults = resolve_config(skill, table)
    table["episode_steps"] = max(1, round(seconds / (defaults["physics_dt"] * defaults["decision_period"])))
    return BipedVecEnv(episodes, skill=skill, skills=skills or (skill,), config=table)


def run_episodes(env, policy, seed=0, gait=False, push=None, switch_every=None, walk_speed=1.0, rng_seed=None):
    """One episode per agent of ``env`` (module docstring); agent i seeded with ``seed`` + i, as
    ``BipedVecEnv.reset`` does. ``policy``: raw observations (N, obs_dim) -> actions (N, act_dim).
    ``switch_every`` (low, high) s: stand and walk switch after waits drawn from it, the target 0 or
    ``walk_speed`` with them. ``rng_seed``: the draws of push directions and waits (default 10,000 +
    ``seed``). Returns ({record: (N,) array}, gait figures or None)."""
    n, dt = env.num_envs, env.control_dt
    obs, info = env.reset(seed=seed)
    start = info["pelvis_position"].copy()
    recorder = GaitRecorder(env) if gait else None
    rng = np.random.default_rng(10_000 + seed if rng_seed is None else rng_seed)
    next_switch = rng.uniform(*switch_every, n) if switch_every is not None else None
    running, fell, switches = np.ones(n, bool), np.zeros(n, bool), np.zeros(n, np.int64)
    time_alive, end, speed_sum, target = np.zeros(n), start.copy(), np.zeros(n), np.zeros(n)
    step = 0
    while running.any():
        now = step * dt
        if push is not None and step > 0 and step % round(push["every"] / dt) == 0:
            for k in np.flatnonzero(running):
                angle = rng.uniform(0.0, 2.0 * np.pi)
                env.push(k, (push["force"] * np.cos(angle), push["force"] * np.sin(angle), 0.0), push["duration"])
        if next_switch is not None:
            for k in np.flatnonzero(running & (now >= next_switch)):
                other = "stand" if env.active_skills()[k] == "walk" else "walk"
                env.set_skill([k], other, target_velocity=walk_speed if other == "walk" else 0.0)
                next_switch[k] += rng.uniform(*switch_every)
                switches[k] += 1
            obs = env.observation()
        obs, _, terminated, truncated, info = env.step(policy(obs))
        speed_sum[running] += np.hypot(*info["pelvis_velocity"][running, :2].T)
        done = running & (terminated | truncated)  # info is the ending step's (the env resets after it)
        if recorder is not None:
            recorder.record(env, info, done)
        time_alive[done], fell[done], end[done] = info["time"][done], info["fell"][done], info["pelvis_position"][done]
        target[done] = info["target_velocity"][done]
        running &= ~done
        step += 1
    decisions = np.maximum(np.round(time_alive / dt), 1)
    records = {"fell": fell, "time_alive": time_alive,
               "forward_speed": (end[:, 0] - start[:, 0]) / np.maximum(time_alive, 1e-9),
               "drift": np.abs(end[:, 1] - start[:, 1]), "mean_abs_velocity": speed_sum / decisions,
               "switches": switches, "target_velocity": target}
    return records, (recorder.figures() if recorder is not None else None)
