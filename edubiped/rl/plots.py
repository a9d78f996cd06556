"""Learning-curve PNGs from a run's ``metrics.csv`` (matplotlib, Agg backend: no display needed)."""
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; must come before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402

from edubiped.files import atomic_write  # noqa: E402
from edubiped.rl.metrics import read_metrics  # noqa: E402


def _series(rows, key):
    """(env_steps, value) pairs where the value is a finite number."""
    points = [(r["env_steps"], r.get(key)) for r in rows]
    points = [(x, y) for x, y in points if isinstance(y, (int, float)) and math.isfinite(y)]
    return [p[0] for p in points], [p[1] for p in points]


def _grid(rows, keys, title, path, columns=3):
    keys = [k for k in keys if _series(rows, k)[0]]
    if not keys:
        return None
    nrows = math.ceil(len(keys) / columns)
    ncols = min(columns, len(keys))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.0 * nrows), squeeze=False)
    for ax, key in zip(axes.flat, keys):
        xs, ys = _series(rows, key)
        ax.plot(xs, ys, lw=1.5)
        ax.set_title(key.replace("reward/", "reward: "), fontsize=10)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    fig.suptitle(title)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))  # readers never see half a PNG
    plt.close(fig)
    return path


def _curriculum(rows, title, path):
    """The paper's Figure 4: the return above, the lesson and the assistance in force below, against
    env steps (from metrics.csv's ``lesson`` and ``assist_scale``, the means over agents)."""
    if not _series(rows, "lesson")[0]:
        return None
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    top.plot(*_series(rows, "mean_return"), lw=1.5)
    top.set_ylabel("mean return (assisted)")
    top.grid(alpha=0.3)
    bottom.plot(*_series(rows, "lesson"), lw=1.5, color="tab:green", label="lesson (mean over agents)")
    bottom.set_ylabel("lesson")
    bottom.grid(alpha=0.3)
    scale = bottom.twinx()
    scale.plot(*_series(rows, "assist_scale"), lw=1.5, color="tab:orange", label="assistance scale")
    scale.set_ylabel("assistance scale")
    scale.set_ylim(-0.05, 1.05)
    bottom.set_xlabel("env steps")
    fig.legend(loc="lower center", ncol=2, fontsize=9)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
    return path


def make_plots(run_dir):
    """(Re)make ``plots/*.png`` for a run folder; returns the list of written paths."""

    run_dir = Path(run_dir)
    rows = read_metrics(run_dir)
    if not rows:
        raise ValueError(f"{run_dir / 'metrics.csv'} has no rows to plot")
    out = run_dir / "plots"
    out.mkdir(exist_ok=True)
    term_keys = sorted({k for r in rows for k in r if k.startswith("reward/")})
    written = [
        _grid(rows, ["mean_return", "mean_length", "mean_reward", "mean_forward_speed", "falls"],
              f"{run_dir.name}: episodes", out / "returns.png"),
        _grid(rows, term_keys, f"{run_dir.name}: mean of each reward term per step", out / "reward_terms.png"),
        _grid(rows, ["policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction",
                     "explained_variance", "action_std", "grad_norm", "learning_rate"],
              f"{run_dir.name}: PPO diagnostics", out / "losses.png"),
        _grid(rows, ["steps_per_second", "rollout_seconds", "update_seconds"],
              f"{run_dir.name}: speed", out / "speed.png"),
        _curriculum(rows, f"{run_dir.name}: curriculum", out / "curriculum.png"),
    ]
    # a multi-skill run's columns are per skill and per policy, "walk/speed_error" (rl.multiskill)
    names = sorted({k.split("/")[0] for r in rows for k in r if k.endswith("/speed_error") or k.endswith("/policy_loss")})
    if names:
        per_name = ["speed_error", "mean_reward", "policy_loss", "value_loss", "approx_kl", "explained_variance",
                    "action_std", "learning_rate"]
        written.append(_grid(rows, ["mean_return", "mean_length", "falls", "switches"]
                             + [f"{name}/{key}" for key in per_name for name in names],
                             f"{run_dir.name}: each skill and policy", out / "skills.png", columns=4))
    return [p for p in written if p is not None]


def plot_commands(trace, directory):
    """Two PNGs of one agent's drive (``edubiped.pretrained.acceptance``'s ``trace``) in ``directory``:
    ``commands.png``, the commanded against the walked forward speed (m/s, along the commanded
    heading) and turn rate (rad/s, the pelvis' yaw rate averaged over 0.5 s) over time, and
    ``footfalls.png``, each foot's stance as bars over time (a walk's alternating steps; a stand's
    two solid bars). Returns their paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    time = trace["time"]
    fig, (speed_ax, turn_ax) = plt.subplots(2, 1, figsize=(9.0, 5.0), sharex=True)
    speed_ax.plot(time, trace["target_velocity"], lw=2.0, color="0.6", label="commanded")
    speed_ax.plot(time, trace["forward_speed"], lw=1.0, color="C0", label="walked")
    speed_ax.set_ylabel("forward speed (m/s)")
    turn_ax.plot(time, trace["turn_rate"], lw=2.0, color="0.6", label="commanded")
    turn_ax.plot(time, trace["yaw_rate"], lw=1.0, color="C1", label="turned")
    turn_ax.set_ylabel("turn rate (rad/s)")
    turn_ax.set_xlabel("time (s)")
    for ax in (speed_ax, turn_ax):
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle("commanded and walked")
    fig.tight_layout()
    commands_path = directory / "commands.png"
    atomic_write(commands_path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(9.0, 1.8))
    dt = time[1] - time[0] if len(time) > 1 else 1.0
    for row, name in enumerate(("right_down", "left_down")):
        spans, start = [], None
        for t, down in zip(time, trace[name]):
            if down and start is None:
                start = t
            elif not down and start is not None:
                spans.append((start, t - start))
                start = None
        if start is not None:
            spans.append((start, time[-1] + dt - start))
        ax.broken_barh(spans, (row + 0.15, 0.7), color="C2" if row else "C3")
    ax.set_yticks([0.5, 1.5], ["right foot", "left foot"])
    ax.set_xlabel("time (s)")
    ax.set_title("footfalls: each foot's stance")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    feet_path = directory / "footfalls.png"
    atomic_write(feet_path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
    return commands_path, feet_path
