"""`edubiped sweep CONFIG --grid KEY=V1,V2`: every combination x seed a training run (``edubiped.experiments.sweep``),
and the options that say where trials run, shared with `edubiped experiment` (``where_options``)."""
import click

from edubiped.cli.common import one_line_errors


def where_options(command):
    """--ray [ADDRESS], --cpus-per-trial, --parallel, --retries: where the trials run (edubiped.cluster)."""
    for option in reversed((
        click.option("--ray", "ray_address", is_flag=False, flag_value="", default=None, metavar="[ADDRESS]",
                     help="Run the trials as Ray tasks: alone, Ray's default (the cluster started on this machine, "
                          "else a private one); 'auto' for the cluster this machine belongs to; or HOST:PORT. "
                          "Needs pip install -e \".[cluster]\" (docs/cluster.md)."),
        click.option("--cpus-per-trial", default=1, show_default=True, type=click.IntRange(min=1),
                     help="With --ray: CPUs each trial declares (numba's and torch's threads are set to it)."),
        click.option("--parallel", default=1, show_default=True, type=click.IntRange(min=1),
                     help="Without --ray: trials side by side on this machine, the cores split between them."),
        click.option("--retries", default=2, show_default=True, type=click.IntRange(min=0),
                     help="Times a failed trial slice is tried again before the trial is given up."),
    )):
        command = option(command)
    return command


def register(main, bench):
    """Add ``sweep`` to the top-level group ``main``."""

    @main.command()
    @click.argument("config")
    @click.option("--grid", "grid", multiple=True, metavar="TABLE.KEY=V1,V2",
                  help="Values of one config key to sweep (repeat for more keys: every combination is trained).")
    @click.option("--seeds", default=3, show_default=True, type=click.IntRange(min=1), help="Seeds 0..S-1.")
    @click.option("--steps", default=None, type=click.IntRange(min=1),
                  help="Env steps per trial (default: the config's ppo.max_steps).")
    @click.option("--run-id", default=None, help="Folder under --results-dir (default: sweep_CONFIG).")
    @click.option("--results-dir", default="results", show_default=True, type=click.Path(file_okay=False))
    @click.option("--slice-steps", default=250_000, show_default=True, type=click.IntRange(min=1),
                  help="Env steps per task: a trial's results land here after each slice (what a failure can lose).")
    @click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                  help="Override a config key in every trial, e.g. --set env.num_agents=8.")
    @where_options
    def sweep(config, grid, seeds, steps, run_id, results_dir, slice_steps, overrides, ray_address, cpus_per_trial,
              parallel, retries):
        """Train CONFIG (a shipped name or a .toml path) for every combination of the --grid values and
        every seed, each trial a run folder under RESULTS_DIR/RUN_ID/, then compare them (summary.md,
        summary.csv, curves.png). Run the same command again to resume: finished trials are skipped,
        interrupted ones continue from their last checkpoint.

        Example: edubiped sweep walk --grid ppo.learning_rate=1e-4,3e-4 --grid ppo.gamma=0.99,0.995 --seeds 3
        """
        from edubiped.cluster.runners import ClusterError
        from edubiped.progress import Progress
        from edubiped.experiments.sweep import run_sweep
        from edubiped.rl.runs import EXIT_CODES

        with one_line_errors():
            try:
                rows = run_sweep(config, grid, seeds=seeds, steps=steps, run_id=run_id, results_dir=results_dir,
                          overrides=overrides, slice_steps=slice_steps, ray_address=ray_address, parallel=parallel,
                          cpus_per_trial=cpus_per_trial, retries=retries, echo=click.echo,
                          progress=Progress(unit="steps", desc=f"sweep {config}"))
            except ClusterError as error:
                raise click.ClickException(str(error)) from None
            except KeyboardInterrupt:
                click.echo("interrupted: every finished trial slice is kept; run the same command to resume")
                raise SystemExit(EXIT_CODES["SIGINT"]) from None
            if rows.given_up:
                raise click.ClickException(f"{len(rows.given_up)} trial(s) given up (listed above and in trials.csv); "
                                           "run the same command to try them again")
