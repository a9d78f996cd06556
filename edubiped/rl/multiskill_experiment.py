"""``edubiped experiment multiskill``: does one policy per skill beat one policy with a switched reward?

The seed paper (§5.5, §8) claims it; this measures it, and answers its open question (§7): should a
switch wait for a foot event? Arms, all from ``edubiped/configs/multiskill.toml``, same seeds and budget:

- ``two_policies``: (a) a policy per skill, the heuristic input per agent;
- ``switched_reward``: (b) the baseline, one policy that sees the target speed, the reward switched;
- ``timed_switch``: (c) = (a) with each switch waiting for a left-foot touchdown (time-out 1 s);
- ``global_input``: (d) = (a) with one input for all agents (they switch together).

Like the curriculum experiment (``edubiped.rl.experiment``): a slice of ``eval_every`` env steps at a
time, round-robin over seeds and arms, each run an ordinary multi-skill run folder
``results/ID/<arm>/seed_<s>/``; after each slice an unassisted evaluation under the same heuristic
switching (``multiskill.evaluate_switching``: a switch every 2-4 s, 60 s episodes, 10 per seed) is a
row of its ``eval.csv``; running the command again resumes. ``summary.md``, ``summary.csv`` and
``curves.png`` compare the arms: falls per 100 switches, speed-tracking error per skill, time to
settle after a switch (speed within 0.1 m/s of the new target).
"""
import time
from pathlib import Path

import numpy as np

from edubiped import config as config_module
from edubiped.files import atomic_write_text
from edubiped.rl.experiment import _read_rows, _write_rows, plot_arm_curves, plus_minus
from edubiped.rl.metrics import read_metrics
from edubiped.rl.multiskill import evaluate_switching, train_multiskill_run
from edubiped.rl.runlock import RunLock
from edubiped.rl.training import load_run_config, prepare_run_dir

ARMS = {
    "two_policies": [],
    "switched_reward": ['multiskill.policy="shared"'],
    "timed_switch": ['multiskill.switch_at="left_touchdown"'],
    "global_input": ['multiskill.input_scope="global"'],
}
SKILLS = ("stand", "walk")
EVAL_COLUMNS = ("env_steps", "episodes", "switches", "falls", "falls_per_100_switches", "settle_seconds",
                "settled_fraction", "timed_out_switches", *(f"{skill}/speed_error" for skill in SKILLS),
                "wall_seconds")
SUMMARY_KEYS = ("falls_per_100_switches", *(f"{skill}/speed_error" for skill in SKILLS), "settle_seconds",
                "settled_fraction")


