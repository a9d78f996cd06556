"""Sweeps: every combination of a grid of config values, times every seed, each a full training run.

``run_sweep("walk", ["ppo.learning_rate=1e-4,3e-4", "env.num_agents=8,16"], seeds=3)`` trains
2 x 2 combinations x 3 seeds = 12 trials, each an ordinary run folder (``edubiped evaluate``, ``plot``
and ``play`` work on it)::

    results/ID/<combination>/seed_<s>/    e.g. results/ID/learning_rate=0.0001__num_agents=8/seed_0/
    results/ID/trials.csv                 every trial: its status, env steps, attempts, last error
    results/ID/summary.csv, summary.md    per combination: mean and spread (max - min) over seeds
    results/ID/curves.png                 mean episode return against env steps per combination

A trial is any train config (``walk``, ``stand``, a multi-skill config, the toy env): the grid is a
list of ``--set`` overrides, checked by ``edubiped.config`` before anything trains. Trials run in
slices of ``slice_steps`` env steps (``edubiped.cluster``): here one after another, ``parallel`` side
by side, or as Ray tasks; after each slice the run folder here holds the trial's state (its
``trial.json`` the env steps landed). Running the same command again resumes: finished trials are
skipped, an interrupted or failed one continues from its last checkpoint.

The summary's *final return* of a seed is the mean of ``mean_return`` over its last ``FINAL_UPDATES``
updates in which episodes ended (one update's mean is noisy); *best* is the highest update's mean.
"""
import csv
import itertools
import json
import math
import re
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from edubiped import config as config_module
from edubiped.cluster.runners import make_runner
from edubiped.cluster.schedule import TrialPlan, run_trials
from edubiped.cluster.trial import SliceTask
from edubiped.files import atomic_write, atomic_write_text
from edubiped.progress import finish
from edubiped.rl.metrics import read_metrics
from edubiped.rl.runlock import RunLock
from edubiped.rl.runs import run_dir_path
from edubiped.cluster.trial import train_slice
from edubiped.experiments.experiment import config_to_resume
from edubiped.rl.training import make_env

FINAL_UPDATES = 5
TRIAL_FILE = "trial.json"


class SweepSummary(list):
    """The summary rows (one dict per combination), and ``given_up``: {trial: its last error}."""
    given_up = {}


def split_values(text):
    """``"1e-4,3e-4"`` -> ``["1e-4", "3e-4"]``; commas inside [...] or quotes stay (``[0.5,1.0],1.2``)."""
    values, depth, quote, current = [], 0, None, ""
    for char in text:
        if quote:
            quote = None if char == quote else quote
        elif char in "\"'":
            quote = char
        elif char == "[":
            depth += 1
        elif char == "]":
            depth -= 1
        elif char == "," and depth == 0:
            values.append(current.strip())
            current = ""
            continue
        current += char
    values.append(current.strip())
    return values


def parse_grid(specs):
    """``["ppo.gamma=0.99,0.995", ...]`` -> ``[("ppo.gamma", [0.99, 0.995]), ...]``, each value parsed
    as ``--set`` parses it. Raises ConfigError, in one line, for an empty grid, a spec without
    ``=`` or values, a key given twice, a value given twice or an unknown table or key ([env] keys are
    checked with the configuration, by the env they are for: the biped's, the toy's)."""
    if not specs:
        raise config_module.ConfigError("empty grid: give at least one --grid TABLE.KEY=V1,V2 "
                                        "(e.g. --grid ppo.learning_rate=1e-4,3e-4)")
    grid = []
    for spec in specs:
        key, _, raw = spec.partition("=")
        key = key.strip()
        raws = [value for value in split_values(raw)] if raw.strip() else []
        if not raws or any(value == "" for value in raws):
            raise config_module.ConfigError(f"--grid {spec!r}: expected TABLE.KEY=V1,V2,... with no empty value")
        table, name, _ = config_module.parse_override(f"{key}={raws[0]}")
        if table not in config_module.TABLES:
            raise config_module.ConfigError(f"--grid {spec!r}: unknown table {table!r}; valid tables: "
                                            f"{config_module.TABLE_NAMES}")
        if name not in config_module.TABLES[table] and table != "env":  # [env]: the env's own (the toy's differ)
            raise config_module.ConfigError(f"--grid {spec!r}: unknown key {table}.{name}; valid [{table}] keys: "
                                            f"{', '.join(config_module.TABLES[table])}")
        if f"{table}.{name}" == "run.seed":
            raise config_module.ConfigError("--grid run.seed: the seeds are --seeds S (0..S-1 for every combination)")
        if any(key == seen for seen, _ in grid):
            raise config_module.ConfigError(f"--grid {key} is given twice; give all its values in one --grid")
        values = [config_module.parse_override(f"{key}={value}")[2] for value in raws]
        if len({json.dumps(value) for value in values}) != len(values):
            raise config_module.ConfigError(f"--grid {spec!r}: a value is given twice")
        grid.append((f"{table}.{name}", values))
    return grid


