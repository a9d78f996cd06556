"""What "like walking" means, measured: the gait figures of a biped's episodes.

``GaitRecorder`` watches a ``BipedVecEnv`` step by step (``record(env, info, done)`` after each
``env.step``) and, when an agent's episode ends, turns what it saw into that episode's figures;
``figures()`` pools the episodes. Per episode of duration T (s), after its first ``settle`` seconds:

    pelvis height ratio   h̄ / h_stand            h_stand: the ready stance's pelvis height (m)
    flight fraction       share of decisions with both feet off the ground (walking: 0; running: > 0)
    double support        share of decisions with both feet down (human walking at 1 m/s: about 0.2)
    strides per second    touchdowns of a foot / T, per foot (human walking at 1 m/s: about 0.8-0.9)
    alternation           share of touchdowns made by the other foot than the last one, later (1: L R L R;
                          both feet at once, a hop, is not)
    phase                 where a right touchdown falls in the left stride around it, (t_R - t_L0) / (t_L1 - t_L0):
                          0.5 for a symmetric gait; its standard deviation says how regular it is
    step asymmetry        |T_LR - T_RL| / ((T_LR + T_RL) / 2): mean left-to-right step time against right-to-left
    |τ| per joint         mean |drive torque| (N m): the PD law kp (q* - q) - kd q̇ at each decision, clipped
                          to the drive's bound (the physics' stable PD adds -kp dt q̇⁺; close at 5 ms)

A foot is *down* when the physics pressed it on the ground during the decision
(``scene.body_contact``). The walk's acceptance checks three of them (``edubiped.pretrained.GAIT``: pelvis
at 90% or more of standing, both feet off less than 5% of the time, 0.7-1.3 strides per second per foot).

>>> import numpy as np
>>> contact = np.array([[1, 0], [1, 0], [0, 1], [0, 1]] * 3, bool)      # L L R R L L R R L L R R
>>> f = episode_figures(np.full(12, 0.9), contact, np.zeros((12, 2)), dt=0.25, standing_height=1.0)
>>> round(f["strides_per_second_left"], 3), f["alternation"], f["flight_fraction"], f["phase_mean"]
(0.667, 1.0, 0.0, 0.5)
"""
import math

import numpy as np

from edubiped.biped.model import FOOT_NAMES

#: The figures of an episode, in the order ``figures()`` reports them.
FIGURES = ("pelvis_height_ratio", "flight_fraction", "double_support", "strides_per_second_left",
           "strides_per_second_right", "alternation", "phase_mean", "phase_std", "step_asymmetry")


def touchdowns(down):
    """Decision indices at which a foot that was up is down, for a (T,) bool array."""
    return np.flatnonzero(down[1:] & ~down[:-1]) + 1


def episode_figures(pelvis_height, feet_down, torque, dt, standing_height):
    """The figures of one episode (module docstring) from its decisions: pelvis height (T,) m, feet
    down (T, 2) bool (left, right), drive torques (T, nu) N m, the decision period dt (s)."""
    steps = len(pelvis_height)
    duration = steps * dt
    left, right = touchdowns(feet_down[:, 0]), touchdowns(feet_down[:, 1])
    events = sorted([(t, 0) for t in left] + [(t, 1) for t in right])
    feet_at = {}  # decision -> the feet that touched down then
    for time, foot in events:
        feet_at.setdefault(time, set()).add(foot)
    groups = [feet_at[time] for time in sorted(feet_at)]
    alternating = [len(b) == 1 and len(a) == 1 and a != b for a, b in zip(groups, groups[1:])]  # together: not
    step_lr = [tb - ta for (ta, a), (tb, b) in zip(events, events[1:]) if a == 0 and b == 1]
    step_rl = [tb - ta for (ta, a), (tb, b) in zip(events, events[1:]) if a == 1 and b == 0]
    phases = []
    for t0, t1 in zip(left, left[1:]):
        phases += [(t - t0) / (t1 - t0) for t in right if t0 < t < t1]
    mean_lr, mean_rl = (np.mean(step_lr) if step_lr else math.nan), (np.mean(step_rl) if step_rl else math.nan)
    return {
        "duration": duration,
        "pelvis_height_ratio": float(np.mean(pelvis_height) / standing_height),
        "flight_fraction": float(np.mean(~feet_down[:, 0] & ~feet_down[:, 1])),
        "double_support": float(np.mean(feet_down[:, 0] & feet_down[:, 1])),
        "strides_per_second_left": len(left) / duration,
        "strides_per_second_right": len(right) / duration,
        "alternation": float(np.mean(alternating)) if alternating else math.nan,
        "phase_mean": float(np.mean(phases)) if phases else math.nan,
        "phase_std": float(np.std(phases)) if phases else math.nan,
        "step_asymmetry": float(abs(mean_lr - mean_rl) / ((mean_lr + mean_rl) / 2.0)),
        "abs_torque": np.mean(np.abs(torque), axis=0),
    }


def drive_torques(env):
    """(N, nu) N m: each actuated joint's PD torque now, kp (q* - q) - kd q̇, clipped to its bound."""
    tree, scene = env.model.tree, env.scene
    dofs = tree.actuated_dof
    q = scene.q[:, tree.q_index[tree.dof_body[dofs]]]
    tau = tree.stiffness[dofs] * (scene.drive_target - q) - tree.damping_drive[dofs] * scene.v[:, dofs]
    bound = tree.max_torque[dofs]
    return np.where(bound > 0.0, np.clip(tau, -bound, bound), tau)


class GaitRecorder:
    """Collect each agent's decisions over its episode, and its figures when it ends (module
    docstring). ``settle``: the first seconds of an episode, left out (the start from the stance)."""

    def __init__(self, env, settle=1.0):
        from edubiped.biped.model import ready_stance

        self.dt = env.control_dt
        self.settle_steps = round(settle / self.dt)
        self.standing_height = float(ready_stance(env.model)[2])
        self.feet = np.array([env.model.body_index(name) for name in FOOT_NAMES])
        self.joint_names = tuple(env.model.actuated_names)
        n = env.num_envs
        self.buffers = [[] for _ in range(n)]
        self.episodes = []

    def record(self, env, info, done):
        """After a step: this decision of every agent; an agent whose episode ended (``done``) gets its
        figures (episodes too short to measure after ``settle`` are left out)."""
        height = info["pelvis_position"][:, 2]
        down = env.scene.body_contact[:, self.feet]
        torque = drive_torques(env)
        for k in range(env.num_envs):  # evaluation only: a Python call per agent is fine here
            self.buffers[k].append((height[k], down[k].copy(), torque[k]))
            if done[k]:
                rows = self.buffers[k][self.settle_steps:]
                self.buffers[k] = []
                if len(rows) >= 2:
                    self.episodes.append(episode_figures(
                        np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                        np.array([r[2] for r in rows]), self.dt, self.standing_height))

    def figures(self):
        """The pooled figures: each a mean over episodes weighted by their duration, and
        ``mean_abs_torque`` {joint: N m}; NaN where no episode could tell."""
        if not self.episodes:
            return {name: math.nan for name in FIGURES}
        weights = np.array([e["duration"] for e in self.episodes])
        out = {}
        for name in FIGURES:
            values = np.array([e[name] for e in self.episodes])
            ok = np.isfinite(values)
            out[name] = float(np.average(values[ok], weights=weights[ok])) if ok.any() else math.nan
        torque = np.average([e["abs_torque"] for e in self.episodes], axis=0, weights=weights)
        out["mean_abs_torque"] = {name: float(t) for name, t in zip(self.joint_names, torque)}
        return out
