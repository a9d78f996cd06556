"""Experiments: the same training in several arms and seeds, evaluated unassisted as it goes.

``run_experiment(name, ...)`` trains every (arm, seed) of an experiment into
``results/ID/<arm>/seed_<s>/`` (each an ordinary run folder: ``edubiped evaluate`` and ``plot`` work
on it), a slice of ``eval_every`` env steps at a time, round-robin over seeds and arms, so that every
arm's curve grows together and an interrupted experiment loses at most one slice. After each slice
the policy is evaluated **unassisted** (``evaluate_unassisted``: deterministic actions, fresh seeds,
episodes of ``eval_seconds``), one row in the run's ``eval.csv``. Running the same command again
resumes: finished slices are skipped, an interrupted one continues from its last checkpoint.

At the end (and after every round) ``summary.csv``, ``summary.md`` and ``curves.png`` in ``results/ID/``
compare the arms: per arm, mean ± spread over seeds of the steps until the unassisted policy first
*walks*: ``survive_fraction`` of its evaluation episodes reach the time limit without a fall, at a
mean forward speed within ±20% of the target (standing still for 20 s does not count); and the final
time alive, forward speed, falls and sideways drift.
"""
import csv
import importlib
import math
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from edubiped import config as config_module
from edubiped.cluster.runners import make_runner
from edubiped.cluster.schedule import TrialPlan, run_trials
from edubiped.cluster.trial import SliceTask
from edubiped.files import atomic_write_text
from edubiped.progress import finish
from edubiped.rl.checkpoints import load_policy
from edubiped.rl.evaluation import run_episodes, unassisted_env
from edubiped.rl.metrics import read_metrics
from edubiped.rl.runlock import RunLock
from edubiped.rl.runs import load_run_config
from edubiped.rl.checkpoints import find_checkpoint
from edubiped.rl.multiskill import check_multiskill, is_multiskill, policy_names
from edubiped.files import atomic_write

#: Each experiment: the shipped config it trains, its arms {arm: [--set overrides]} (or the dotted
#: path of such a table; an arm that trains another shipped config is {"config": NAME, "set": [...]}),
#: and the module that evaluates a slice and summarises the arms: its ``evaluate_slice``,
#: ``landed_line``, ``summarise`` and ``headline`` (this module's for curriculum).
EXPERIMENTS = {
    "curriculum": {"config": "walk", "arms": {"curriculum": [], "no_curriculum": ["curriculum.enabled=false"]},
                   "module": "edubiped.experiments.experiment"},
    # stand and walk: two policies against one with a switched reward, evaluated under switching
    "multiskill": {"config": "multiskill", "arms": "edubiped.experiments.multiskill_experiment:ARMS", "eval_episodes": 10,
                   "eval_seconds": 60.0, "module": "edubiped.experiments.multiskill_experiment"},
}
EVAL_COLUMNS = ("env_steps", "episodes", "survived", "falls", "mean_time_alive", "mean_forward_speed",
                "target_velocity", "mean_abs_drift", "wall_seconds",
                "pelvis_height_ratio", "flight_fraction", "strides_per_second")  # the gait (edubiped.biped.gait)
SPEED_TOLERANCE = 0.2  # "walks": survives, and the mean forward speed is within 20% of the target


