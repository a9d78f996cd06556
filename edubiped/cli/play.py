"""`edubiped play`: watch or record a policy (``edubiped bench render`` is in ``edubiped.cli.bench``).

pyvista is the optional ``render`` extra: it is imported only when a command runs, and a missing
pyvista or a machine without off-screen OpenGL is reported in one line, never as a traceback.
"""
import click

MULTISKILL_SHIPPED = ("stand", "walk")  # the shipped multi-skill biped: both policies, in the skill keys' order

PLAY_HELP = """Watch a policy walk, live or recorded to a video.

RUN is a run folder, run id or checkpoint .pt. Without RUN: the shipped multi-skill biped where
edubiped/policies/stand.pt and walk.pt both ship (it walks; the speed keys stop and start it),
else the policy shipped for the skill (edubiped/policies/<skill>.pt), else the zero action (the ready
stance), so a fresh install can try: edubiped play --headless --record demo.mp4

A multi-skill RUN (edubiped train multiskill) plays each skill's policy, switched live: the speed
axis picks the skill (near 0 stand, above it walk), and the skill keys pick one. Headless, the
multi-skill biped follows --speeds, by default {schedule} (walk, stand, walk again; {seconds:g} s).

\b
Keys in the live viewer:
{keys}
"""


def _play_help():
    from edubiped.render.player import key_table_text  # no pyvista import: safe for --help

    from edubiped.render.player import DEFAULT_SCHEDULE_SECONDS, DEFAULT_SPEED_SCHEDULE

    return PLAY_HELP.format(keys=key_table_text(), schedule=DEFAULT_SPEED_SCHEDULE, seconds=DEFAULT_SCHEDULE_SECONDS)


class ZeroPolicy:
    """Always the zero action: every joint at the middle of its target range."""

    def __init__(self, action_space):
        self.action_shape = action_space.shape
        self.metadata = {}

    def act(self, obs, deterministic=True):
        import numpy as np

        return np.zeros(self.action_shape, dtype=np.float32)


def _load_policy(run):
    from edubiped.rl.checkpoints import load_policy

    return load_policy(run)


def _env_factory(skill, policy_metadata, assist=False):
    """make_env(render_mode) for BipedEnv, with the [env] table the policy was trained with; with
    ``assist``, the Balance Assistant at its first lesson (full help), its forces drawn as arrows."""
    from curriculum import Curriculum
    from edubiped.envs import BipedEnv

    config = policy_metadata.get("config") or {}
    env_table = dict(config.get("env", {}))
    env_table.pop("skill", None)
    env_table.pop("num_agents", None)  # play drives one agent
    curriculum = Curriculum(dict(config.get("curriculum", {}), enabled=True)) if assist else None

    extra = {"curriculum": curriculum} if assist else {}

    def make_env(render_mode):
        return BipedEnv(skill=skill, config=env_table or None, render_mode=render_mode, **extra)

    return make_env


def _shipped_multiskill():
    """{skill: TrainedPolicy} of the shipped stand and walk policies, or None unless both ship."""
    from edubiped.rl.checkpoints import shipped_policy_path

    paths = {skill: shipped_policy_path(skill) for skill in MULTISKILL_SHIPPED}
    if any(path is None for path in paths.values()):
        return None
    return {skill: _load_policy(str(path)) for skill, path in paths.items()}


def _load_multiskill(run):
    """{skill: TrainedPolicy} of a multi-skill run (``edubiped.rl.multiskill``), or None when RUN is
    a single-skill run or checkpoint; CheckpointError in one line when there is nothing at RUN."""
    from edubiped.rl import multiskill
    from edubiped.rl.checkpoints import CheckpointError, find_checkpoint

    path = find_checkpoint(run)
    try:
        multiskill.load_checkpoint(path)
    except CheckpointError:
        return None  # not a multi-skill checkpoint: load_policy says what it is
    return multiskill.load_skill_policies(path)


def _episode_steps_for(env_table, seconds):
    """At least the decisions of ``seconds`` (so a recording is not cut by the episode's end)."""
    import math

    from edubiped.envs.config import resolve_config

    resolved = resolve_config("walk", {k: v for k, v in env_table.items() if k in ("physics_dt", "decision_period",
                                                                                    "episode_steps")})
    needed = math.ceil(seconds / (resolved["physics_dt"] * resolved["decision_period"])) + 1
    return max(int(resolved["episode_steps"]), needed)


