"""`edubiped play` (watch or record a policy) and `edubiped bench render` (frames per second).

pyvista is the optional ``render`` extra: it is imported only when a command runs, and a missing
pyvista or a machine without off-screen OpenGL is reported in one line, never as a traceback.
"""
import json
import platform
import time
from pathlib import Path

import click

PLAY_HELP = """Watch a policy walk, live or recorded to a video.

RUN is a run folder, run id or checkpoint .pt; without it the policy shipped for the skill plays
(edubiped/policies/<skill>.pt), or, where none is shipped, the zero action (the ready stance), so a
fresh install can try: edubiped play --headless --record demo.mp4

\b
Keys in the live viewer:
{keys}
"""


def _play_help():
    from edubiped.render.player import key_table_text  # no pyvista import: safe for --help

    return PLAY_HELP.format(keys=key_table_text())


class ZeroPolicy:
    """Always the zero action: every joint at the middle of its target range."""

    def __init__(self, action_space):
        self.action_shape = action_space.shape
        self.metadata = {}

    def act(self, obs, deterministic=True):
        import numpy as np

        return np.zeros(self.action_shape, dtype=np.float32)


def _load_policy(run):
    try:
        from edubiped.checkpoints import load_policy
    except ImportError:
        from edubiped.ppo import load_policy
    return load_policy(run)


def _env_factory(skill, policy_metadata):
    """make_env(render_mode) for BipedEnv, with the [env] table the policy was trained with."""
    try:
        from edubiped.env import BipedEnv
    except ImportError as error:
        raise click.ClickException(f"the biped environment is not available yet ({error})") from None
    env_table = dict((policy_metadata.get("config") or {}).get("env", {}))
    env_table.pop("skill", None)
    env_table.pop("num_agents", None)  # play drives one agent

    def make_env(render_mode):
        return BipedEnv(skill=skill, config=env_table or None, render_mode=render_mode)

    return make_env


def register(main, bench):
    """Add this module's commands to the top-level group ``main`` and the ``bench`` group."""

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
    def play_command(run, skill, speed, episodes, deterministic, record, headless, seconds, size):
        from edubiped.render.headless import RenderUnavailable
        from edubiped.render.recorder import check_video_path

        if headless and record is None:
            raise click.UsageError("--headless has nothing to show: add --record out.mp4 (or out.gif)")
        if record is not None:
            try:
                check_video_path(record)
            except ValueError as error:
                raise click.BadParameter(str(error), param_hint="--record") from None
            if seconds is None:
                seconds = 10.0
        try:
            width, height = (int(v) for v in size.lower().split("x"))
        except ValueError:
            raise click.BadParameter(f"'{size}' is not WxH, e.g. 640x480", param_hint="--size") from None

        if run is None:
            from edubiped.checkpoints import shipped_policy_path

            shipped = shipped_policy_path(skill or "walk")
            if shipped is not None:
                run = str(shipped)
                click.echo(f"playing the shipped {skill or 'walk'} policy ({shipped.name})")
        from edubiped.checkpoints import CheckpointError

        try:
            policy = _load_policy(run) if run else None
        except CheckpointError as error:
            raise click.ClickException(str(error)) from None
        metadata = getattr(policy, "metadata", {}) if policy is not None else {}
        skill = skill or metadata.get("skill") or "walk"
        make_env = _env_factory(skill, metadata)
        probe_env = make_env(None)
        if policy is None:
            policy = ZeroPolicy(probe_env.action_space)
        elif "obs_dim" in metadata and metadata["obs_dim"] != probe_env.observation_space.shape[0]:
            raise click.ClickException(
                f"{run} expects observations of size {metadata['obs_dim']}, but the {skill} env gives "
                f"{probe_env.observation_space.shape[0]}: it was trained on another version of the env")
        if hasattr(probe_env, "close"):
            probe_env.close()

        from edubiped.render.player import play

        def report(episode, summary):
            click.echo(f"episode {episode + 1}: {summary['seconds']:.1f} s, {summary['steps']} steps, "
                       f"return {summary['return']:.1f}")

        try:
            play(make_env, policy, episodes=episodes, seconds=seconds, record=record,
                 deterministic=deterministic, skill=skill, speed=speed, window_size=(width, height),
                 on_episode_end=report)
        except RenderUnavailable as error:
            raise click.ClickException(str(error)) from None
        if record is not None:
            click.echo(f"wrote {record}")

    @bench.command("render")
    @click.option("--frames", type=int, default=60, show_default=True, help="Frames timed per scene.")
    @click.option("--size", default="640x480", show_default=True, help="Frame size WxH.")
    @click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
    def bench_render(frames, size, as_json):
        """Off-screen frames per second: one figure, and 8 side by side."""
        from edubiped.render.headless import RenderUnavailable

        width, height = (int(v) for v in size.lower().split("x"))
        try:
            result = benchmark_render(frames=frames, window_size=(width, height))
        except RenderUnavailable as error:
            raise click.ClickException(str(error)) from None
        if as_json:
            click.echo(json.dumps(result))
            return
        click.echo(f"figure: {result['figure']} ({result['shapes']} shapes), {width}x{height}, "
                   f"GL window: {result['gl_window']}")
        for agents in ("1", "8"):
            row = result["agents"][agents]
            click.echo(f"{agents} agent(s): {row['fps']:.1f} frames/s ({row['ms_per_frame']:.1f} ms/frame), "
                       f"recorded to MP4 {row['recorded_fps']:.1f} frames/s")