def _value_text(value):
    """A value as it reads in a folder name: TOML's spelling, [a, b] as a_b, other characters as _."""
    if isinstance(value, (list, tuple)):
        return "_".join(_value_text(v) for v in value)
    text = config_module.toml_value(value) if not isinstance(value, str) else value
    return re.sub(r"[^A-Za-z0-9.+-]", "_", text) or "_"


def expand(grid):
    """Every combination of the grid, in order (the last key varies fastest): a list of dicts
    ``{"name": folder name, "values": {key: value}, "overrides": [--set strings]}``. A name is
    ``key=value`` pairs joined by ``__``, each key without its table unless two share a name."""
    short = [key.split(".")[1] for key, _ in grid]
    names = [key.split(".")[1] if short.count(key.split(".")[1]) == 1 else key.replace(".", "-") for key, _ in grid]
    combinations = []
    for values in itertools.product(*(values for _, values in grid)):
        name = "__".join(f"{label}={_value_text(value)}" for label, value in zip(names, values))
        overrides = [f"{key}={config_module.toml_value(value)}" for (key, _), value in zip(grid, values)]
        combinations.append({"name": name, "values": dict(zip((key for key, _ in grid), values)),
                             "overrides": overrides})
    seen = {}
    for combination in combinations:  # two values that read alike ("a b", "a_b") get a number
        seen[combination["name"]] = seen.get(combination["name"], 0) + 1
        if seen[combination["name"]] > 1:
            combination["name"] += f"__{seen[combination['name']]}"
    for combination in combinations:
        run_dir_path(".", combination["name"])  # a plain folder name, or a RunError
    return combinations


def _landed_steps(run_dir):
    """Env steps of the trial's last landed slice (its trial.json), 0 when none."""
    try:
        return int(json.loads((Path(run_dir) / TRIAL_FILE).read_text())["env_steps"])
    except (OSError, ValueError, KeyError):
        return 0


def _finished(run_dir):
    """Its last landed slice reached the trial's goal (trial.json)."""
    try:
        landed = json.loads((Path(run_dir) / TRIAL_FILE).read_text())
    except (OSError, ValueError):
        return False
    return landed.get("env_steps", 0) >= landed.get("goal", math.inf) and (Path(run_dir) / "metrics.csv").exists()


