"""`edubiped experiment NAME`: the measured experiments (the work is in ``edubiped.experiments.experiment``)."""
import click

from edubiped.cli.common import one_line_errors
from edubiped.cli.sweep import where_options


def register(main, bench):
    """Add ``experiment`` to the top-level group ``main``."""

    @main.command()
    @click.argument("name", type=click.Choice(["curriculum", "multiskill"]))
    @click.option("--steps", default=3_000_000, show_default=True, type=click.IntRange(min=1),
                  help="Env steps per run (each arm, each seed).")
    @click.option("--seeds", default=3, show_default=True, type=click.IntRange(min=1), help="Seeds 0..S-1.")
    @click.option("--run-id", default=None, help="Folder under --results-dir (default: the experiment's name).")
    @click.option("--results-dir", default="results", show_default=True, type=click.Path(file_okay=False))
    @click.option("--eval-every", default=250_000, show_default=True, type=click.IntRange(min=1),
                  help="Env steps between unassisted evaluations.")
    @click.option("--eval-episodes", default=None, type=click.IntRange(min=1),
                  help="Episodes per evaluation (default: curriculum 5, multiskill 10).")
    @click.option("--eval-seconds", default=None, type=click.FloatRange(min=0.1),
                  help="Seconds per evaluation episode (default: curriculum 20, multiskill 60).")
    @click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                  help="Override a config key in every arm, e.g. --set env.num_agents=8.")
    @click.option("--initialize-from", "initialize_from", multiple=True, metavar="[POLICY=]RUN",
                  help="Start every arm from trained weights: curriculum one RUN; multiskill POLICY=RUN "
                       "per policy, e.g. walk=results/walk-6M, stand=..., shared=... (the baseline's).")
    @click.option("--arms", default=None, metavar="ARM,...",
                  help="Train only these arms (comma-separated; default: all), e.g. multiskill "
                       "--arms commands_two_policies,commands_one_policy.")
    @where_options
    def experiment(name, steps, seeds, run_id, results_dir, eval_every, eval_episodes, eval_seconds, overrides,
                   initialize_from, arms, ray_address, cpus_per_trial, parallel, retries):
        """Train every arm of experiment NAME with the same seeds and budget, evaluate each unassisted as
        it goes, and compare (results/RUN_ID/summary.md, curves.png).

        curriculum: the walk skill with and without the Balance Assistant curriculum.
        multiskill: stand and walk as two policies against one policy with a switched reward, switches
        timed to a foot event, one input for all agents; and the player's biped (joystick_stand.toml)
        as two policies against one command-conditioned policy (docs/multiskill.md).
        Run the same command again to resume an interrupted experiment.
        """
        from edubiped.cluster.runners import ClusterError
        from edubiped.progress import Progress
        from edubiped.experiments.experiment import run_experiment
        from edubiped.rl.runs import EXIT_CODES

        with one_line_errors():
            try:
                run_experiment(name, steps=steps, seeds=seeds, run_id=run_id, results_dir=results_dir,
                               eval_every=eval_every, eval_episodes=eval_episodes, eval_seconds=eval_seconds,
                               echo=click.echo, extra_overrides=overrides,
                               progress=Progress(unit="slices", desc=f"experiment {name}", unit_scale=False),
                               ray_address=ray_address, parallel=parallel, cpus_per_trial=cpus_per_trial,
                               retries=retries, initialize_from=initialize_from,
                               arms=[arm.strip() for arm in arms.split(",") if arm.strip()] if arms else None)
            except ClusterError as error:
                raise click.ClickException(str(error)) from None
            except KeyboardInterrupt:
                click.echo("interrupted: every finished slice is kept; run the same command to resume")
                raise SystemExit(EXIT_CODES["SIGINT"]) from None
