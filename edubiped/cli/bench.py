"""`edubiped bench physics|env|train|walker|render`: the figures in docs/performance.md (the work is in
``edubiped.bench``)."""
import json

import click

from edubiped.cli.common import one_line_errors, resolve_training_config


def register(main, bench):
    """Add this module's commands to the ``bench`` group."""

    @bench.command("physics")
    @click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
    @click.option("--no-jit-times", is_flag=True, help="Skip the compile measurements (five fresh processes on empty or warm caches; minutes).")
    def bench_physics_command(as_json, no_jit_times):
        """Physics speed: µs per biped step, steps/s for 1, 8 and 64 copies, ABA, compile times."""
        from edubiped.bench import physics, tables

        result = physics.bench_physics(with_jit=not no_jit_times)
        click.echo(tables.dumps(result) if as_json else physics.physics_table(result))

    @bench.command("env")
    @click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
    @click.option("--agents", default="8,64", show_default=True, help="Comma-separated agent counts.")
    def bench_env_command(as_json, agents):
        """Env steps per second of BipedVecEnv under random actions, and its overhead over the physics."""
        from edubiped.bench import env, tables

        try:
            counts = tuple(int(n) for n in agents.split(","))
            if min(counts) < 1:
                raise ValueError
        except ValueError:
            raise click.BadParameter(f"{agents!r}: give positive integers separated by commas, e.g. 8,64",
                                     param_hint="--agents") from None
        result = env.bench_env(counts)
        click.echo(tables.dumps(result) if as_json else env.env_table(result))

    @bench.command("train")
    @click.option("--steps", default=40960, show_default=True, type=click.IntRange(min=1),
                  help="Env steps to time (whole updates; at least one).")
    @click.option("--config", "config_name", default="walk", show_default=True)
    @click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE")
    @click.option("--threads", type=click.IntRange(min=1), help="Numba's and torch's threads (run.threads).")
    @click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
    def bench_train(steps, config_name, overrides, threads, as_json):
        """End-to-end training speed (rollout + update) in env steps per second."""
        from edubiped.bench.train import bench_training

        with one_line_errors():
            config = resolve_training_config(config_name, overrides, None, None, None, None, threads)
            result = bench_training(config, steps=steps, echo=(lambda _: None) if as_json else click.echo)
        if as_json:
            click.echo(json.dumps(result))
            return
        click.echo(f"{result['steps_per_second']:.0f} env steps/s end to end "
                   f"({result['num_agents']} agents, {result['network']} networks, "
                   f"{result['torch_threads']} torch and {result['numba_threads']} numba threads); per 20480 steps: "
                   f"rollout {result['rollout_seconds']:.2f} s, update {result['update_seconds']:.2f} s")
        floor = result["rollout_floor_seconds"]
        click.echo(f"  rollout floor (the physics alone): {'n/a' if floor is None else f'{floor:.2f} s'}; "
                   f"update {result['update_gflop']:.0f} GFLOP at {result['update_gflops']:.0f} GFLOP/s, "
                   f"floor {result['update_floor_seconds']:.2f} s at the {result['matmul_gflops']:.0f} GFLOP/s "
                   "of a matrix product of its shapes")



    @bench.command("walker")
    @click.argument("runs", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False))
    @click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
    def bench_walker(runs, as_json):
        """Time to a walker: env steps and minutes of training to each RUN's first step checkpoint that
        walks alone (4 of 5 unassisted episodes of 30 s at 1 m/s without a fall, at 0.8-1.2 m/s).

        Train with --set run.keep_checkpoints=100 to keep every checkpoint; a run that pruned the
        early ones gives an upper bound (marked ≤)."""
        from edubiped.bench.walker import time_to_walker, walker_table

        with one_line_errors():
            results = [time_to_walker(run, echo=(lambda _: None) if as_json else click.echo) for run in runs]
        click.echo(json.dumps(results) if as_json else walker_table(results))

    @bench.command("render")
    @click.option("--frames", type=int, default=60, show_default=True, help="Frames timed per scene.")
    @click.option("--size", default="640x480", show_default=True, help="Frame size WxH.")
    @click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
    def bench_render(frames, size, as_json):
        """Off-screen frames per second: one figure, and 8 side by side."""
        from edubiped.render.headless import RenderUnavailable

        width, height = (int(v) for v in size.lower().split("x"))
        try:
            from edubiped.bench.render import benchmark_render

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
