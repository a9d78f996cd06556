"""One slice of one trial: train a run folder up to a number of env steps, then (optionally) evaluate.

``train_slice(task, run_dir)`` works in a run folder on a disk it can write: the launcher's own
folder when the slice runs on this machine, a temporary folder on a Ray worker. There it continues
the run from ``checkpoints/latest.pt`` if the folder has one (else starts it from ``task.config``),
stops at ``task.stop_at_env_steps`` and calls ``task.after`` (a function named by its module path,
e.g. the experiment's unassisted evaluation), which may write more files into the folder. A
multi-skill config (a ``[multiskill]`` table) and any other train with ``train_run``. A fresh trial may start from trained weights: ``task.initialize_from`` carries the
checkpoints themselves as bytes, so that a worker needs no access to the launcher's results.

A worker that shares no disk with the launcher gets the run folder as bytes (``pack(run_dir,
SHIPPED)``: only when the trial resumes), trains in a temporary folder (``run_shipped_slice``) and
returns the files a run folder is read by (``RETURNED``) as bytes; the launcher writes each one
atomically into its own run folder (``land``), checkpoint before ``eval.csv``, so that a launcher
killed while landing never records an evaluation whose checkpoint it lacks.
"""
import fnmatch
import importlib
import os
import socket
import tempfile
import traceback
from dataclasses import dataclass
from pathlib import Path

from edubiped.files import atomic_write
from edubiped.rl.multiskill import is_multiskill
from edubiped.rl.runs import prepare_run_dir
from edubiped.rl.training import train_run

#: What a resuming worker needs of the run folder (the run's own config, its rows and its state), as
#: glob patterns: a multi-skill run has a curriculum_<skill>.csv per skill.
SHIPPED = ("config.toml", "metrics.csv", "curriculum*.csv", "eval.csv", "checkpoints/latest.pt")
#: What comes back after a slice, in the order it is landed (step_<N>.pt and TensorBoard events stay
#: behind on the worker: the final state is latest.pt, the best update best.pt).
RETURNED = ("config.toml", "metrics.csv", "curriculum*.csv", "checkpoints/best.pt", "checkpoints/latest.pt",
            "eval.csv")


@dataclass
class SliceTask:
    """What a worker needs to train one slice (plain data: it is pickled to the worker).

    ``key``: the trial's run folder relative to the results folder (messages only);
    ``config``: the resolved configuration the slice trains with (the run's own when it resumes);
    ``stop_at_env_steps``: the slice ends at the first update boundary at or past it;
    ``after``: ``("module:function", kwargs)`` called as ``function(run_dir, env_steps, **kwargs)`` after
    training, returning a dict (or None) that comes back as ``outcome["after"]``; ``attempt``: 1, 2, ...;
    ``initialize_from``: {policy: checkpoint bytes} a fresh trial starts from (policy "" for a
    single-skill run; the policy of a multi-skill checkpoint is looked up by that name), ignored
    once the trial has a checkpoint of its own.
    """
    key: str
    config: dict
    stop_at_env_steps: int
    after: tuple = None
    attempt: int = 1
    initialize_from: dict = None


def _quiet(line):
    pass


def call_named(dotted, *args, **kwargs):
    """Call ``"package.module:function"`` (imported here, so that a worker needs only the package)."""
    module, name = dotted.split(":")
    return getattr(importlib.import_module(module), name)(*args, **kwargs)


def train_slice(task, run_dir):
    """Train ``run_dir`` up to ``task.stop_at_env_steps`` and run ``task.after``; returns the outcome
    ``{"env_steps", "interrupted", "after", "host"}``. ``interrupted`` is the signal that stopped it
    (Ctrl-C or SIGTERM: ``latest.pt`` holds the last completed update), else None."""
    run_dir = Path(run_dir)
    resume = (run_dir / "checkpoints" / "latest.pt").exists()
    if not resume:  # a fresh trial, or one whose earlier attempt failed before its first checkpoint
        prepare_run_dir(run_dir.parent, run_dir.name, force=True)
    multiskill = is_multiskill(task.config)
    with tempfile.TemporaryDirectory(prefix="edubiped-init-") as tmp:
        sources = []  # the initial checkpoints as files: "POLICY=path" (multi-skill) or a path
        for name, data in ({} if resume else task.initialize_from or {}).items():
            path = Path(tmp) / f"{name or 'policy'}.pt"
            path.write_bytes(data)
            sources.append(f"{name}={path}" if multiskill else str(path))
        trainer = train_run(task.config, run_dir, resume=resume, echo=_quiet, make_plots_at_end=False,
                        stop_at_env_steps=task.stop_at_env_steps,
                        initialize_from=sources if multiskill else (sources[0] if sources else None))
    outcome = {"env_steps": int(trainer.env_steps), "interrupted": trainer.interrupted, "after": None,
               "host": socket.gethostname()}
    if trainer.interrupted is None and task.after is not None:
        dotted, kwargs = task.after
        outcome["after"] = call_named(dotted, run_dir, trainer.env_steps, **kwargs)
    return outcome


def pack(run_dir, patterns=RETURNED):
    """``{relative path: bytes}`` of the files of ``run_dir`` that match ``patterns`` (globs)."""
    run_dir = Path(run_dir)
    return {path.relative_to(run_dir).as_posix(): path.read_bytes()
            for pattern in patterns for path in sorted(run_dir.glob(pattern)) if path.is_file()}


def _landing_order(name):
    """The index of the first ``RETURNED`` pattern ``name`` matches (-1: none, landed first)."""
    return next((i for i, pattern in enumerate(RETURNED) if fnmatch.fnmatch(name, pattern)), -1)


def land(files, run_dir):
    """Write every ``{relative path: bytes}`` into ``run_dir`` atomically, in ``RETURNED``'s order."""
    run_dir = Path(run_dir)
    for name in sorted(files, key=_landing_order):
        if Path(name).is_absolute() or ".." in Path(name).parts:  # a worker writes into this folder only
            raise ValueError(f"refusing to write {name!r} outside {run_dir}")
        target = run_dir / name
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(target, lambda tmp, data=files[name]: Path(tmp).write_bytes(data))


def run_shipped_slice(task, files, slice_function=train_slice):
    """A slice on a worker without the launcher's disk: lay ``files`` (the run folder as bytes, empty
    for a fresh trial) into a temporary folder, train there, return the outcome with the folder's
    ``RETURNED`` files as ``outcome["files"]``. The temporary folder is removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="edubiped-slice-") as tmp:
        run_dir = Path(tmp) / "run"
        run_dir.mkdir()
        land(files, run_dir)
        outcome = slice_function(task, run_dir)
        outcome["files"] = pack(run_dir)
        outcome["pid"] = os.getpid()
    return outcome


def describe_error(error):
    """An exception in one line: its type, its message's first line and where it was raised."""
    text = str(error).strip().splitlines()
    frames = traceback.extract_tb(error.__traceback__) if error.__traceback__ else []
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    return f"{type(error).__name__}: {text[0][:200] if text else ''}{where}"
