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
checks the acceptance figures (the constants below, the one table of them): the walk at 1.0 m/s with
its gait figures (``edubiped.biped.gait``); following the commanded speed at 0.5, 1.0 and 1.5 m/s
and turning at ±0.5 rad/s; pushed while walking; slowing from 1.5 to 0.5 m/s at once (``SLOWING``);
the stand upright and still, and pushed; stand and walk switched every 2-4 s; and a scripted drive
through speeds, turns and stands (``DRIVE``).
``edubiped evaluate --pretrained`` prints them. A skill with no shipped policy is reported as not
shipped, never passed.
"""
import math

import numpy as np

from edubiped.rl.checkpoints import (clock_keys, env_config, gait_period, load_policy, observes_turn,
                                     shipped_policy_path)
from edubiped.rl.evaluation import STAND_BELOW, run_episodes, unassisted_env
from edubiped.config import ConfigError
from edubiped.envs.observations import OBSERVATION_SLICES
from edubiped.render.player import DRIVE_SCHEDULE, CommandSchedule
from edubiped.rl.checkpoints import CheckpointError, find_checkpoint, holds_skills, load_checkpoint, trained_policy
from edubiped.rl.multiskill import load_skill_policies, trained_commands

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
        """The env keys this policy needs beyond the defaults (``env_config``)."""
        return env_config(self)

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
    """Stand and walk as one callable, the paper's switching at run time, driven by the command in
    the observation: each agent's action comes from the stand policy where its observed target speed
    |v̂| is under ``stand_below`` (m/s) and from the walk policy elsewhere, which also reads the
    commanded turn rate where it was trained to turn; so whoever sets the command (a player's stick,
    a heuristic, ``BipedVecEnv.set_target_velocity`` and ``set_turn_rate``) drives the biped.
    ``policies``: {"stand": callable, "walk": callable}."""

    def __init__(self, policies, stand_below=STAND_BELOW):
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
    data = load_checkpoint(path)
    if not holds_skills(data):
        return _Deterministic(trained_policy(data, path))
    policies = load_skill_policies(path)
    if skill not in policies:
        raise CheckpointError(f"{path} holds no {skill!r} policy; it holds {', '.join(policies)}")
    return _Deterministic(policies[skill])


class _Deterministic:
    """A trained policy's mean as a callable, with its ``metadata`` (what env it needs)."""

    def __init__(self, trained):
        self._trained, self.metadata = trained, trained.metadata

    def __call__(self, obs):
        return self._trained.act(obs, deterministic=True)


def load_switching():
    """The shipped stand and walk policies as one ``SwitchingController`` (ValueError in one line if
    either does not ship)."""
    return SwitchingController({skill: load(skill) for skill in ("stand", "walk")})


#: The acceptance, in one place: what each check runs and what it must meet.
WALK_SPEED = 1.0  # m/s
PUSH = {"force": 50.0, "duration": 0.2, "every": 4.0}  # N, s, s: the stand's pushes, random horizontal direction
WALK_PUSH = {"force": 200.0, "duration": 0.2, "every": 4.0}  # 40 N s while walking
SWITCH_EVERY = (2.0, 4.0)  # s: the heuristic's wait between switches, uniform
SWITCHING_SECONDS = 60.0
GAIT = {"pelvis_height_ratio": 0.9, "flight_fraction": 0.05, "strides_per_second": (0.7, 1.3)}
#: Following commands: the speeds (m/s) held for an episode, the mean forward speed along the commanded
#: heading over its second half within ``speed_tolerance``; turn rates (rad/s) held at ``turn_speed``,
#: the mean yaw rate after ``turn_settle`` s within ``turn_tolerance``.
TRACKING = {"speeds": (0.5, 1.0, 1.5), "speed_tolerance": 0.1, "turns": (0.5, -0.5), "turn_speed": 1.0,
            "turn_seconds": 12.0, "turn_settle": 2.0, "turn_tolerance": 0.1}
STAND = {"pelvis_height_ratio": 0.95, "mean_abs_velocity": 0.05}  # upright and still
#: Slowing from the top speed at once: the walk at ``from`` m/s, then at one of ``at`` (s, four moments
#: of a stride at that speed) the command drops to ``to`` m/s, turning at each of ``turns`` rad/s (0 only
#: for a walk that does not turn), ``seconds`` each; ``share`` of these episodes survive. The drive
#: slows so once per stride moment and seed, so its 10 seeds run nearly one trajectory; this asks it of
#: every moment and turn (docs/results.md, "Slowing from the top speed").
SLOWING = {"from": 1.5, "to": 0.5, "at": (5.0, 5.25, 5.5, 5.75), "turns": (-0.5, 0.0, 0.5), "seconds": 12.0,
           "share": 0.9}