def evaluate_unassisted(run_dir, episodes=5, seconds=20.0, seed=10_000):
    """One episode per agent, ``episodes`` agents, of at most ``seconds`` s, without any assistance,
    deterministic actions from ``checkpoints/latest.pt`` (``edubiped.rl.evaluation.run_episodes``).
    Returns a dict: survived (episodes that reached the limit without a fall), falls, mean time alive
    (s), mean forward speed (displacement along +x over time alive, m/s), mean sideways drift off the
    path at the end (m) and three gait figures of ``edubiped.biped.gait`` (pelvis height ratio, flight
    fraction, touchdowns per second per foot, NaN when every episode fell within its first second)."""
    config = load_run_config(run_dir)
    env_table = {k: v for k, v in config["env"].items() if k not in ("skill", "num_agents")}
    env = unassisted_env(config["env"]["skill"], episodes, seconds, config=env_table)
    policy = load_policy(run_dir, "latest")
    records, _, figures = run_episodes(env, lambda obs: policy.act(obs, deterministic=True), seed, gait=True)
    env.close()
    fell, time_alive = records["fell"], records["time_alive"]
    return {"episodes": episodes, "survived": int(np.sum(~fell & (time_alive >= seconds - 1e-6))),
            "pelvis_height_ratio": figures["pelvis_height_ratio"], "flight_fraction": figures["flight_fraction"],
            "strides_per_second": 0.5 * (figures["strides_per_second_left"] + figures["strides_per_second_right"]),
            "falls": int(fell.sum()), "mean_time_alive": float(time_alive.mean()),
            "mean_forward_speed": float(np.mean(records["forward_speed"])),
            "target_velocity": float(np.mean(records["target_velocity"])),
            "mean_abs_drift": float(np.mean(records["drift"]))}


def evaluate_slice(run_dir, env_steps, episodes=5, seconds=20.0):
    """After a slice (``edubiped.cluster.trial.SliceTask.after``): evaluate unassisted, append the row
    to the run's ``eval.csv`` (with the env steps and the run's own training time so far, across
    resumes, from ``metrics.csv``) and return it."""
    result = evaluate_unassisted(run_dir, episodes, seconds)
    result.update(env_steps=env_steps, wall_seconds=read_metrics(run_dir)[-1]["wall_seconds"])
    write_rows(Path(run_dir) / "eval.csv", read_rows(Path(run_dir) / "eval.csv") + [result], EVAL_COLUMNS)
    return result


def read_rows(path):
    if not Path(path).exists():
        return []
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def write_rows(path, rows, columns):
    def cell(row, column):  # a column an older file lacks is NaN
        value = row.get(column, math.nan)
        if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
            return str(int(value))  # counts read back as floats: 1003520, not 1.00352e+06 (.6g rounds 7 digits)
        return f"{value:.6g}" if isinstance(value, float) else str(value)

    lines = [",".join(columns)] + [",".join(cell(row, c) for c in columns) for row in rows]
    atomic_write_text(path, "\n".join(lines) + "\n")


def arm_config(spec, arm):
    """(shipped config, [overrides]) of an experiment's ``arm``: the experiment's config and the
    arm's overrides, or the config the arm names."""
    arm_spec = spec["arms"][arm]
    if isinstance(arm_spec, dict):
        return arm_spec["config"], list(arm_spec.get("set", ()))
    return spec["config"], list(arm_spec)


