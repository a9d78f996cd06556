"""`edubiped bench walker RUN...`: the time to a walker, in env steps and minutes of training.

The first step checkpoint of a walk run (``checkpoints/step_<N>.pt``, oldest first) that *walks
alone*: of ``EPISODES`` unassisted, deterministic episodes at 1 m/s straight on (the walk's time
limit, 30 s), at least ``NEEDED`` reach the limit without a fall at a forward speed within
``SPEEDS``. Its minutes are the run's training time up to it (``wall_seconds`` of its
``metrics.csv`` row: the rollouts and updates, not evaluations or time stopped), on the machine that
trained it.

A run keeps only its newest ``run.keep_checkpoints`` step checkpoints: train with
``--set run.keep_checkpoints=100`` to keep every one. Where the oldest kept one already walks, the
figure is an upper bound, and says so.
"""
from pathlib import Path

import numpy as np

from edubiped.rl.metrics import read_metrics
from edubiped.rl.runs import RunError, load_run_config, step_checkpoints
from edubiped.rl.training import checkpoint_episodes

EPISODES = 5
NEEDED = 4
SPEEDS = (0.8, 1.2)  # m/s: the walk's target 1 m/s, within 0.2
STRAIGHT_ON = {"target_velocity": 1.0, "command_interval": 0.0}  # a joystick run's commands fixed: 1 m/s, no turn


def checkpoint_walks(run_dir, checkpoint, seed=1):
    """How many of ``EPISODES`` episodes of ``checkpoint`` walked alone, and each one's speed (m/s)."""
    changes = dict(STRAIGHT_ON)
    if load_run_config(run_dir)["env"].get("turn_rate") is not None:  # a run that turns: not now
        changes["turn_rate"] = 0.0
    _, records, _, _ = checkpoint_episodes(run_dir, checkpoint, EPISODES, seed, env_changes=changes)
    whole = ~records["cut"]
    speeds = records["forward_speed"][whole]
    walked = whole & ~records["fell"] & (records["forward_speed"] >= SPEEDS[0]) & (records["forward_speed"] <= SPEEDS[1])
    return int(walked.sum()), [round(float(v), 3) for v in speeds]


def time_to_walker(run_dir, echo=print):
    """The first step checkpoint of ``run_dir`` that walks alone (module docstring): a dict with its
    ``env_steps`` and ``minutes`` (None where none walks), ``upper_bound`` (the oldest kept one
    walks) and every checkpoint ``checked`` on the way."""
    run_dir = Path(run_dir)
    checkpoints = step_checkpoints(run_dir / "checkpoints")
    if not checkpoints:
        raise RunError(f"{run_dir}: no checkpoints/step_<N>.pt to evaluate (give a run folder of edubiped train)")
    seconds = {int(row["env_steps"]): float(row["wall_seconds"]) for row in read_metrics(run_dir)}
    checked = []
    for env_steps, path in checkpoints:
        walked, speeds = checkpoint_walks(run_dir, path)
        checked.append({"env_steps": env_steps, "walked": walked, "speeds": speeds})
        echo(f"  {run_dir.name} at {env_steps:,} steps: {walked} of {EPISODES} walk alone ({', '.join(f'{v:.2f}' for v in speeds)} m/s)")
        if walked >= NEEDED:
            return {"run": str(run_dir), "env_steps": env_steps,
                    "minutes": seconds[env_steps] / 60.0 if env_steps in seconds else None,
                    "upper_bound": len(checked) == 1 and _pruned_before(run_dir, env_steps, seconds),
                    "checked": checked}
    return {"run": str(run_dir), "env_steps": None, "minutes": None, "upper_bound": False, "checked": checked}


def _pruned_before(run_dir, env_steps, seconds):
    """Whether the run saved a step checkpoint before ``env_steps`` and deleted it: its first is
    saved at the first round past ``run.checkpoint_interval`` (``seconds``: the metrics rows)."""
    interval = int(load_run_config(run_dir)["run"]["checkpoint_interval"])
    first = min((steps for steps in seconds if steps >= interval), default=env_steps)
    return first < env_steps


def walker_table(results):
    """The rows of ``time_to_walker`` as a Markdown table, with the mean over the runs that walk."""
    lines = ["| run | env steps to a walker | minutes of training |", "|---|---|---|"]
    for r in results:
        if r["env_steps"] is None:
            lines.append(f"| {r['run']} | none of {len(r['checked'])} checkpoints walks | - |")
            continue
        bound = "≤ " if r["upper_bound"] else ""
        minutes = "-" if r["minutes"] is None else f"{bound}{r['minutes']:.1f}"
        lines.append(f"| {r['run']} | {bound}{r['env_steps']:,} | {minutes} |")
    walked = [r for r in results if r["env_steps"] is not None]
    if len(walked) > 1:
        steps = np.array([r["env_steps"] for r in walked], float)
        minutes = np.array([r["minutes"] for r in walked if r["minutes"] is not None], float)
        lines.append(f"| mean of {len(walked)} | {steps.mean():,.0f} ± {steps.std():,.0f} | "
                     + (f"{minutes.mean():.1f} ± {minutes.std():.1f} |" if len(minutes) else "- |"))
    return "\n".join(lines)