#: The scripted drive (``edubiped play``'s recording of a walk that turns: walk, turn left, speed up,
#: slow down turning right, stand, walk, ...) for DRIVE_SECONDS.
DRIVE = DRIVE_SCHEDULE
DRIVE_SECONDS = 60.0


def turns(policy):
    """Whether ``policy`` was trained to turn: its env had a commanded turn rate (``env.turn_rate``),
    so its observation carries one (a bare callable: no)."""
    return trained_commands(policy, "walk").get("turn_rate") is not None


def _episodes(skill, policy, seeds, seconds, first_seed=0, gait=False, push=None, switch_every=None,
              clock_period=0.0, config=None, skills=None, commands=None, on_step=None):
    """``seeds`` deterministic episodes of at most ``seconds``, unassisted, by
    ``edubiped.rl.evaluation.run_episodes``: ``skill`` first (with ``skills``, or switching with the
    other of stand and walk under ``switch_every``), in an env with the gait clock ``clock_period``
    (the policy's) and the env keys ``config``; ``commands`` and ``on_step`` as run_episodes takes
    them (``on_step`` also gets the env)."""
    if skills is None:
        skills = (skill,) if switch_every is None else (skill,) + tuple(s for s in ("walk", "stand") if s != skill)
    env = unassisted_env(skill, seeds, seconds, config=dict(config or {}, gait_period=clock_period), skills=skills)
    try:
        step = None if on_step is None else (lambda info, done: on_step(env, info, done))
        records, _, figures = run_episodes(env, policy, first_seed, gait=gait, push=push, switch_every=switch_every,
                                           walk_speed=WALK_SPEED, commands=commands, on_step=step)
        return records, figures
    finally:
        env.close()


class _Tracker:
    """Per agent, the mean over decisions from ``after`` s on of its forward speed along the commanded
    heading (m/s) and of its yaw rate (rad/s, averaged over TURN_AVERAGE_SECONDS), the agents
    counted until their episode ends; with ``trace``, agent 0's commands, speeds, yaw rate and feet
    at every decision (``edubiped.rl.plots.plot_commands``)."""

    def __init__(self, n, after, trace=False):
        self.after, self.alive = after, np.ones(n, bool)
        self.speed, self.yaw, self.count = np.zeros(n), np.zeros(n), np.zeros(n)
        self.trace = {name: [] for name in ("time", "target_velocity", "forward_speed", "turn_rate", "yaw_rate",
                                            "left_down", "right_down")} if trace else None

    def __call__(self, env, info, done):
        heading = info["commanded_heading"]
        forward = info["pelvis_velocity"][:, 0] * np.cos(heading) + info["pelvis_velocity"][:, 1] * np.sin(heading)
        time = info["time"]
        counted = self.alive & (time >= self.after - 1e-9)
        self.speed[counted] += forward[counted]
        self.yaw[counted] += info["yaw_rate"][counted]
        self.count[counted] += 1
        if self.trace is not None and self.alive[0]:
            feet = env.feet_contact[0]
            for name, value in (("time", time[0]), ("target_velocity", info["target_velocity"][0]),
                                ("forward_speed", forward[0]), ("turn_rate", info["turn_rate"][0]),
                                ("yaw_rate", info["yaw_rate"][0]), ("left_down", feet[0]), ("right_down", feet[1])):
                self.trace[name].append(float(value))
        self.alive &= ~done

    def means(self):
        count = np.maximum(self.count, 1)
        return self.speed / count, self.yaw / count


def _summary(episodes, seeds, seconds):
    return {"shipped": True, "episodes": seeds, "seconds": seconds, "survived": int(np.sum(~episodes["fell"])),
            "mean_forward_speed": float(np.mean(episodes["forward_speed"])),
            "max_drift": float(np.max(episodes["drift"])),
            "mean_abs_velocity": float(np.mean(episodes["mean_abs_velocity"]))}


#: The rows of ``acceptance``'s report, in order.
CHECKS = ("walk", "follow_speed_0.5", "follow_speed_1.0", "follow_speed_1.5", "turn_left", "turn_right",
          "walk_pushed", "slow_down", "stand", "stand_pushed", "switching", "drive")


def _survive_all(row):
    return {f"survive {row['episodes']} of {row['episodes']}": row["survived"] == row["episodes"]}


