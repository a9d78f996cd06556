"""`edubiped play`: watch or record a policy (``edubiped bench render`` is in ``edubiped.cli.bench``).

pyvista is the optional ``render`` extra: it is imported only when a command runs, and a missing
pyvista or a machine without off-screen OpenGL is reported in one line, never as a traceback.
"""
import click

PLAY_HELP = """Watch a policy walk, live or recorded to a video.

RUN is a run folder, run id or checkpoint .pt. Without RUN: the shipped multi-skill biped where
edubiped/policies/stand.pt and walk.pt both ship (it walks; the speed keys stop and start it),
else the policy shipped for the skill (edubiped/policies/<skill>.pt), else the zero action (the ready
stance), so a fresh install can try: edubiped play --headless --record demo.mp4

A multi-skill RUN (edubiped train multiskill) plays each skill's policy, switched live: the speed
axis picks the skill (near 0 stand, above it walk), and the skill keys pick one; a walk that turns
(env.turn_rate, joystick.toml) turns with Left/Right. Headless, the multi-skill biped follows
--commands, by default {schedule} (walk, stand, walk again; {seconds:g} s), or where the walk turns
{drive} (walk, turn left, speed up, slow down turning right, stand, walk again, ...; the first
{drive_seconds:g} s).

\b
Keys in the live viewer:
{keys}
"""


def _play_help():
    from edubiped.render.player import key_table_text  # no pyvista import: safe for --help

    from edubiped.render.player import (
        DEFAULT_SCHEDULE_SECONDS, DEFAULT_SPEED_SCHEDULE, DRIVE_SCHEDULE, DRIVE_SCHEDULE_SECONDS,
    )

    return PLAY_HELP.format(keys=key_table_text(), schedule=DEFAULT_SPEED_SCHEDULE, seconds=DEFAULT_SCHEDULE_SECONDS,
                            drive=DRIVE_SCHEDULE, drive_seconds=DRIVE_SCHEDULE_SECONDS)


def _parse_commands(text, option="--commands"):
    from edubiped.render.player import CommandSchedule

    try:
        return CommandSchedule.parse(text)
    except ValueError as error:
        raise click.BadParameter(f"{text!r}: {error}", param_hint=option) from None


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
    @click.option("--commands", default=None, metavar="T:V[:W],...",
                  help="Scripted commands, TIME:SPEED or TIME:SPEED:TURN in s, m/s and rad/s (left positive) from "
                       "time 0, e.g. 0:1.0,4:1.0:0.5,8:0 (0 m/s = stand). Default when recording the multi-skill "
                       "biped: walk, stand, walk again (and turns where the walk turns).")
    @click.option("--speeds", default=None, hidden=True, help="--commands without turn rates (kept for old scripts).")
    def play_command(run, skill, speed, episodes, deterministic, record, headless, seconds, size, assist, commands,
                     speeds):
        from edubiped.render.headless import RenderUnavailable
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
        if commands is not None and speeds is not None:
            raise click.UsageError("--commands and --speeds both script the commands: give one of them")
        option, text = ("--speeds", speeds) if speeds is not None else ("--commands", commands)
        schedule = _parse_commands(text, option) if text is not None else None
        if schedule is not None and speed is not None:
            raise click.UsageError(f"--speed and {option} both set the target speed: give one of them")

        from edubiped.config import ConfigError
        from edubiped.envs.warmup import start_if_cold
        from edubiped.playing import UnknownSkill, choose
        from edubiped.rl.checkpoints import CheckpointError

        try:
            playable = choose(run, skill, assist, seconds, recording=record is not None,
                              scripted=schedule is not None or speed is not None)
        except UnknownSkill as error:
            raise click.BadParameter(str(error), param_hint="--skill") from None
        except (ConfigError, CheckpointError, ValueError) as error:
            raise click.ClickException(str(error)) from None
        for note in playable.notes:
            click.echo(note)
        if playable.default_schedule:
            schedule = _parse_commands(playable.default_schedule)

        from edubiped.render.player import play

        start_if_cold()  # a first run moves at once, as Python, while the kernels compile elsewhere

        def report(episode, summary):
            switches = "".join(f", {name} at {time:.1f} s" for time, name in summary["skills"][1:])
            click.echo(f"episode {episode + 1}: {summary['seconds']:.1f} s, {summary['steps']} steps, "
                       f"return {summary['return']:.1f}{switches}")

        try:
            play(playable.make_env, playable.policy, episodes=episodes, seconds=playable.seconds, record=record,
                 deterministic=deterministic, skill=playable.skill, speed=speed, window_size=(width, height),
                 on_episode_end=report, policies_by_skill=playable.policies, schedule=schedule)
        except RenderUnavailable as error:
            raise click.ClickException(str(error)) from None
        if record is not None:
            click.echo(f"wrote {record}")
