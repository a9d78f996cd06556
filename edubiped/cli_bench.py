"""`edubiped bench physics` and `edubiped bench env` (the figures in docs/performance.md)."""
import click


def register(main, bench):
    """Add this module's commands to the ``bench`` group."""

    @bench.command("physics")
    @click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
    @click.option("--no-jit-times", is_flag=True, help="Skip the cold/warm compile measurement (two subprocesses).")
    def bench_physics_command(as_json, no_jit_times):
        """Physics speed: µs per biped step, steps/s for 1, 8 and 64 copies, ABA, compile times."""
        from edubiped import bench as benchmarks

        result = benchmarks.bench_physics(with_jit=not no_jit_times)
        click.echo(benchmarks.dumps(result) if as_json else benchmarks.physics_table(result))

    @bench.command("env")
    @click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
    @click.option("--agents", default="8,64", show_default=True, help="Comma-separated agent counts.")
    def bench_env_command(as_json, agents):
        """Env steps per second of BipedVecEnv under random actions, and its overhead over the physics."""
        from edubiped import bench as benchmarks

        try:
            counts = tuple(int(n) for n in agents.split(","))
            if min(counts) < 1:
                raise ValueError
        except ValueError:
            raise click.BadParameter(f"{agents!r}: give positive integers separated by commas, e.g. 8,64",
                                     param_hint="--agents") from None
        result = benchmarks.bench_env(counts)
        click.echo(benchmarks.dumps(result) if as_json else benchmarks.env_table(result))
