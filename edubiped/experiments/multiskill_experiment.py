"""``edubiped experiment multiskill``: does one policy per skill beat one policy with a switched reward?

The seed paper (§5.5, §8) claims it; this measures it, and answers its open question (§7): should a
switch wait for a foot event? Arms, all from ``edubiped/configs/multiskill.toml``, same seeds and budget:

- ``two_policies``: (a) a policy per skill, the heuristic input per agent;
- ``switched_reward``: (b) the baseline, one policy that sees the target speed, the reward switched;
- ``timed_switch``: (c) = (a) with each switch waiting for a left-foot touchdown (time-out 1 s);
- ``global_input``: (d) = (a) with one input for all agents (they switch together);
- ``commands_two_policies``: (e) the player's biped of ``joystick_stand.toml``, its walk under
  commands (a speed and a turn rate) and an upright stand, a policy each;
- ``commands_one_policy``: (f) = (e) with one command-conditioned policy for both: it sees the
  commanded speed (0 to stand) and turn rate, and each agent's reward is its skill's.

(e) and (f) take the paper's hypothesis one step further: with commands in the observation, does
one policy learn both skills as well as two? Started from a joystick walk (``--initialize-from
walk=RUN --initialize-from stand=RUN --initialize-from shared=RUN``), pick them with ``--arms``.

``edubiped.experiments.experiment.run_experiment`` runs it as it runs the curriculum experiment (a slice of
``eval_every`` env steps at a time, round-robin over seeds and arms, here, side by side or on Ray;
each run an ordinary multi-skill run folder ``results/ID/<arm>/seed_<s>/``; running the command
again resumes); this module says what a slice is judged by: an unassisted evaluation under the same
heuristic switching (``multiskill.evaluate_switching``: a switch every 2-4 s, 60 s episodes, 10 per
seed), a row of the run's ``eval.csv``. ``summary.md``, ``summary.csv`` and
``curves.png`` compare the arms: falls per 100 switches, speed-tracking error per skill, time to
settle after a switch (speed within 0.1 m/s of the new target).
"""
from pathlib import Path

import numpy as np

from edubiped.files import atomic_write_text
from edubiped.experiments.experiment import read_rows, write_rows, plot_arm_curves, plus_minus
from edubiped.rl.metrics import read_metrics
from edubiped.rl.multiskill import evaluate_switching

ARMS = {
    "two_policies": [],
    "switched_reward": ['multiskill.policy="shared"'],
    "timed_switch": ['multiskill.switch_at="left_touchdown"'],
    "global_input": ['multiskill.input_scope="global"'],
    "commands_two_policies": {"config": "joystick_stand", "set": []},
    "commands_one_policy": {"config": "joystick_stand", "set": ['multiskill.policy="shared"']},
}
SKILLS = ("stand", "walk")
EVAL_COLUMNS = ("env_steps", "episodes", "switches", "falls", "falls_per_100_switches", "settle_seconds",
                "settled_fraction", "timed_out_switches", *(f"{skill}/speed_error" for skill in SKILLS),
                "wall_seconds")
SUMMARY_KEYS = ("falls_per_100_switches", *(f"{skill}/speed_error" for skill in SKILLS), "settle_seconds",
                "settled_fraction")


def evaluate_slice(run_dir, env_steps, episodes=10, seconds=60.0):
    """After a slice (``edubiped.cluster.trial.SliceTask.after``): the unassisted evaluation under
    switching, appended to the run's ``eval.csv`` (with the env steps and the run's own training
    time so far, from ``metrics.csv``) and returned."""
    result = evaluate_switching(run_dir, episodes=episodes, seconds=seconds)
    result.update(env_steps=env_steps, wall_seconds=read_metrics(run_dir)[-1]["wall_seconds"])
    write_rows(Path(run_dir) / "eval.csv", read_rows(Path(run_dir) / "eval.csv") + [result], EVAL_COLUMNS)
    return result


def landed_line(result, eval_episodes, eval_seconds):
    """What a slice's evaluation under switching found, for its progress line."""
    return (f"{result['falls']} falls in {result['switches']} switches, speed error stand "
            f"{result['stand/speed_error']:.2f} walk {result['walk/speed_error']:.2f} m/s, settles in "
            f"{result['settle_seconds']:.2f} s")


def headline(summary, eval_episodes, eval_seconds):
    """The closing lines: per arm, the last evaluation's falls and settling."""
    return [f"  {row['arm']}: at {row['env_steps'] / 1e6:.2f}M steps {row['falls_per_100_switches_mean']:.1f} falls "
            f"per 100 switches, walk speed error {row['walk/speed_error_mean']:.2f} m/s, settles in "
            f"{row['settle_seconds_mean']:.2f} s" for row in summary]


def summarise(root, spec, seeds, eval_episodes, eval_seconds, **unused):
    """summary.csv, summary.md and curves.png: per arm the last evaluation, mean ± spread over seeds."""
    rows, curves = [], {}
    for arm in spec["arms"]:
        per_seed = [evals for evals in (read_rows(root / arm / f"seed_{s}" / "eval.csv") for s in range(seeds))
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
        write_rows(root / "summary.csv", rows, list(rows[0]))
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
