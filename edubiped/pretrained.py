"""The policies shipped with the package, as plain callables, and the acceptance figures they must meet.

``load(skill)`` gives the shipped policy of a skill (``edubiped/policies/<skill>.pt``: actor weights
and observation normaliser) as a callable from an observation of the Gymnasium env, (obs_dim,) or
(N, obs_dim), to an action in [-1, 1]: NumPy in, NumPy out, deterministic (the policy's mean)::

    import gymnasium, edubiped
    from edubiped import pretrained
    walk = pretrained.load("walk")
    env = gymnasium.make("EduBiped-Walk-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(walk(obs))

``acceptance(...)`` runs the shipped policies unassisted, deterministic, one episode per seed, and
checks issue 14's figures (walk at 1.0 m/s for 20 s: at least 9 of 10 without a fall, mean forward
speed within ±20%, sideways drift under 1 m; stand for 20 s: 10 of 10, mean |velocity| under
0.1 m/s), with the gait figures of the walk (``edubiped.biped.gait``). ``edubiped evaluate
--pretrained`` prints them. A skill with no shipped policy is reported as not shipped, never passed.
"""
import math

import numpy as np

from edubiped.rl.checkpoints import load_policy, shipped_policy_path

#: The skills a shipped policy may exist for, in the order ``acceptance`` checks them.
SKILLS = ("walk", "stand")


def available():
    """The skills whose policy ships with this install."""
    return tuple(skill for skill in SKILLS if shipped_policy_path(skill) is not None)


class ShippedPolicy:
    """A shipped policy as a callable: ``policy(obs) -> action`` (deterministic); ``skill`` and
    ``metadata`` (env steps trained, config) say what it is."""

    def __init__(self, skill):
        path = shipped_policy_path(skill)
        self._policy = load_policy(path)
        self.skill, self.path, self.metadata = skill, path, self._policy.metadata

    def __call__(self, obs):
        return self._policy.act(obs, deterministic=True)

    def __repr__(self):
        return f"ShippedPolicy({self.skill!r}, {self.metadata.get('env_steps', '?')} env steps, {self.path.name})"


def load(skill):
    """The shipped policy of ``skill`` as a callable (module docstring); ValueError in one line for a
    skill with none, naming the ones that ship."""
    if skill not in SKILLS or shipped_policy_path(skill) is None:
        shipped = ", ".join(available()) or "none"
        raise ValueError(f"no shipped policy for {skill!r}; shipped: {shipped}")
    return ShippedPolicy(skill)


def _episodes(skill, policy, seeds, seconds, first_seed=0, gait=False):
    """``seeds`` deterministic episodes at once (agent i seeded with first_seed + i, as
    ``BipedVecEnv.reset`` does) of at most ``seconds``: per episode (fell, time alive s, forward
    speed m/s, mean |horizontal velocity| m/s, |y| at the end m), and the gait figures if asked."""
    from edubiped.biped.gait import GaitRecorder
    from edubiped.envs import BipedVecEnv
    from edubiped.envs.config import resolve_config

    defaults = resolve_config(skill)
    steps = round(seconds / (defaults["physics_dt"] * defaults["decision_period"]))
    env = BipedVecEnv(seeds, skill=skill, config={"episode_steps": steps})
    obs, info = env.reset(seed=first_seed)
    start = info["pelvis_position"].copy()
    recorder = GaitRecorder(env) if gait else None
    running, fell = np.ones(seeds, bool), np.zeros(seeds, bool)
    time_alive, end, speed_sum = np.zeros(seeds), start.copy(), np.zeros(seeds)
    while running.any():
        obs, _, terminated, truncated, info = env.step(policy(obs))
        speed_sum[running] += np.hypot(*info["pelvis_velocity"][running, :2].T)
        done = running & (terminated | truncated)  # info is the ending step's (the env resets after it)
        if recorder is not None:
            recorder.record(env, info, done)
        time_alive[done], fell[done], end[done] = info["time"][done], info["fell"][done], info["pelvis_position"][done]
        running &= ~done
    decisions = np.maximum(np.round(time_alive / env.control_dt), 1)
    result = {"fell": fell, "time_alive": time_alive,
              "forward_speed": (end[:, 0] - start[:, 0]) / np.maximum(time_alive, 1e-9),
              "mean_abs_velocity": speed_sum / decisions, "drift": np.abs(end[:, 1] - start[:, 1])}
    return result, (recorder.figures() if recorder is not None else None)


def acceptance(seeds=10, seconds=20.0, first_seed=0):
    """Issue 14's acceptance figures of the shipped policies (module docstring): {skill: {figure:
    value, ..., "checks": {name: bool}, "passed": bool}} ("shipped": False for a skill with none)."""
    report = {}
    for skill in SKILLS:
        if shipped_policy_path(skill) is None:
            report[skill] = {"shipped": False, "passed": False}
            continue
        episodes, gait = _episodes(skill, load(skill), seeds, seconds, first_seed, gait=(skill == "walk"))
        survived = int(np.sum(~episodes["fell"]))
        row = {"shipped": True, "episodes": seeds, "seconds": seconds, "survived": survived,
               "mean_forward_speed": float(np.mean(episodes["forward_speed"])),
               "max_drift": float(np.max(episodes["drift"])),
               "mean_abs_velocity": float(np.mean(episodes["mean_abs_velocity"]))}
        if skill == "walk":
            row["gait"] = gait
            row["checks"] = {f"survive {math.ceil(0.9 * seeds)} of {seeds}": survived >= math.ceil(0.9 * seeds),
                             "speed within ±20% of 1.0 m/s": abs(row["mean_forward_speed"] - 1.0) <= 0.2,
                             "drift under 1 m": row["max_drift"] < 1.0}
        else:
            row["checks"] = {f"survive {seeds} of {seeds}": survived == seeds,
                             "mean |velocity| under 0.1 m/s": row["mean_abs_velocity"] < 0.1}
        row["passed"] = all(row["checks"].values())
        report[skill] = row
    return report
