"""Commands registered on the `edubiped` click group (see edubiped/cli/__init__.py):
``train``, ``evaluate``, ``export-policy`` and ``plot``. The work is done in ``edubiped.rl.training``.

Errors that are the user's to fix (a bad config key, an existing run, a corrupt checkpoint) are
one-line ``click`` errors, never tracebacks.
"""
import json
import math

import click

from edubiped.cli.common import find_run_dir, one_line_errors, resolve_training_config


def _format_value(value):
    if isinstance(value, float):
        return "n/a" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def _check_sources(initialize_from, multiskill, results_dir):
    """Each ``--initialize-from`` source found before the run folder is made, so that a mistyped one
    leaves nothing behind (a run folder that only ``--force`` would clear): CheckpointError in one line."""
    from edubiped.config import ConfigError
    from edubiped.rl.checkpoints import CheckpointError, find_checkpoint

    for text in initialize_from:
        name, sep, source = text.partition("=")
        if multiskill and not (sep and name and source):
            raise ConfigError(f"--initialize-from {text!r}: a multi-skill run takes POLICY=RUN, "
                              "e.g. walk=results/walk-3M")
        try:
            find_checkpoint(source if multiskill else text, "latest", results_dir)
        except CheckpointError as error:
            if not multiskill and "=" in text:
                raise CheckpointError(f"{error}; a single-skill run takes --initialize-from RUN "
                                      "(POLICY=RUN is for multi-skill runs)") from None
            raise


def _train_summary(run_dir, trainer, progress):
    """The lines `train` ends with: where the run is, what this call did, the headline returns."""
    from edubiped.progress import format_seconds
    from edubiped.rl.metrics import read_metrics

    rows = read_metrics(run_dir)
    last = rows[-1] if rows else {}
    done_here = trainer.env_steps - progress.start_done
    seconds = progress.elapsed()
    lines = [f"done: {run_dir}",
             f"  {trainer.env_steps:,} env steps ({done_here:,} in this call: {format_seconds(seconds)} "
             f"wall clock, checkpoints and plots included)"]
    if last:
        best = trainer.best_return if math.isfinite(trainer.best_return) else float("nan")
        lines.append(f"  mean return: last {_format_value(last.get('mean_return', float('nan')))}, "
                     f"best {_format_value(best)} (checkpoints/best.pt); mean episode length "
                     f"{_format_value(last.get('mean_length', float('nan')))}")
    events = any(run_dir.glob("events.out.tfevents.*"))
    lines.append(f"  curves: {run_dir / 'metrics.csv'}, {run_dir / 'plots'}/"
                 + (f"; tensorboard --logdir {run_dir.parent}" if events else ""))
    return lines


def _train_sequence(config_name, run_id, results_dir, force):
    import shutil

    from edubiped.experiments.sequence import load_sequence, run_sequence, summary
    from edubiped.progress import Progress
    from edubiped.rl.runs import EXIT_CODES, run_dir_path

    with one_line_errors():
        stages = load_sequence(config_name)
        run_dir = run_dir_path(results_dir, run_id)
        if force and run_dir.exists():
            shutil.rmtree(run_dir)
        trainer = run_sequence(stages, run_dir, echo=click.echo,
                               progress_factory=lambda name: Progress(unit="steps", desc=f"{run_id}/{name}"))
    if trainer is not None and trainer.interrupted:
        raise SystemExit(EXIT_CODES[trainer.interrupted])
    click.echo(f"{run_dir}, what it took:")
    for line in summary(stages, run_dir):
        click.echo(line)
    last = run_dir / stages[-1].name
    click.echo(f"the policies of {last}, against the acceptance of the shipped ones:")
    _evaluate_pretrained(10, 20.0, False, (f"walk={last}", f"stand={last}"), "latest", results_dir, None)