def run_experiment(name, steps=3_000_000, seeds=3, run_id=None, results_dir="results", eval_every=250_000,
                   eval_episodes=None, eval_seconds=None, survive_fraction=0.8, echo=print, extra_overrides=(),
                   progress=None, ray_address=None, parallel=1, cpus_per_trial=1, retries=2, initialize_from=(),
                   arms=None):
    """Train and evaluate every arm and seed of experiment ``name`` (module docstring); returns the
    summary rows. Resumes what an earlier call with the same arguments left. ``progress`` (an
    ``edubiped.progress.Progress``, optional) counts the slices and says how long is left; without it
    each slice's line goes to ``echo``. Where the slices run (``edubiped.cluster.runners.make_runner``):
    here one after another (default), ``parallel`` side by side, or Ray tasks at ``ray_address``
    ("" = Ray's default) of ``cpus_per_trial`` CPUs each; a failed slice is tried ``retries`` more times.
    ``initialize_from``: trained weights every arm starts from (``initial_checkpoints``). ``arms``:
    the names of the arms to train (default: all); the summary shows every arm trained so far."""
    if name not in EXPERIMENTS:
        raise config_module.ConfigError(f"unknown experiment {name!r}; valid: {', '.join(EXPERIMENTS)}")
    spec = dict(EXPERIMENTS[name])
    if isinstance(spec["arms"], str):  # named by path: imported only when that experiment runs
        spec["arms"] = _named(spec["arms"])
    report = importlib.import_module(spec["module"])
    eval_episodes = eval_episodes or spec.get("eval_episodes", 5)  # None: the experiment's own
    eval_seconds = eval_seconds or spec.get("eval_seconds", 20.0)
    root = Path(results_dir) / (run_id or name)
    chosen = list(spec["arms"]) if not arms else list(dict.fromkeys(arms))
    unknown = [arm for arm in chosen if arm not in spec["arms"]]
    if unknown:
        raise config_module.ConfigError(f"experiment {name} has no arm {', '.join(map(repr, unknown))}; valid: "
                                        f"{', '.join(spec['arms'])}")
    points = list(range(eval_every, steps, eval_every)) + [steps]
    trials = [(arm, seed) for seed in range(seeds) for arm in chosen]

    def config_of(arm, seed):
        config_name, overrides = arm_config(spec, arm)
        return config_module.load_config(config_name, [*overrides, *extra_overrides, f"run.seed={seed}",
                                                       f"ppo.max_steps={steps}"])

    # every arm's configuration checked before anything trains (a ConfigError; seeds differ only in run.seed)
    arm_configs = {arm: config_of(arm, 0) for arm in chosen}
    initial = initial_checkpoints(arm_configs, initialize_from, results_dir)
    noted = set()  # runs whose resume with their own config was reported

    def plan(arm, seed):
        run_dir = root / arm / f"seed_{seed}"
        evals = read_rows(run_dir / "eval.csv")

        def make_task(point):
            config = config_of(arm, seed)
            fresh = not (run_dir / "checkpoints" / "latest.pt").exists()
            if not fresh:
                config = config_to_resume(run_dir, config, echo if run_dir not in noted else None)
                noted.add(run_dir)
            return SliceTask(f"{arm}/seed_{seed}", config, point, after=(
                f"{spec['module']}:evaluate_slice", {"episodes": eval_episodes, "seconds": eval_seconds}),
                initialize_from={policy: path.read_bytes() for policy, path in initial[arm].items()} if fresh else None)

        left = [point for point in points if not any(int(row["env_steps"]) >= point for row in evals)]
        return TrialPlan(f"{arm}/seed_{seed}", run_dir, left, make_task)

    plans = [plan(arm, seed) for arm, seed in trials]
    slices_total = len(points) * len(trials)
    started, trained = time.perf_counter(), 0
    slices_done = slices_total - sum(len(p.points) for p in plans)
    if progress is not None:
        echo = progress.write
        progress.start(total=slices_total, done=slices_done)
    runner = make_runner(ray_address, parallel, cpus_per_trial)  # after the checks: Ray may take a while
    echo(f"experiment {name}: {len(chosen)} arms x {seeds} seeds, {steps:,} env steps each, "
         f"unassisted evaluation every {eval_every:,} steps ({eval_episodes} episodes of {eval_seconds:g} s) "
         f"into {root}/, on {runner.where}")
    for arm, seed in trials:  # a trial that has a checkpoint resumes from it, whatever --initialize-from says
        if not (root / arm / f"seed_{seed}" / "checkpoints" / "latest.pt").exists():
            for policy, path in initial[arm].items():
                echo(f"  {arm} seed {seed}: {('the ' + policy + ' policy') if policy else 'the policy'} starts from {path}")

    def summarise():
        return report.summarise(root, spec, seeds, eval_episodes, eval_seconds, survive_fraction=survive_fraction)

    def landed(trial, point, outcome):
        nonlocal slices_done, trained
        slices_done += 1
        trained += 1
        line = (f"[{slices_done}/{slices_total}] {trial.key.replace('/seed_', ' seed ')} at {outcome['env_steps']:,} "
                f"steps: {report.landed_line(outcome['after'], eval_episodes, eval_seconds)}")
        if progress is not None:
            progress.update(slices_done, line)
        else:
            elapsed = time.perf_counter() - started
            echo(f"{line} (about {elapsed / trained * (slices_total - slices_done) / 60:.0f} min left)")
        if slices_done % len(trials) == 0:  # after every round
            summarise()

    with ExitStack() as locks:
        for trial in plans:  # every run folder held for the whole experiment
            locks.enter_context(RunLock(trial.run_dir, echo=echo, command=f"edubiped experiment {name}"))
        try:
            given_up = run_trials(plans, runner, retries=retries, on_landed=landed, echo=echo)
        finally:
            runner.close()
    summary = summarise()
    lines = [f"done: {root}/summary.md (curves.png beside it)", *report.headline(summary, eval_episodes, eval_seconds)]
    lines += [f"  given up: {key}: {error}; run the same command to try it again" for key, error in given_up.items()]
    finish(lines, progress, echo)
    return summary