def acceptance(seeds=10, seconds=20.0, first_seed=0, policies=None, switching_seconds=None, drive_seconds=None,
               trace=None):
    """The acceptance figures (module docstring) of the shipped policies, or of ``policies``
    {skill: callable} instead: {check: {figure: value, ..., "checks": {name: bool}, "passed": bool}}
    for each of ``CHECKS`` ("shipped": False where a policy is missing, "not_run" with the reason where
    a check cannot run, e.g. turning for a walk that never observed a turn rate). ``seconds``: the
    walk's, the stand's and the speed-following episodes; ``switching_seconds`` and ``drive_seconds``
    default to SWITCHING_SECONDS and DRIVE_SECONDS (60 s). ``trace``: a dict that gets agent 0's
    series of the drive (``_Tracker``), for ``edubiped.rl.plots.plot_commands``."""
    if policies is None:
        policies = {skill: load(skill) for skill in available()}
    report = {}
    walk = policies.get("walk")
    clock = gait_period(walk) if walk is not None else 0.0
    turning = walk is not None and turns(walk)
    # an env for policies that observe a turn rate has one (0 unless a check turns)
    command_keys = {"turn_rate": 0.0} if any(observes_turn(p) for p in policies.values()) else {}
    command_keys.update(clock_keys(walk if walk is not None else policies.get("stand")))  # its clock run as it was
    if walk is not None:
        episodes, gait = _episodes("walk", walk, seeds, seconds, first_seed, gait=True, clock_period=clock,
                                   config=command_keys)
        row = _summary(episodes, seeds, seconds)
        row["gait"] = gait
        low, high = GAIT["strides_per_second"]
        cadence = [gait["strides_per_second_left"], gait["strides_per_second_right"]]
        row["checks"] = {
            f"survive {math.ceil(0.9 * seeds)} of {seeds}": row["survived"] >= math.ceil(0.9 * seeds),
            f"speed within ±20% of {WALK_SPEED} m/s": abs(row["mean_forward_speed"] - WALK_SPEED) <= 0.2 * WALK_SPEED,
            "drift under 1 m": row["max_drift"] < 1.0,
            **_gait_checks(gait),
            f"{low}-{high} strides per second per foot": all(low <= c <= high for c in cadence)}
        report["walk"] = row
        tolerance = TRACKING["speed_tolerance"]
        for speed in TRACKING["speeds"]:
            tracker = _Tracker(seeds, after=seconds / 2)
            episodes, gait = _episodes("walk", walk, seeds, seconds, first_seed, gait=True, clock_period=clock,
                                       config=dict(command_keys, target_velocity=speed), on_step=tracker)
            row = _summary(episodes, seeds, seconds)
            row.update(target_velocity=speed, gait=gait,
                       mean_speed_second_half=float(np.mean(tracker.means()[0])))
            row["checks"] = {**_survive_all(row), **_gait_checks(gait),
                             f"mean speed over the second half within {tolerance:g} m/s of {speed:g}":
                                 abs(row["mean_speed_second_half"] - speed) <= tolerance}
            report[f"follow_speed_{speed:.1f}"] = row
        for name, rate in zip(("turn_left", "turn_right"), TRACKING["turns"]):
            if not turning:
                report[name] = {"shipped": True, "passed": False,
                                "not_run": "the walk was trained without a turn rate (env.turn_rate)"}
                continue
            span, settle = TRACKING["turn_seconds"], TRACKING["turn_settle"]
            tracker = _Tracker(seeds, after=settle)
            episodes, _ = _episodes("walk", walk, seeds, span, first_seed, clock_period=clock, on_step=tracker,
                                    config=dict(command_keys, turn_rate=rate, target_velocity=TRACKING["turn_speed"]))
            row = _summary(episodes, seeds, span)
            row.update(turn_rate=rate, mean_yaw_rate=float(np.mean(tracker.means()[1])),
                       mean_speed_second_half=float(np.mean(tracker.means()[0])))
            row["checks"] = {**_survive_all(row),
                             f"mean yaw rate after {settle:g} s within {TRACKING['turn_tolerance']:g} rad/s of {rate:g}":
                                 abs(row["mean_yaw_rate"] - rate) <= TRACKING["turn_tolerance"]}
            report[name] = row
        episodes, _ = _episodes("walk", walk, seeds, seconds, first_seed, push=WALK_PUSH, clock_period=clock,
                                config=command_keys)
        row = _summary(episodes, seeds, seconds)
        row["push"] = dict(WALK_PUSH)
        need = math.ceil(0.8 * seeds)
        row["checks"] = {f"survive {need} of {seeds} under {WALK_PUSH['force']:g} N pushes for "
                         f"{WALK_PUSH['duration']:g} s every {WALK_PUSH['every']:g} s": row["survived"] >= need}
        report["walk_pushed"] = row
        report["slow_down"] = _slow_down(walk, seeds, first_seed, clock, command_keys, turning)
    if "stand" in policies:
        for name, push in (("stand", None), ("stand_pushed", PUSH)):
            episodes, gait = _episodes("stand", policies["stand"], seeds, seconds, first_seed, push=push, gait=True,
                                       clock_period=gait_period(policies["stand"]), config=command_keys)
            row = _summary(episodes, seeds, seconds)
            row["pelvis_height_ratio"] = gait["pelvis_height_ratio"]
            if push is None:
                row["checks"] = {**_survive_all(row),
                                 f"pelvis at {STAND['pelvis_height_ratio']:.0%} of standing or more":
                                     gait["pelvis_height_ratio"] >= STAND["pelvis_height_ratio"],
                                 f"mean |velocity| under {STAND['mean_abs_velocity']:g} m/s":
                                     row["mean_abs_velocity"] < STAND["mean_abs_velocity"]}
            else:
                row["push"] = dict(push)
                row["checks"] = {f"survive {seeds} of {seeds} under {push['force']:g} N pushes for "
                                 f"{push['duration']:g} s every {push['every']:g} s": row["survived"] == seeds}
            report[name] = row
    # One env for both: the clock of the one that has one (a policy without a clock reads the
    # observation without it, ``observations.fit_observation``); two different clocks cannot share it.
    clocks = {skill: gait_period(policies[skill]) for skill in ("stand", "walk") if skill in policies}
    if len(clocks) == 2 and min(clocks.values()) > 0.0 and clocks["stand"] != clocks["walk"]:
        for name in ("switching", "drive"):
            report[name] = {"shipped": True, "passed": False, "not_run": (
                f"stand and walk observe different gait clocks (env.gait_period {clocks['stand']:g} and "
                f"{clocks['walk']:g} s); switching needs one clock")}
    elif len(clocks) == 2:
        controller = SwitchingController({"stand": policies["stand"], "walk": walk})
        span = SWITCHING_SECONDS if switching_seconds is None else switching_seconds
        episodes, _ = _episodes("walk", controller, seeds, span, first_seed, switch_every=SWITCH_EVERY,
                                clock_period=max(clocks.values()), config=command_keys)
        row = _summary(episodes, seeds, span)
        row["switches"] = int(np.sum(episodes["switches"]))
        row["checks"] = {f"survive {seeds} of {seeds}, a switch every {SWITCH_EVERY[0]:g}-{SWITCH_EVERY[1]:g} s":
                         row["survived"] == seeds}
        report["switching"] = row
        span = DRIVE_SECONDS if drive_seconds is None else drive_seconds
        schedule = CommandSchedule.parse(DRIVE)
        tracker = _Tracker(seeds, after=0.0, trace=trace is not None)
        episodes, _ = _episodes("walk", controller, seeds, span, first_seed, clock_period=max(clocks.values()),
                                config=command_keys, skills=("walk", "stand"), on_step=tracker,
                                commands=schedule.at)
        row = _summary(episodes, seeds, span)
        row.update(commands=DRIVE, switches=int(np.sum(episodes["switches"])))
        row["checks"] = {f"survive {seeds} of {seeds} the scripted drive": row["survived"] == seeds}
        report["drive"] = row
        if trace is not None:
            trace.update(tracker.trace)
    for name in CHECKS:
        if name in report and "not_run" not in report[name]:
            report[name]["passed"] = all(report[name]["checks"].values())
        elif name not in report:
            report[name] = {"shipped": False, "passed": False}
    return {name: report[name] for name in CHECKS}