def _multiskill_env_factory(policies, start_skill, assist=False, seconds=None):
    """make_env(render_mode) for the biped with every skill of ``policies`` driven by the player's
    speed axis (``edubiped.envs.player_env.PlayerSkillEnv``): a multi-skill run's env (its skills,
    [env] table, curricula with ``assist`` and timed switches), or for the shipped policies the
    walk policy's [env] table with skills stand and walk."""
    from edubiped.envs.player_env import PlayerSkillEnv
    from edubiped.rl import multiskill

    # the env of the policy with a gait clock, if one has: one without reads the observation
    # without the clock (edubiped.envs.observations.fit_observation)
    configs = [policy.metadata.get("config") or {} for policy in policies.values()]
    config = max(configs, key=lambda each: float((each.get("env") or {}).get("gait_period", 0.0)))
    if multiskill.is_multiskill(config):
        table = config["multiskill"]
        episode_steps = _episode_steps_for(config["env"], seconds) if seconds else None

        def make_env(render_mode):
            vec = multiskill.make_multiskill_env(config, num_agents=1, assisted=assist, episode_steps=episode_steps)
            env = PlayerSkillEnv(vec, table["switch_at"], table["switch_timeout"])
            if start_skill in env.skills:  # the run's schedule starts in its first skill; the player in this one
                env.set_skill(start_skill)
            return env

        return make_env

    from curriculum import Curriculum
    from edubiped.config import load_config
    from edubiped.envs import BipedVecEnv
    from edubiped.envs.skills import PER_SKILL_ENV_KEYS, SKILL_TABLE

    shared = ("skill", "num_agents") + PER_SKILL_ENV_KEYS  # each skill keeps its own reward and target
    env_table = {key: value for key, value in config.get("env", {}).items() if key not in shared}
    if seconds:
        env_table["episode_steps"] = _episode_steps_for(env_table, seconds)
    skills = tuple(policies)

    def make_env(render_mode):
        curricula = None
        if assist:  # each skill's Balance Assistant at its first lesson, as make_multiskill_env builds them
            curricula = {name: Curriculum(dict(load_config(SKILL_TABLE[name].curriculum)["curriculum"], enabled=True))
                         for name in skills}
        return PlayerSkillEnv(BipedVecEnv(1, skill=start_skill, skills=skills, config=env_table,
                                          autoreset=False, curriculum=curricula))

    return make_env


def _parse_speeds(text):
    from edubiped.render.player import SpeedSchedule

    try:
        return SpeedSchedule.parse(text)
    except ValueError as error:
        raise click.BadParameter(f"{text!r}: {error}", param_hint="--speeds") from None