def _named(dotted):
    """The object ``"package.module:attribute"`` names."""
    module, attribute = dotted.split(":")
    return getattr(importlib.import_module(module), attribute)


def initial_checkpoints(arm_configs, sources, results_dir="results"):
    """Which trained weights each arm starts from: {arm: {policy: checkpoint path}}. ``sources``
    (``--initialize-from``): for a single-skill experiment one RUN (a run folder or ``.pt``), the
    start of every arm; for a multi-skill one ``POLICY=RUN`` entries, each the start of that policy
    in every arm that has it (e.g. ``walk=results/walk-6M``, ``shared=results/walk-6M`` for the
    baseline's one policy; a policy without an entry starts afresh). ConfigError in one line for an
    entry no arm can take."""
    sources = [str(text) for text in sources]
    names = {arm: (policy_names(check_multiskill(config)) if is_multiskill(config) else ("",))
             for arm, config in arm_configs.items()}
    every = sorted({name for arm_names in names.values() for name in arm_names})
    initial = {arm: {} for arm in arm_configs}
    if every == [""]:  # single-skill arms: one run for all
        if len(sources) > 1 or any("=" in text and not Path(text).exists() for text in sources):
            raise config_module.ConfigError(f"--initialize-from: this experiment's arms train one policy; give one "
                                            f"RUN (a run folder or .pt), not {', '.join(map(repr, sources))}")
        if sources:
            path = find_checkpoint(sources[0], "latest", results_dir)
            initial = {arm: {"": path} for arm in arm_configs}
        return initial
    for text in sources:
        name, sep, source = text.partition("=")
        if not sep or not source or name not in every:
            raise config_module.ConfigError(f"--initialize-from {text!r}: expected POLICY=RUN with POLICY one of "
                                            f"{', '.join(every)} (the policies of this experiment's arms)")
        path = find_checkpoint(source, "latest", results_dir)
        for arm in arm_configs:
            if name in names[arm]:
                initial[arm][name] = path
    return initial


def config_to_resume(run_dir, config, echo=None):
    """A run resumes with the configuration it started with (its ``config.toml``), so that an edit
    of a shipped config between two slices cannot change an experiment half-way; only ``ppo.max_steps``
    (a longer ``--steps`` extends the runs) and ``run.threads`` (the share of the cores where the slice
    runs now: a Ray task's, or all of them here) follow the command. ``echo`` (when given) says which keys
    of the shipped config now differ."""
    own = load_run_config(run_dir)
    own["ppo"]["max_steps"] = config["ppo"]["max_steps"]
    own["run"]["threads"] = config["run"]["threads"]
    differ = sorted(f"{section}.{key}" for section in config for key in set(config[section]) | set(own.get(section, {}))
                    if own.get(section, {}).get(key) != config[section].get(key))
    if differ and echo is not None:
        echo(f"note: {run_dir} continues with its own config.toml ({', '.join(differ)} differ from the command's)")
    return own