def _slow_down(walk, seeds, first_seed, clock, command_keys, turning):
    """The ``SLOWING`` check: ``seeds`` episodes for each moment and turn rate, pooled."""
    pooled, schedules = [], []
    for at in SLOWING["at"]:
        for rate in (SLOWING["turns"] if turning else (0.0,)):
            schedules.append(f"0:{SLOWING['from']:g},{at:g}:{SLOWING['to']:g}:{rate:g}")
            episodes, _ = _episodes("walk", walk, seeds, SLOWING["seconds"], first_seed, clock_period=clock,
                                    config=command_keys, commands=CommandSchedule.parse(schedules[-1]).at)
            pooled.append(episodes)
    episodes = {key: np.concatenate([each[key] for each in pooled]) for key in ("fell", "forward_speed", "drift",
                                                                                "mean_abs_velocity")}
    row = _summary(episodes, len(episodes["fell"]), SLOWING["seconds"])
    row.update(commands=schedules, survived_per_schedule=[int(np.sum(~each["fell"])) for each in pooled])
    need = math.ceil(SLOWING["share"] * row["episodes"])
    row["checks"] = {f"survive {need} of {row['episodes']} slowing from {SLOWING['from']:g} to {SLOWING['to']:g} "
                     f"m/s at once": row["survived"] >= need}
    return row


def _gait_checks(gait):
    return {f"pelvis at {GAIT['pelvis_height_ratio']:.0%} of standing or more":
            gait["pelvis_height_ratio"] >= GAIT["pelvis_height_ratio"],
            f"both feet up under {GAIT['flight_fraction']:.0%} of the time": gait["flight_fraction"] < GAIT["flight_fraction"]}