def _evaluate_pretrained(seeds, seconds, as_json, candidates=(), checkpoint="latest", results_dir="results",
                         switching_seconds=None, plots_dir=None):
    from edubiped.pretrained import acceptance, available, load, load_candidate

    with one_line_errors():
        policies = {skill: load(skill) for skill in available()}
        for text in candidates:
            skill, _, source = text.partition("=")
            policies[skill] = load_candidate(skill, source, checkpoint, results_dir)
        trace = {} if plots_dir is not None else None
        report = acceptance(seeds=seeds, seconds=seconds, policies=policies, switching_seconds=switching_seconds,
                            drive_seconds=switching_seconds, trace=trace)
        if trace:
            from edubiped.rl.plots import plot_commands

            for path in plot_commands(trace, plots_dir):
                click.echo(f"wrote {path}", err=as_json)
    if as_json:
        click.echo(json.dumps(report))
        return
    which = "the shipped policies" + (f" (with {', '.join(candidates)})" if candidates else "")
    click.echo(f"{which}, unassisted, deterministic, {seeds} seeds x {seconds:g} s")
    for check, row in report.items():
        if not row["shipped"]:
            click.echo(f"{check}: no policy: FAIL")
            continue
        if "not_run" in row:
            click.echo(f"{check}: not run: {row['not_run']}: FAIL")
            continue
        extra = f", {row['switches']} switches" if "switches" in row else ""
        click.echo(f"{check}: {row['survived']}/{row['episodes']} without a fall in {row['seconds']:g} s{extra}, "
                   f"forward speed {row['mean_forward_speed']:.2f} m/s, mean |velocity| "
                   f"{row['mean_abs_velocity']:.2f} m/s, largest drift {row['max_drift']:.2f} m: "
                   f"{'PASS' if row['passed'] else 'FAIL'}")
        for name in ("mean_speed_second_half", "mean_yaw_rate", "pelvis_height_ratio"):
            if name in row:
                click.echo(f"  {name.replace('_', ' '):<28} {_format_value(row[name])}")
        for name, ok in row["checks"].items():
            click.echo(f"  {'pass' if ok else 'FAIL'}  {name}")
        for name, figure in (row.get("gait") or {}).items():
            if name != "mean_abs_torque":
                click.echo(f"  {'gait: ' + name:<28} {_format_value(figure)}")
            else:
                click.echo(f"  {'gait: mean |torque| (N m)':<28} "
                           + ", ".join(f"{joint} {value:.0f}" for joint, value in figure.items()))