def run_sweep(config_name, grid_specs, seeds=3, steps=None, run_id=None, results_dir="results", overrides=(),
              slice_steps=250_000, ray_address=None, parallel=1, cpus_per_trial=1, retries=2, echo=print,
              progress=None, slice_function=None):
    """Train every combination x seed (module docstring); returns the summary rows (a ``SweepSummary``:
    its ``given_up`` names the trials given up, with their errors). ``steps``: env
    steps per trial (None: each combination's ``ppo.max_steps``). ``ray_address`` / ``parallel`` /
    ``cpus_per_trial``: where the trials run (``edubiped.cluster.runners.make_runner``); a failed slice
    is tried ``retries`` more times. ``progress`` (an ``edubiped.progress.Progress``) counts env steps.
    ``slice_function`` replaces ``edubiped.cluster.trial.train_slice`` (tests inject faults with it)."""
    grid = parse_grid(grid_specs)
    combinations = expand(grid)
    root = run_dir_path(results_dir, run_id or f"sweep_{Path(str(config_name)).stem}")
    base = [*overrides] + ([f"ppo.max_steps={steps}"] if steps is not None else [])
    configs = {}
    for combination in combinations:  # every configuration checked before anything trains
        for seed in range(seeds):
            config = config_module.load_config(config_name, [*base, *combination["overrides"], f"run.seed={seed}"])
            configs[combination["name"], seed] = config
        if config["run"]["env"] != "biped":  # the biped's [env] keys are checked above; another env checks its own
            make_env(config, seed=0, num_agents=1).close()
    noted = set()

    def plan(combination, seed):
        run_dir = root / combination["name"] / f"seed_{seed}"
        goal = configs[combination["name"], seed]["ppo"]["max_steps"]
        points = list(range(slice_steps, goal, slice_steps)) + [goal]
        landed = _landed_steps(run_dir)

        def make_task(point):
            config = configs[combination["name"], seed]
            if (run_dir / "checkpoints" / "latest.pt").exists():  # resumes with its own config.toml
                config = config_to_resume(run_dir, config, echo if run_dir not in noted else None)
                noted.add(run_dir)
            return SliceTask(f"{combination['name']}/seed_{seed}", config, point)

        trial = TrialPlan(f"{combination['name']}/seed_{seed}", run_dir, [p for p in points if p > landed], make_task)
        trial.goal, trial.combination, trial.seed = goal, combination, seed
        return trial

    plans = [plan(combination, seed) for combination in combinations for seed in range(seeds)]
    total = sum(trial.goal for trial in plans)
    done_steps = {trial.key: min(_landed_steps(trial.run_dir), trial.goal) for trial in plans}
    finished = sum(not trial.points for trial in plans)
    if progress is not None:
        echo = progress.write
        progress.start(total=total, done=sum(done_steps.values()))
    runner = make_runner(ray_address, parallel, cpus_per_trial)  # after the checks: Ray may take a while
    keys = ", ".join(f"{key} ({len(values)})" for key, values in grid)
    echo(f"sweep {config_name}: {len(combinations)} combinations of {keys} x {seeds} seeds = {len(plans)} trials "
         f"into {root}/ ({finished} finished already), on {runner.where}")

    def landed(trial, point, outcome):
        nonlocal finished
        atomic_write_text(trial.run_dir / TRIAL_FILE, json.dumps(
            {"env_steps": outcome["env_steps"], "goal": trial.goal, "host": outcome.get("host"),
             "overrides": trial.combination["overrides"], "seed": trial.seed}) + "\n")
        done_steps[trial.key] = min(outcome["env_steps"], trial.goal)
        finished += not trial.points
        rows = [row for row in read_metrics(trial.run_dir) if math.isfinite(row.get("mean_return", math.nan))]
        ret = f"return {rows[-1]['mean_return']:.2f}" if rows else "no episode ended yet"
        line = (f"[{finished}/{len(plans)} trials done] {trial.key} at {outcome['env_steps']:,} steps: {ret}"
                f"{' (on ' + outcome['host'] + ')' if outcome.get('host') and ray_address is not None else ''}")
        if progress is not None:
            progress.update(sum(done_steps.values()), line)
        else:
            echo(line)

    with ExitStack() as locks:
        for trial in plans:  # every run folder held for the whole sweep
            locks.enter_context(RunLock(trial.run_dir, echo=echo, command=f"edubiped sweep {config_name}"))
        try:
            given_up = run_trials(plans, runner, retries=retries, on_landed=landed, echo=echo,
                                  slice_function=slice_function or train_slice)
        finally:
            runner.close()
            _write_trials(root, plans, grid)
    rows = SweepSummary(summarise(root, combinations, grid, seeds))
    rows.given_up = given_up
    lines = [f"done: {root}/summary.md (summary.csv, trials.csv, curves.png beside it)", *summary_table(rows, grid)]
    lines += [f"given up: {key}: {error}; run the same command to try it again" for key, error in given_up.items()]
    finish(lines, progress, echo)
    return rows


def _write_trials(root, plans, grid):
    """trials.csv: every trial, its status (done, failed, to do), env steps landed, attempts, error."""
    rows = []
    for trial in plans:
        status = "done" if not trial.points else "failed" if trial.error else "to do"
        rows.append({"trial": trial.key, "combination": trial.combination["name"], "seed": trial.seed,
                     **{key: json.dumps(value) for key, value in trial.combination["values"].items()},
                     "status": status, "env_steps": _landed_steps(trial.run_dir), "goal": trial.goal,
                     "attempts": trial.attempts, "error": trial.error or ""})
    root.mkdir(parents=True, exist_ok=True)
    _write_csv(root / "trials.csv", rows)


