"""What the command modules share: one-line errors, the training configuration from options, run folders."""
from contextlib import contextmanager
from pathlib import Path

import click


@contextmanager
def one_line_errors():
    """Turn our ValueError subclasses into click errors (one line, exit code 1 or 2)."""
    from edubiped.config import ConfigError
    from edubiped.files import WriteError
    from edubiped.rl.checkpoints import CheckpointError
    from edubiped.rl.runlock import RunLocked
    from edubiped.rl.runs import RunError

    try:
        yield
    except ConfigError as error:
        raise click.UsageError(str(error)) from None
    except (CheckpointError, RunError, RunLocked, WriteError) as error:
        raise click.ClickException(str(error)) from None


def resolve_training_config(config_name, overrides, seed, num_agents, max_steps, device, threads=None):
    from edubiped.config import load_config

    extra = list(overrides)
    if seed is not None:
        extra.append(f"run.seed={seed}")
    if num_agents is not None:
        extra.append(f"env.num_agents={num_agents}")
    if max_steps is not None:
        extra.append(f"ppo.max_steps={max_steps}")
    if device is not None:
        extra.append(f'run.device="{device}"')
    if threads is not None:
        extra.append(f"run.threads={threads}")
    return load_config(config_name, extra)


def find_run_dir(run, results_dir):
    """A run id under results_dir, or a path to a run folder."""
    for candidate in (Path(results_dir) / run, Path(run)):
        if (candidate / "config.toml").exists() or (candidate / "metrics.csv").exists():
            return candidate
    raise click.ClickException(f"no run {run!r} (looked for {Path(results_dir) / run} and {run})")
