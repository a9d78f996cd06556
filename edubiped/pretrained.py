"""The policies shipped with the package, as plain callables, and the acceptance figures they must meet.

``load(skill)`` gives the shipped policy of a skill (``edubiped/policies/<skill>.pt``: actor weights
and observation normaliser) as a callable from an observation of the Gymnasium env, (obs_dim,) or
(N, obs_dim), to an action in [-1, 1]: NumPy in, NumPy out, deterministic (the policy's mean)::

    import gymnasium, edubiped
    from edubiped import pretrained
    walk = pretrained.load("walk")
    env = gymnasium.make("EduBiped-Walk-v0", config=walk.env_config)   # the env it was trained in
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(walk(obs))

``acceptance(...)`` runs the shipped policies unassisted, deterministic, one episode per seed, and
checks the acceptance figures (walk at 1.0 m/s for 20 s: at least 9 of 10 without a fall, mean forward
speed within ±20%, sideways drift under 1 m; stand for 20 s: 10 of 10, mean |velocity| under
0.1 m/s), with the gait figures of the walk (``edubiped.biped.gait``). ``edubiped evaluate
--pretrained`` prints them. A skill with no shipped policy is reported as not shipped, never passed.
"""
import math

import numpy as np

from edubiped.rl.checkpoints import load_policy, shipped_policy_path
from edubiped.rl.evaluation import run_episodes, unassisted_env
from edubiped.config import ConfigError
from edubiped.envs.observations import OBSERVATION_SLICES
from edubiped.rl.checkpoints import CheckpointError, find_checkpoint
from edubiped.rl.multiskill import load_checkpoint as load_multiskill, load_skill_policies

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

    @property
    def env_config(self):
        """The env keys this policy needs beyond the defaults: {"gait_period": P} (its gait clock, s;
        0 = none, the observation without the clock)."""
        return {"gait_period": gait_period(self)}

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


class SwitchingController:
    """Stand and walk as one callable, the paper's switching at run time: each agent's action comes
    from the stand policy where its observed target speed |v̂| is under ``stand_below`` (m/s) and
    from the walk policy elsewhere, so whoever sets the target (a player's speed axis, a heuristic)
    switches the skill. ``policies``: {"stand": callable, "walk": callable}."""

    def __init__(self, policies, stand_below=0.05):
        self.policies, self.stand_below = dict(policies), stand_below
        self._target = OBSERVATION_SLICES["target_velocity"].start

    def __call__(self, obs):
        obs = np.asarray(obs, np.float32)
        batch = obs.reshape(-1, obs.shape[-1])
        standing = np.abs(batch[:, self._target]) < self.stand_below
        actions = None
        for skill, rows in (("stand", standing), ("walk", ~standing)):
            if rows.any():
                chosen = np.asarray(self.policies[skill](batch[rows]), np.float32)
                if actions is None:
                    actions = np.empty((batch.shape[0], chosen.shape[-1]), np.float32)
                actions[rows] = chosen
        return actions.reshape(obs.shape[:-1] + actions.shape[-1:])


def load_candidate(skill, source, checkpoint="latest", results_dir="results"):
    """A trained run's policy for ``skill`` as a deterministic callable, to check against the
    acceptance before it ships: ``source`` a single-skill run or ``.pt``, or a multi-skill run
    holding ``skill``; ConfigError or CheckpointError in one line otherwise."""
    if skill not in SKILLS or not source:
        raise ConfigError(f"--policy {skill}={source}: expected SKILL=RUN with SKILL one of {', '.join(SKILLS)}")
    path = find_checkpoint(source, checkpoint, results_dir)
    try:
        load_multiskill(path)
    except CheckpointError:
        trained = load_policy(path)
    else:
        policies = load_skill_policies(path)
        if skill not in policies:
            raise CheckpointError(f"{path} holds no {skill!r} policy; it holds {', '.join(policies)}")
        trained = policies[skill]
    return _Deterministic(trained)


class _Deterministic:
    """A trained policy's mean as a callable, with its ``metadata`` (what env it needs)."""

    def __init__(self, trained):
        self._trained, self.metadata = trained, trained.metadata

    def __call__(self, obs):
        return self._trained.act(obs, deterministic=True)


def gait_period(policy):
    """The gait clock (env.gait_period, s; 0 = none) that ``policy`` was trained with, read from its
    ``metadata`` (a bare callable has none): the env it runs in must observe the same clock."""
    config = (getattr(policy, "metadata", None) or {}).get("config") or {}
    return float((config.get("env") or {}).get("gait_period", 0.0))


def load_switching():
    """The shipped stand and walk policies as one ``SwitchingController`` (ValueError in one line if
    either does not ship)."""
    return SwitchingController({skill: load(skill) for skill in ("stand", "walk")})


#: The acceptance, in one place: what each check runs and what it must meet.
WALK_SPEED = 1.0  # m/s
PUSH = {"force": 50.0, "duration": 0.2, "every": 4.0}  # N, s, s: the stand's pushes, random horizontal direction
SWITCH_EVERY = (2.0, 4.0)  # s: the heuristic's wait between switches, uniform
SWITCHING_SECONDS = 60.0
GAIT = {"pelvis_height_ratio": 0.9, "flight_fraction": 0.05, "strides_per_second": (0.7, 1.3)}