def _write_csv(path, rows):
    import io

    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, text.getvalue())


def _seed_figures(rows):
    """A seed's final return (mean over its last FINAL_UPDATES updates with episodes), best return,
    final mean episode length, mean steps/s and training time (s)."""
    finite = [row for row in rows if math.isfinite(row.get("mean_return", math.nan))]
    last = finite[-FINAL_UPDATES:]
    return {"env_steps": rows[-1]["env_steps"],
            "final_return": float(np.mean([row["mean_return"] for row in last])) if last else math.nan,
            "best_return": max((row["mean_return"] for row in finite), default=math.nan),
            "final_length": float(np.mean([row["mean_length"] for row in last])) if last else math.nan,
            "steps_per_second": float(np.mean([row["steps_per_second"] for row in rows])),
            "wall_seconds": float(rows[-1].get("wall_seconds", math.nan))}


def summarise(root, combinations, grid, seeds):
    """summary.csv, summary.md and curves.png over the finished trials of every combination (a trial
    still to do, or given up, is left out until it finishes)."""
    rows, curves = [], {}
    for combination in combinations:
        per_seed = []
        for seed in range(seeds):
            run_dir = root / combination["name"] / f"seed_{seed}"
            if _finished(run_dir):
                per_seed.append(read_metrics(run_dir))
        per_seed = [metrics for metrics in per_seed if metrics]
        if not per_seed:
            continue
        curves[combination["name"]] = per_seed
        figures = [_seed_figures(metrics) for metrics in per_seed]
        row = {"combination": combination["name"],
               **{key: json.dumps(value) for key, value in combination["values"].items()},
               "seeds": len(per_seed), "env_steps": min(f["env_steps"] for f in figures)}
        for key in ("final_return", "best_return", "final_length", "steps_per_second", "wall_seconds"):
            values = [f[key] for f in figures if math.isfinite(f[key])]
            row[f"{key}_mean"] = float(np.mean(values)) if values else math.nan
            row[f"{key}_spread"] = float(np.ptp(values)) if values else math.nan
        rows.append(row)
    if rows:
        _write_csv(root / "summary.csv", rows)
        atomic_write_text(root / "summary.md", "\n".join(summary_table(rows, grid)) + "\n")
        _plot_curves(root / "curves.png", curves)
    return rows


def summary_table(rows, grid):
    """The summary as Markdown lines: mean ± spread (max - min) over seeds."""
    def pm(row, key, digits):
        mean, spread = row[f"{key}_mean"], row[f"{key}_spread"]
        return "n/a" if not math.isfinite(mean) else f"{mean:.{digits}f} ± {spread:.{digits}f}"

    keys = [key for key, _ in grid]
    lines = [f"Mean ± spread (max - min) over seeds; final return = mean over each seed's last {FINAL_UPDATES} "
             "updates in which episodes ended.", "",
             "| " + " | ".join(keys) + " | seeds | env steps | final return | best return | final episode length "
             "| steps/s | training time (s) |", "|" + "---|" * (len(keys) + 7)]
    for row in rows:
        lines.append("| " + " | ".join(row[key] for key in keys) + f" | {row['seeds']} | {row['env_steps']:,} | "
                     f"{pm(row, 'final_return', 2)} | {pm(row, 'best_return', 2)} | {pm(row, 'final_length', 0)} | "
                     f"{pm(row, 'steps_per_second', 0)} | {pm(row, 'wall_seconds', 1)} |")
    return lines


def _plot_curves(path, curves):
    """Mean episode return against env steps, the mean over seeds with a band from min to max."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, per_seed in curves.items():
        n = min(len(metrics) for metrics in per_seed)
        xs = np.array([row["env_steps"] for row in per_seed[0][:n]])
        ys = np.array([[row["mean_return"] for row in metrics[:n]] for metrics in per_seed], dtype=float)
        with np.errstate(all="ignore"):
            mean = np.nanmean(ys, axis=0) if np.isfinite(ys).any() else ys[0]
            low, high = np.nanmin(ys, axis=0), np.nanmax(ys, axis=0)
        line, = ax.plot(xs, mean, lw=2, label=f"{name} ({len(per_seed)} seeds)")
        ax.fill_between(xs, low, high, color=line.get_color(), alpha=0.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean episode return")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
