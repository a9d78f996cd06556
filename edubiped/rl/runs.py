"""A run folder, and what every training does to it whatever it trains.

``results/<run-id>/`` holds ``config.toml`` (the resolved configuration), ``metrics.csv``,
``checkpoints/`` and, while a trainer holds it, ``.lock`` (``runlock.py``); ``training.train_run``
writes it. Here: its path and preparation (never overwritten silently), its configuration, the
pruning of step checkpoints, the threads a run uses, and SIGTERM handled as Ctrl-C.
"""
import shutil
from pathlib import Path

import numba
import torch

from edubiped import config as config_module
from edubiped.rl.runlock import LOCK_NAME


class RunError(ValueError):
    """A problem with a run folder (exists already, missing, ...), in one line."""


def run_dir_path(results_dir, run_id):
    """``results_dir/run_id``, for a run id that is a plain folder name."""
    if not run_id or run_id in (".", "..") or "/" in run_id or "\\" in run_id:
        raise RunError(f"--run-id {run_id!r} must be a plain folder name (no '/' or '..')")
    return Path(results_dir) / run_id


def prepare_run_dir(results_dir, run_id, resume=False, force=False):
    """Create (or, with force, empty) ``results_dir/run_id``; refuse to overwrite silently.
    Call it holding the folder's ``RunLock`` (``edubiped.rl.runlock``), which --force keeps."""
    run_dir = run_dir_path(results_dir, run_id)
    # A folder counts as a run once training has written its config (the env was built fine).
    exists = (run_dir / "config.toml").exists() or (run_dir / "metrics.csv").exists()
    if resume:
        if not (run_dir / "checkpoints" / "latest.pt").exists():
            raise RunError(f"cannot resume: {run_dir} has no checkpoints/latest.pt")
        return run_dir
    if exists and not force:
        raise RunError(f"run {str(run_dir)!r} already exists; use --resume to continue it or --force to overwrite it")
    if exists or (force and run_dir.exists()):
        for entry in run_dir.iterdir():  # everything but the lock this process holds
            if entry.name == LOCK_NAME:
                continue
            if entry.is_dir():
                shutil.rmtree(entry)
            else:
                entry.unlink()
    (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    return run_dir


def load_run_config(run_dir):
    """The resolved configuration a run folder was trained with (its ``config.toml``)."""
    path = Path(run_dir) / "config.toml"
    if not path.exists():
        raise RunError(f"{run_dir} has no config.toml: is it a run folder?")
    return config_module.load_config(path)


class Terminated(KeyboardInterrupt):
    """SIGTERM (schedulers, ``docker stop``, cluster managers), handled exactly like Ctrl-C."""


def raise_terminated(signum, frame):
    """A SIGTERM handler: raise ``Terminated`` where the process is (``signal.signal(SIGTERM, raise_terminated)``)."""
    raise Terminated()


#: Exit codes of an interrupted ``edubiped train`` (128 + the signal, the shell's convention).
EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}


def apply_threads(config):
    """Set numba's and torch's threads for a run from ``run.threads`` and return the torch threads
    to use while collecting rollouts. 0 keeps what is fastest alone (numba on every core, torch as
    ``run.torch_threads`` for the update); N > 0 uses N for both, so that two runs side by side
    need not fight over the cores (docs/performance.md measures both)."""
    run = config["run"]
    threads = run["threads"]
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS) if threads else numba.config.NUMBA_NUM_THREADS)
    torch.set_num_threads(threads or run["torch_threads"])
    return min(run["rollout_threads"], threads) if threads else run["rollout_threads"]


def step_checkpoints(checkpoint_dir):
    """The ``step_<N>.pt`` files of a run's checkpoints folder, as (N, path), oldest first."""
    steps = [(int(path.stem.split("_")[1]), path) for path in Path(checkpoint_dir).glob("step_*.pt")
             if path.stem.split("_")[1].isdigit()]
    return sorted(steps)


def prune_step_checkpoints(checkpoint_dir, keep):
    """Delete all but the newest ``keep`` ``step_<N>.pt`` files (``latest.pt`` and ``best.pt`` stay)."""
    steps = [path for _, path in step_checkpoints(checkpoint_dir)]
    for path in steps[:max(len(steps) - keep, 0)]:
        path.unlink()