def register(main, bench):
    """Add this module's commands to the top-level group ``main`` and the ``bench`` group."""

    @main.command()
    @click.argument("config_name", metavar="CONFIG")
    @click.option("--run-id", required=True, help="Name of the run folder under --results-dir.")
    @click.option("--resume", is_flag=True, help="Continue the run from checkpoints/latest.pt.")
    @click.option("--force", is_flag=True, help="Delete an existing run folder of the same name first.")
    @click.option("--initialize-from", "initialize_from", metavar="RUN", multiple=True,
                  help="Start from the weights and normaliser of another run (or a .pt file); for a "
                       "multi-skill run POLICY=RUN, once per policy, e.g. walk=results/walk-3M.")
    @click.option("--seed", type=int, help="Overrides run.seed.")
    @click.option("--num-agents", type=int, help="Overrides env.num_agents.")
    @click.option("--max-steps", type=int, help="Overrides ppo.max_steps (also when resuming).")
    @click.option("--device", type=click.Choice(["cpu", "cuda"]), help="Where the PPO update runs.")
    @click.option("--results-dir", default="results", show_default=True, type=click.Path(file_okay=False))
    @click.option("--threads", type=click.IntRange(min=1),
                  help="Numba's and torch's threads for this run (run.threads); default: all cores, "
                       "fastest alone. Use 1 for each of two runs side by side on 2 cores.")
    @click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                  help="Override a config key, e.g. --set ppo.learning_rate=1e-4 (value parsed as TOML).")
    def train(config_name, run_id, resume, force, initialize_from, seed, num_agents, max_steps, device, threads,
              results_dir, overrides):
        """Train a policy with PPO. CONFIG is walk, stand, paper or a path to a TOML file.

        Writes results/RUN_ID/: config.toml, metrics.csv, checkpoints/ and plots/. A sequence
        (biped: the shipped policies from their configs) trains its stages into results/RUN_ID/STAGE,
        each from the ones before it, skips those done, resumes one under way, and checks the last
        stage's policies against the acceptance (edubiped evaluate --pretrained).
        Use `--set run.env=toy` for the tiny point-mass env (seconds instead of hours).

        One trainer per run folder (results/RUN_ID/.lock). Ctrl-C or SIGTERM saves the last
        completed update and exits with 130 or 143; --resume continues exactly.
        """
        from edubiped.progress import Progress
        from edubiped.rl.runlock import RunLock
        from edubiped.rl.runs import EXIT_CODES, load_run_config, prepare_run_dir, run_dir_path
        from edubiped.rl.training import train_run

        if sum([resume, force, bool(initialize_from)]) > 1:
            raise click.UsageError("use only one of --resume, --force and --initialize-from")
        from edubiped.experiments.sequence import is_sequence

        if is_sequence(config_name):
            given = [name for name, value in (("--set", overrides), ("--seed", seed), ("--num-agents", num_agents),
                                              ("--max-steps", max_steps), ("--device", device),
                                              ("--threads", threads), ("--initialize-from", initialize_from)) if value]
            if given:
                raise click.UsageError(f"{config_name} is a sequence of trainings: its stages set their own "
                                       f"configurations; {', '.join(given)} cannot go with it")
            _train_sequence(config_name, run_id, results_dir, force)
            return
        with one_line_errors():
            if not resume:  # check the configuration before touching the run folder
                config = resolve_training_config(config_name, overrides, seed, num_agents, max_steps, device,
                                                 threads)
                if len(initialize_from) > 1 and "multiskill" not in config:
                    raise click.UsageError("a single-skill run takes one --initialize-from RUN "
                                           "(POLICY=RUN, once per policy, is for multi-skill runs)")
                _check_sources(initialize_from, "multiskill" in config, results_dir)
            with RunLock(run_dir_path(results_dir, run_id), echo=click.echo):
                run_dir = prepare_run_dir(results_dir, run_id, resume=resume, force=force)
                if resume:
                    # A resumed run keeps its own configuration; only --max-steps and --threads may change.
                    config = load_run_config(run_dir)
                    if max_steps is not None or threads is not None:  # resources, not results
                        from edubiped.config import validate

                        if max_steps is not None:
                            config["ppo"]["max_steps"] = max_steps
                        if threads is not None:
                            config["run"]["threads"] = threads
                        config = validate(config)
                    ignored = [name for name, value in (("--set", overrides), ("--seed", seed),
                                                        ("--num-agents", num_agents), ("--device", device)) if value]
                    if ignored:
                        click.echo(f"note: resuming uses {run_dir / 'config.toml'}; ignored {', '.join(ignored)}")
                # a bar on a terminal, each update's line with the ETA otherwise (edubiped/progress.py)
                with Progress(unit="steps", desc=run_id) as progress:
                    trainer = train_run(config, run_dir, resume=resume, initialize_from=list(initialize_from),
                                        echo=progress.write, progress=progress)
        if trainer.interrupted:
            raise SystemExit(EXIT_CODES[trainer.interrupted])
        progress.close(_train_summary(run_dir, trainer, progress))

    @main.command()
    @click.argument("run", required=False)
    @click.option("--pretrained", is_flag=True,
                  help="The shipped policies against the acceptance figures of edubiped.pretrained (one "
                       "episode per seed; --episodes seeds, --seconds each, default 20), instead of a RUN.")
    @click.option("--episodes", default=10, show_default=True, type=click.IntRange(min=1))
    @click.option("--seed", default=1, show_default=True, type=int, help="Env seed for evaluation.")
    @click.option("--checkpoint", default="latest", show_default=True, help="latest, best or a .pt path.")
    @click.option("--num-agents", type=int, help="Agents to evaluate in parallel (default: from the run).")
    @click.option("--stochastic", is_flag=True, help="Sample actions instead of using the mean.")
    @click.option("--results-dir", default="results", show_default=True, type=click.Path(file_okay=False))
    @click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
    @click.option("--switching", is_flag=True,
                  help="A multi-skill run under the heuristic input, a switch every 2-4 s (docs/multiskill.md); "
                       "a multi-skill run is always evaluated so.")
    @click.option("--seconds", default=None, type=click.FloatRange(min=0.1),
                  help="Simulated seconds per episode: with --switching (default 60) or --pretrained (default 20).")
    @click.option("--switching-seconds", default=None, type=click.FloatRange(min=0.1),
                  help="With --pretrained: simulated seconds of each episode of the switching check and "
                       "the scripted drive (default 60).")
    @click.option("--plots", "plots_dir", default=None, type=click.Path(file_okay=False),
                  help="With --pretrained: draw the scripted drive's first episode to PLOTS/commands.png (commanded "
                       "against walked speed and turn rate) and PLOTS/footfalls.png (each foot's stance over time).")
    @click.option("--policy", "candidates", multiple=True, metavar="SKILL=RUN",
                  help="With --pretrained: check this run's policy for SKILL (walk or stand) instead of the "
                       "shipped one; RUN a single-skill run, a .pt, or a multi-skill run holding SKILL.")
    def evaluate(run, pretrained, episodes, seed, checkpoint, num_agents, stochastic, results_dir, as_json,
                 switching, seconds, switching_seconds, plots_dir, candidates):
        """Evaluate a trained run: forward speed, distance, falls, episode length, reward terms, gait."""
        from edubiped.progress import Progress, format_seconds
        from edubiped.rl.training import evaluate_run

        if candidates and not pretrained:
            raise click.UsageError("--policy SKILL=RUN goes with --pretrained")
        if plots_dir is not None and not pretrained:
            raise click.UsageError("--plots goes with --pretrained")
        if switching_seconds is not None and not pretrained:
            raise click.UsageError("--switching-seconds goes with --pretrained (a multi-skill RUN takes --seconds)")
        if pretrained:
            _evaluate_pretrained(episodes, 20.0 if seconds is None else seconds, as_json, candidates, checkpoint,
                                 results_dir, switching_seconds, plots_dir)
            return
        if run is None:
            raise click.UsageError("give a RUN (a run folder or id) or --pretrained")
        seconds = 60.0 if seconds is None else seconds

        run_dir = find_run_dir(run, results_dir)
        # On a terminal a bar on stderr; otherwise a status line every 30 s (none with --json: stdout
        # and stderr stay machine-readable).
        with one_line_errors(), Progress(unit="episodes", desc="evaluate", unit_scale=False,
                                         plain_every=None if as_json else 30.0) as progress:
            from edubiped.rl.multiskill import evaluate_switching, is_multiskill
            from edubiped.rl.runs import load_run_config

            if is_multiskill(load_run_config(run_dir)):
                result = evaluate_switching(run_dir, episodes=episodes, seconds=seconds, seed=seed,
                                            checkpoint=checkpoint, deterministic=not stochastic)
            elif switching:
                raise click.UsageError(f"--switching needs a multi-skill run; {run_dir} trains one skill")
            else:
                result = evaluate_run(run_dir, episodes=episodes, seed=seed, checkpoint=checkpoint,
                                      num_agents=num_agents, deterministic=not stochastic, progress=progress)
        if as_json:
            clean = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in result.items()}
            click.echo(json.dumps(clean))
            return
        click.echo(f"{result['episodes']} episodes in {format_seconds(progress.elapsed())}, "
                   "unassisted (no Balance Assistant), as the policy acts alone")
        for key, value in result.items():
            if key == "assisted":
                continue
            if key == "reward_terms":
                for name, term in value.items():
                    click.echo(f"  {'reward: ' + name:<24} {_format_value(term)}")
            elif key == "gait":
                for name, figure in value.items():
                    if name == "mean_abs_torque":
                        click.echo("  gait: mean |torque| (N m) " + ", ".join(
                            f"{joint} {torque:.0f}" for joint, torque in figure.items()))
                    else:
                        click.echo(f"  {'gait: ' + name:<24} {_format_value(figure)}")
            else:
                click.echo(f"{key:<26} {_format_value(value)}")

    @main.command("export-policy")
    @click.argument("run")
    @click.argument("out", type=click.Path(dir_okay=False))
    @click.option("--checkpoint", default="best", show_default=True, help="latest, best or a .pt path.")
    @click.option("--results-dir", default="results", show_default=True, type=click.Path(file_okay=False))
    @click.option("--skill", default=None, help="Of a multi-skill run: the skill whose policy to write.")
    def export_policy_command(run, out, checkpoint, results_dir, skill):
        """Write a run's policy alone (weights and observation normaliser) to OUT, by its extension:

        \b
        OUT.pt (or .pth)  a torch file, for sharing or shipping (edubiped/policies/<skill>.pt is
                          what `edubiped play` plays without a RUN)
        OUT.onnx          an ONNX graph: raw observation in, deterministic action out, the
                          normaliser folded in, for onnxruntime (needs the onnx extra)
        """
        from pathlib import Path

        from edubiped.rl.checkpoints import export_policy

        suffix = Path(out).suffix.lower()
        if suffix not in (".pt", ".pth", ".onnx"):
            raise click.UsageError(f"OUT {out!r} must end in .pt or .pth (a torch file) or .onnx (ONNX)")
        with one_line_errors():
            if suffix == ".onnx":
                from edubiped.rl.onnx_export import export_onnx

                size = export_onnx(run, out, checkpoint, results_dir, skill)
            else:
                size = export_policy(run, out, checkpoint, results_dir, skill)
        click.echo(f"wrote {out} ({size / 1e6:.1f} MB)")

    @main.command()
    @click.argument("run")
    @click.option("--results-dir", default="results", show_default=True, type=click.Path(file_okay=False))
    def plot(run, results_dir):
        """(Re)make plots/*.png of a run from its metrics.csv."""
        from edubiped.rl.plots import make_plots

        run_dir = find_run_dir(run, results_dir)
        if not (run_dir / "metrics.csv").exists():
            raise click.ClickException(f"{run_dir} has no metrics.csv")
        try:
            paths = make_plots(run_dir)
        except ValueError as error:
            raise click.ClickException(str(error)) from None
        for path in paths:
            click.echo(str(path))