def _episodes(skill, policy, seeds, seconds, first_seed=0, gait=False, push=None, switch_every=None,
              clock_period=0.0):
    """``seeds`` deterministic episodes of at most ``seconds``, unassisted, by
    ``edubiped.rl.evaluation.run_episodes``: ``skill`` first, switching with the other of stand and
    walk under ``switch_every``, in an env with the gait clock ``clock_period`` (the policy's)."""
    skills = (skill,) if switch_every is None else (skill,) + tuple(s for s in ("walk", "stand") if s != skill)
    env = unassisted_env(skill, seeds, seconds, config={"gait_period": clock_period}, skills=skills)
    try:
        records, _, figures = run_episodes(env, policy, first_seed, gait=gait, push=push, switch_every=switch_every,
                                           walk_speed=WALK_SPEED)
        return records, figures
    finally:
        env.close()


def _summary(episodes, seeds, seconds):
    return {"shipped": True, "episodes": seeds, "seconds": seconds, "survived": int(np.sum(~episodes["fell"])),
            "mean_forward_speed": float(np.mean(episodes["forward_speed"])),
            "max_drift": float(np.max(episodes["drift"])),
            "mean_abs_velocity": float(np.mean(episodes["mean_abs_velocity"]))}


def acceptance(seeds=10, seconds=20.0, first_seed=0, policies=None, switching_seconds=None):
    """The acceptance figures (module docstring) of the shipped policies, or of ``policies``
    {skill: callable} instead: {check: {figure: value, ..., "checks": {name: bool}, "passed": bool}}
    for "walk", "stand", "stand_pushed" and "switching" ("shipped": False where a policy is missing).
    ``switching_seconds`` defaults to SWITCHING_SECONDS (60 s)."""
    if policies is None:
        policies = {skill: load(skill) for skill in available()}
    report = {}
    if "walk" in policies:
        episodes, gait = _episodes("walk", policies["walk"], seeds, seconds, first_seed, gait=True,
                                   clock_period=gait_period(policies["walk"]))
        row = _summary(episodes, seeds, seconds)
        row["gait"] = gait
        low, high = GAIT["strides_per_second"]
        cadence = [gait["strides_per_second_left"], gait["strides_per_second_right"]]
        row["checks"] = {
            f"survive {math.ceil(0.9 * seeds)} of {seeds}": row["survived"] >= math.ceil(0.9 * seeds),
            f"speed within ±20% of {WALK_SPEED} m/s": abs(row["mean_forward_speed"] - WALK_SPEED) <= 0.2 * WALK_SPEED,
            "drift under 1 m": row["max_drift"] < 1.0,
            f"pelvis at {GAIT['pelvis_height_ratio']:.0%} of standing or more":
                gait["pelvis_height_ratio"] >= GAIT["pelvis_height_ratio"],
            f"both feet up under {GAIT['flight_fraction']:.0%} of the time": gait["flight_fraction"] < GAIT["flight_fraction"],
            f"{low}-{high} strides per second per foot": all(low <= c <= high for c in cadence)}
        report["walk"] = row
    if "stand" in policies:
        for name, push in (("stand", None), ("stand_pushed", PUSH)):
            episodes, _ = _episodes("stand", policies["stand"], seeds, seconds, first_seed, push=push,
                                     clock_period=gait_period(policies["stand"]))
            row = _summary(episodes, seeds, seconds)
            if push is None:
                row["checks"] = {f"survive {seeds} of {seeds}": row["survived"] == seeds,
                                 "mean |velocity| under 0.1 m/s": row["mean_abs_velocity"] < 0.1}
            else:
                row["push"] = dict(push)
                need = math.ceil(0.8 * seeds)
                row["checks"] = {f"survive {need} of {seeds} under {push['force']:g} N pushes for {push['duration']:g} s "
                                 f"every {push['every']:g} s": row["survived"] >= need}
            report[name] = row
    # One env for both: the clock of the one that has one (a policy without a clock reads the
    # observation without it, ``observations.fit_observation``); two different clocks cannot share it.
    clocks = {skill: gait_period(policies[skill]) for skill in ("stand", "walk") if skill in policies}
    if len(clocks) == 2 and min(clocks.values()) > 0.0 and clocks["stand"] != clocks["walk"]:
        report["switching"] = {"shipped": True, "passed": False, "not_run": (
            f"stand and walk observe different gait clocks (env.gait_period {clocks['stand']:g} and "
            f"{clocks['walk']:g} s); switching needs one clock")}
    elif len(clocks) == 2:
        span = SWITCHING_SECONDS if switching_seconds is None else switching_seconds
        controller = SwitchingController({"stand": policies["stand"], "walk": policies["walk"]})
        episodes, _ = _episodes("walk", controller, seeds, span, first_seed, switch_every=SWITCH_EVERY,
                                 clock_period=max(clocks.values()))
        row = _summary(episodes, seeds, span)
        row["switches"] = int(np.sum(episodes["switches"]))
        need = math.ceil(0.9 * seeds)
        row["checks"] = {f"survive {need} of {seeds}, a switch every {SWITCH_EVERY[0]:g}-{SWITCH_EVERY[1]:g} s":
                         row["survived"] >= need}
        report["switching"] = row
    for name in ("walk", "stand", "stand_pushed", "switching"):
        if name in report and "not_run" not in report[name]:
            report[name]["passed"] = all(report[name]["checks"].values())
        elif name in report:
            pass  # already failed, with its reason
        else:
            report[name] = {"shipped": False, "passed": False}
    return report