def _walks(row, survive_fraction):
    """Survives (``survive_fraction`` of the episodes) at a speed within ±SPEED_TOLERANCE of the target."""
    target = row["target_velocity"]
    on_speed = abs(row["mean_forward_speed"] - target) <= SPEED_TOLERANCE * max(abs(target), 1e-9) if target \
        else abs(row["mean_forward_speed"]) < 0.1
    return row["survived"] >= survive_fraction * row["episodes"] and on_speed


def landed_line(result, eval_episodes, eval_seconds):
    """What a slice's unassisted evaluation found, for its progress line."""
    return (f"unassisted {result['survived']}/{eval_episodes} survive {eval_seconds:g} s, time alive "
            f"{result['mean_time_alive']:.1f} s, speed {result['mean_forward_speed']:.2f} m/s")


def headline(summary, eval_episodes, eval_seconds):
    """The closing lines: per arm, how many seeds walk alone and the last evaluation."""
    return [f"  {row['arm']}: {row['seeds_walking']}/{row['seeds']} seeds walk unassisted; at "
            f"{row['env_steps'] / 1e6:.2f}M steps {row['final_survived_mean']:.1f}/{eval_episodes} survive "
            f"{eval_seconds:g} s at {row['final_mean_forward_speed_mean']:.2f} m/s" for row in summary]


def summarise(root, spec, seeds, eval_episodes, eval_seconds, survive_fraction=0.8):
    """summary.csv, summary.md and curves.png for the arms of an experiment folder."""
    rows, curves = [], {}
    for arm in spec["arms"]:
        per_seed = [read_rows(root / arm / f"seed_{seed}" / "eval.csv") for seed in range(seeds)]
        per_seed = [evals for evals in per_seed if evals]
        if not per_seed:
            continue
        curves[arm] = per_seed
        first = [next((row["env_steps"] for row in evals if _walks(row, survive_fraction)), math.nan)
                 for evals in per_seed]
        last = [evals[-1] for evals in per_seed]
        reached = [x for x in first if math.isfinite(x)]
        rows.append({
            "arm": arm, "seeds": len(per_seed), "env_steps": min(row["env_steps"] for row in last),
            "seeds_walking": len(reached),
            "steps_to_walk_mean": float(np.mean(reached)) if reached else math.nan,
            "steps_to_walk_spread": float(np.ptp(reached)) if reached else math.nan,
            **{f"final_{key}_{stat}": float(fn([row[key] for row in last]))
               for key in ("survived", "falls", "mean_time_alive", "mean_forward_speed", "mean_abs_drift")
               for stat, fn in (("mean", np.mean), ("spread", np.ptp))},
        })
    if rows:
        write_rows(root / "summary.csv", rows, list(rows[0]))
        atomic_write_text(root / "summary.md", summary_table(rows, eval_episodes, survive_fraction) + "\n"
                          + evaluations_table(root, spec, seeds) + "\n" + lesson_changes(root, spec, seeds))
        _plot_curves(root / "curves.png", curves)
    return rows


def plus_minus(row, key, digits):
    """``row[key_mean] ± row[key_spread]`` with ``digits`` decimals (a summary row's mean and spread)."""
    return f"{row[key + '_mean']:.{digits}f} ± {row[key + '_spread']:.{digits}f}"