def run_multiskill_experiment(name, spec, steps, seeds, run_id=None, results_dir="results", eval_every=250_000,
                              eval_episodes=10, eval_seconds=60.0, echo=print, extra_overrides=(), progress=None,
                              **unused):
    """Train and evaluate every arm and seed (module docstring); returns the summary rows."""
    root = Path(results_dir) / (run_id or name)
    points = list(range(eval_every, steps, eval_every)) + [steps]
    trials = [(arm, seed) for seed in range(seeds) for arm in spec["arms"]]
    started, slices_done, trained, total = time.perf_counter(), 0, 0, len(points) * len(trials)
    if progress is not None:
        echo = progress.write
        progress.start(total=total)
    echo(f"experiment {name}: {len(spec['arms'])} arms x {seeds} seeds, {steps:,} env steps each, evaluated "
         f"unassisted under switching every {eval_every:,} steps ({eval_episodes} episodes of {eval_seconds:g} s) "
         f"into {root}/")
    summary = []
    for point in points:
        for arm, seed in trials:
            run_dir = root / arm / f"seed_{seed}"
            evals = _read_rows(run_dir / "eval.csv")
            if any(int(row["env_steps"]) >= point for row in evals):
                slices_done += 1
                continue
            overrides = [*spec["arms"][arm], *extra_overrides, f"run.seed={seed}", f"ppo.max_steps={steps}"]
            config = config_module.load_config(spec["config"], overrides)
            with RunLock(run_dir, echo=echo, command=f"edubiped experiment {name}"):
                resume = (run_dir / "checkpoints" / "latest.pt").exists()
                if resume:  # a run continues with its own config; only the budget may grow
                    config = load_run_config(run_dir)
                    config["ppo"]["max_steps"] = steps
                else:
                    prepare_run_dir(run_dir.parent, run_dir.name, force=True)
                trainer = train_multiskill_run(config, run_dir, resume=resume, echo=lambda line: None,
                                               stop_at_env_steps=point)
                if trainer.interrupted:
                    raise KeyboardInterrupt
                result = evaluate_switching(run_dir, episodes=eval_episodes, seconds=eval_seconds)
                result.update(env_steps=trainer.env_steps, wall_seconds=read_metrics(run_dir)[-1]["wall_seconds"])
                _write_rows(run_dir / "eval.csv", evals + [result], EVAL_COLUMNS)
            slices_done += 1
            trained += 1
            line = (f"[{slices_done}/{total}] {arm} seed {seed} at {trainer.env_steps:,} steps: "
                    f"{result['falls']} falls in {result['switches']} switches, speed error stand "
                    f"{result['stand/speed_error']:.2f} walk {result['walk/speed_error']:.2f} m/s, settles in "
                    f"{result['settle_seconds']:.2f} s")
            if progress is not None:
                progress.update(slices_done, line)
            else:
                elapsed = time.perf_counter() - started
                echo(f"{line} (about {elapsed / trained * (total - slices_done) / 60:.0f} min left)")
        summary = summarise(root, spec, seeds, eval_episodes, eval_seconds)
    lines = [f"done: {root}/summary.md (curves.png beside it)"]
    if progress is not None:
        progress.close(lines)
    else:
        echo(lines[0])
    return summary


def summarise(root, spec, seeds, eval_episodes, eval_seconds):
    """summary.csv, summary.md and curves.png: per arm the last evaluation, mean ± spread over seeds."""
    rows, curves = [], {}
    for arm in spec["arms"]:
        per_seed = [evals for evals in (_read_rows(root / arm / f"seed_{s}" / "eval.csv") for s in range(seeds))
                    if evals]
        if not per_seed:
            continue
        curves[arm] = per_seed
        last = [evals[-1] for evals in per_seed]
        row = {"arm": arm, "seeds": len(per_seed), "env_steps": min(r["env_steps"] for r in last)}
        for key in SUMMARY_KEYS:
            values = np.array([r[key] for r in last], float)
            finite = values[np.isfinite(values)]
            row[f"{key}_mean"] = float(finite.mean()) if len(finite) else float("nan")
            row[f"{key}_spread"] = float(np.ptp(finite)) if len(finite) else float("nan")
        rows.append(row)
    if rows:
        _write_rows(root / "summary.csv", rows, list(rows[0]))
        atomic_write_text(root / "summary.md", summary_table(rows, eval_episodes, eval_seconds))
        _plot(root / "curves.png", curves)
    return rows


def summary_table(rows, eval_episodes, eval_seconds):
    pm = plus_minus

    lines = [f"Unassisted, deterministic, under heuristic switching (a switch every 2-4 s), {eval_episodes} "
             f"agents x {eval_seconds:g} s per seed. Mean ± spread (max - min) over seeds of the last evaluation.",
             "", "| arm | seeds | env steps | falls per 100 switches | speed error stand (m/s) "
             "| speed error walk (m/s) | settle time (s) | switches settled |", "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['arm']} | {row['seeds']} | {row['env_steps'] / 1e6:.2f}M | "
                     f"{pm(row, 'falls_per_100_switches', 1)} | {pm(row, 'stand/speed_error', 2)} | "
                     f"{pm(row, 'walk/speed_error', 2)} | {pm(row, 'settle_seconds', 2)} | "
                     f"{pm(row, 'settled_fraction', 2)} |")
    return "\n".join(lines) + "\n"


def _plot(path, curves):
    plot_arm_curves(path, curves, (("falls_per_100_switches", "falls per 100 switches"),
                                   ("walk/speed_error", "walk speed error (m/s)"),
                                   ("settle_seconds", "time to settle after a switch (s)")))