def register(main, bench):
    """Add ``play`` to the top-level group ``main``."""

    @main.command("play", help=_play_help(), context_settings={"max_content_width": 100})
    @click.argument("run", required=False)
    @click.option("--skill", default=None, help="Skill to play (default: the checkpoint's, else walk).")
    @click.option("--speed", type=float, default=None, help="Initial target speed in m/s (Up/Down change it).")
    @click.option("--episodes", type=int, default=1, show_default=True, help="Episodes to record.")
    @click.option("--deterministic/--stochastic", default=True, show_default=True,
                  help="Mean action, or sample from the policy's distribution.")
    @click.option("--record", type=click.Path(dir_okay=False), default=None,
                  help="Write a video (.mp4 or .gif) instead of opening a window.")
    @click.option("--headless", is_flag=True, help="No window (needs --record); recording is always off screen.")
    @click.option("--seconds", type=float, default=None,
                  help="Simulated seconds per episode (default: 10 when recording, else until it ends).")
    @click.option("--size", default="640x480", show_default=True, help="Frame size WxH (multiples of 16 for MP4).")
    @click.option("--assist", is_flag=True,
                  help="Play with the Balance Assistant at full help (its forces: the 'a' arrows); default: alone.")
    @click.option("--speeds", default=None, metavar="T:V,...",
                  help="Scripted target speeds, TIME:SPEED pairs in s and m/s from time 0, e.g. 0:1.0,5:0,9:1.0 "
                       "(0 = stand). Default when recording the multi-skill biped: walk, stand, walk again.")
    def play_command(run, skill, speed, episodes, deterministic, record, headless, seconds, size, assist, speeds):
        from edubiped.render.headless import RenderUnavailable
        from edubiped.render.player import DEFAULT_SCHEDULE_SECONDS, DEFAULT_SPEED_SCHEDULE
        from edubiped.render.recorder import check_video_path

        if headless and record is None:
            raise click.UsageError("--headless has nothing to show: add --record out.mp4 (or out.gif)")
        if record is not None:
            try:
                check_video_path(record)
            except ValueError as error:
                raise click.BadParameter(str(error), param_hint="--record") from None
        try:
            width, height = (int(v) for v in size.lower().split("x"))
        except ValueError:
            raise click.BadParameter(f"'{size}' is not WxH, e.g. 640x480", param_hint="--size") from None
        schedule = _parse_speeds(speeds) if speeds is not None else None
        if schedule is not None and speed is not None:
            raise click.UsageError("--speed and --speeds both set the target speed: give one of them")

        from edubiped.config import ConfigError
        from edubiped.rl.checkpoints import CheckpointError

        try:
            if run is None:
                policies = _shipped_multiskill() if skill is None else None  # --skill: that skill's alone
                if policies is not None:
                    click.echo("playing the shipped multi-skill biped (stand.pt and walk.pt): "
                               "Up/Down start and stop it")
            else:
                policies = _load_multiskill(run)
        except CheckpointError as error:
            raise click.ClickException(str(error)) from None

        if policies is not None:
            skill = skill or ("walk" if "walk" in policies else next(iter(policies)))
            if skill not in policies:
                raise click.BadParameter(f"{skill!r} is not a skill of {run}; its skills: {', '.join(policies)}",
                                         param_hint="--skill")
            if record is not None and schedule is None and speed is None:
                schedule = _parse_speeds(DEFAULT_SPEED_SCHEDULE)
                seconds = DEFAULT_SCHEDULE_SECONDS if seconds is None else seconds
            if record is not None and seconds is None:
                seconds = 10.0
            policy = policies[skill]
            make_env = _multiskill_env_factory(policies, skill, assist, seconds)
        else:
            if record is not None and seconds is None:
                seconds = 10.0
            if run is None:
                from edubiped.rl.checkpoints import shipped_policy_path

                shipped = shipped_policy_path(skill or "walk")
                if shipped is not None:
                    run = str(shipped)
                    click.echo(f"playing the shipped {skill or 'walk'} policy ({shipped.name})")
            try:
                policy = _load_policy(run) if run else None
            except CheckpointError as error:
                raise click.ClickException(str(error)) from None
            metadata = getattr(policy, "metadata", {}) if policy is not None else {}
            skill = skill or metadata.get("skill") or "walk"
            make_env = _env_factory(skill, metadata, assist)
        try:
            probe_env = make_env(None)
        except (ConfigError, ValueError) as error:
            raise click.ClickException(str(error)) from None
        if policy is None:
            policy = ZeroPolicy(probe_env.action_space)
        import numpy as np

        from edubiped.envs.observations import fit_observation

        for name, each in (policies or {skill: policy}).items():
            metadata = getattr(each, "metadata", {})
            try:
                if "obs_dim" in metadata:
                    fit_observation(np.zeros(probe_env.observation_space.shape, np.float32), metadata["obs_dim"])
            except ValueError:
                raise click.ClickException(
                    f"{run or 'the shipped ' + name + ' policy'} expects observations of size {metadata['obs_dim']}, "
                    f"but the {name} env gives {probe_env.observation_space.shape[0]}: it was trained on another "
                    f"version of the env") from None
        if hasattr(probe_env, "close"):
            probe_env.close()

        from edubiped.render.player import play

        def report(episode, summary):
            switches = "".join(f", {name} at {time:.1f} s" for time, name in summary["skills"][1:])
            click.echo(f"episode {episode + 1}: {summary['seconds']:.1f} s, {summary['steps']} steps, "
                       f"return {summary['return']:.1f}{switches}")

        try:
            play(make_env, policy, episodes=episodes, seconds=seconds, record=record,
                 deterministic=deterministic, skill=skill, speed=speed, window_size=(width, height),
                 on_episode_end=report, policies_by_skill=policies, speed_schedule=schedule)
        except RenderUnavailable as error:
            raise click.ClickException(str(error)) from None
        if record is not None:
            click.echo(f"wrote {record}")