def summary_table(rows, eval_episodes, survive_fraction):
    """The summary as a Markdown table (mean ± spread over seeds; spread = max - min)."""
    pm = plus_minus

    lines = [f"Unassisted evaluation, {eval_episodes} deterministic episodes per seed; \"walks\" = at least "
             f"{survive_fraction:.0%} of them reach the time limit without a fall, at a mean forward speed within "
             f"±{SPEED_TOLERANCE:.0%} of the target. Mean ± spread (max - min) over seeds.",
             "", "| arm | seeds | env steps | seeds that walk | steps until it first walks | survived | falls "
             "| time alive (s) | forward speed (m/s) | drift (m) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        first = "not yet" if not row["seeds_walking"] else \
            f"{row['steps_to_walk_mean'] / 1e6:.2f}M ± {row['steps_to_walk_spread'] / 1e6:.2f}M"
        lines.append(f"| {row['arm']} | {row['seeds']} | {row['env_steps'] / 1e6:.2f}M | {row['seeds_walking']} | "
                     f"{first} | {pm(row, 'final_survived', 1)} | {pm(row, 'final_falls', 1)} | "
                     f"{pm(row, 'final_mean_time_alive', 1)} | {pm(row, 'final_mean_forward_speed', 2)} | "
                     f"{pm(row, 'final_mean_abs_drift', 2)} |")
    return "\n".join(lines) + "\n"


def evaluations_table(root, spec, seeds):
    """Every unassisted evaluation of every arm and seed, as a Markdown table."""
    lines = ["Every evaluation:", "", "| arm | seed | env steps | survived | time alive (s) | forward speed (m/s) "
             "| drift (m) | touchdowns/s per foot |", "|---|---|---|---|---|---|---|---|"]
    for arm in spec["arms"]:
        for seed in range(seeds):
            for row in read_rows(root / arm / f"seed_{seed}" / "eval.csv"):
                lines.append(f"| {arm} | {seed} | {row['env_steps'] / 1e6:.2f}M | {row['survived']:.0f}/"
                             f"{row['episodes']:.0f} | {row['mean_time_alive']:.1f} | {row['mean_forward_speed']:.2f} "
                             f"| {row['mean_abs_drift']:.2f} | {row.get('strides_per_second', math.nan):.1f} |")
    return "\n".join(lines) + "\n"


def lesson_changes(root, spec, seeds):
    """Each run's lesson changes (its ``curriculum.csv``: env step, lesson, the scale now in force,
    the progress and return behind the change), as a Markdown list."""
    lines = ["Lesson changes (env step: lesson, assistance scale now in force; the triggering progress τ and "
             "return R):", ""]
    for arm in spec["arms"]:
        for seed in range(seeds):
            path = root / arm / f"seed_{seed}" / "curriculum.csv"
            if not path.exists():
                continue
            with open(path, newline="") as f:
                changes = list(csv.DictReader(f))
            text = "; ".join(f"{int(row['env_step']) / 1e6:.2f}M: lesson {row['lesson']}, scale {float(row['scale']):g} "
                             f"(τ {float(row['progress']):.1f} s, R {float(row['return']):.0f})" for row in changes)
            lines.append(f"- {arm}, seed {seed}: {text or 'none yet'}")
    return "\n".join(lines) + "\n"


def _plot_curves(path, curves):
    plot_arm_curves(path, curves, (("mean_time_alive", "unassisted time alive (s)"),
                                   ("mean_forward_speed", "unassisted forward speed (m/s)")))


def plot_arm_curves(path, curves, panels):
    """One panel per (eval.csv column, label): each arm's mean over seeds against env steps, its
    range shaded (NaN entries, an evaluation that could not measure one, left out)."""
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4))
    for arm, per_seed in curves.items():
        n = min(len(evals) for evals in per_seed)
        xs = np.array([row["env_steps"] for row in per_seed[0][:n]])
        for ax, (key, label) in zip(axes, panels):
            ys = np.array([[row[key] for row in evals[:n]] for evals in per_seed])
            with warnings.catch_warnings():  # a column that is NaN for every seed at some point
                warnings.simplefilter("ignore", RuntimeWarning)
                mean, low, high = np.nanmean(ys, axis=0), np.nanmin(ys, axis=0), np.nanmax(ys, axis=0)
            line, = ax.plot(xs, mean, lw=2, label=f"{arm} ({len(per_seed)} seeds)")
            ax.fill_between(xs, low, high, color=line.get_color(), alpha=0.2)
            ax.set_xlabel("env steps")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