def _benchmark_figure():
    """Shape arrays and a pose function: the real biped when it exists, else the synthetic stick figure."""
    try:
        import physics
        from edubiped import biped

        model = biped.build()
        q0 = model.neutral_configuration()
        shape_poses = getattr(physics, "shape_poses", None)
        if shape_poses is None:  # before physics re-exports it
            from physics.dynamics import shape_poses
        shape_type, shape_size, shape_body = (model.tree.shape_type, model.tree.shape_size, model.tree.shape_body)

        def poses(time_s):
            q = q0.copy()
            q[0] += 1.0 * time_s  # slide forward so the camera has to follow
            return shape_poses(model, q)

        return "biped", (shape_type, shape_size, shape_body, model.body_names), poses
    except (ImportError, AttributeError):
        from edubiped.render.synthetic import stick_figure_poses, stick_figure_shapes

        return "synthetic stick figure", stick_figure_shapes(), (
            lambda time_s: stick_figure_poses(time_s, speed=1.0, swing=0.4))


def _cpu_name():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def benchmark_render(frames=60, window_size=(640, 480), agent_counts=(1, 8)):
    """Time SceneRenderer.update + frame off screen, and with MP4 encoding; returns a dict."""
    import os
    import tempfile

    import numpy as np

    from edubiped.render.headless import ensure_offscreen_rendering
    from edubiped.render.recorder import Recorder
    from edubiped.render.scene import SceneRenderer

    gl_window = ensure_offscreen_rendering()
    figure, (shape_type, shape_size, shape_body, body_names), poses = _benchmark_figure()
    result = {"figure": figure, "shapes": len(shape_type), "frames": frames, "window_size": list(window_size),
              "gl_window": gl_window, "machine": f"{_cpu_name()}, {os.cpu_count()} CPUs", "agents": {}}
    for agents in agent_counts:
        scene = SceneRenderer(shape_type, shape_size, shape_body, body_names, num_agents=agents,
                              window_size=window_size)

        def draw(i):
            rotation, position = poses(i / 30.0)
            scene.update(np.broadcast_to(rotation, (agents,) + rotation.shape),
                         np.broadcast_to(position, (agents,) + position.shape),
                         np.broadcast_to(position[0], (agents, 3)), hud={"frame": i})
            return scene.frame()

        draw(0)  # the first frame compiles shaders
        start = time.perf_counter()
        for i in range(frames):
            draw(i + 1)
        seconds = time.perf_counter() - start
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            with Recorder(Path(folder) / "bench.mp4", fps=30) as recorder:
                for i in range(frames):
                    recorder.add(draw(i + 1))
            recorded_seconds = time.perf_counter() - start
        scene.close()
        result["agents"][str(agents)] = {"fps": frames / seconds, "ms_per_frame": 1000.0 * seconds / frames,
                                         "recorded_fps": frames / recorded_seconds}
    return result
