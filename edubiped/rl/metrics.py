"""``metrics.csv``: one row of numbers per PPO update, written atomically, read back for plots."""
import csv
import math
from pathlib import Path

from edubiped.files import RESUME_HINT, atomic_write


class MetricsLog:
    """Rows of numbers kept in memory and rewritten atomically to ``metrics.csv`` after each update
    (a few hundred rows: rewriting is cheap, and a new reward term can add a column at any time)."""

    def __init__(self, path, mirror=None):
        self.path = Path(path)
        self.rows = []
        self.mirror = mirror  # e.g. edubiped.rl.events.EventMirror: each appended row also goes there

    def load(self, keep_up_to_update=None):
        """Read an existing file; drop rows after ``keep_up_to_update`` (they were not checkpointed)."""
        if self.path.exists():
            with open(self.path, newline="") as f:
                for row in csv.DictReader(f):
                    parsed = {k: _parse_number(v) for k, v in row.items()}
                    if keep_up_to_update is None or parsed.get("update", 0) <= keep_up_to_update:
                        self.rows.append(parsed)
        return self

    def append(self, row):
        self.rows.append(dict(row))
        self.write()
        if self.mirror is not None:  # after the CSV, which stays the source of truth
            self.mirror.add(row)

    def close(self):
        if self.mirror is not None:
            self.mirror.close()

    def write(self):
        columns = []
        for row in self.rows:
            columns += [key for key in row if key not in columns]

        def write(tmp):
            with open(tmp, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=columns, restval="")
                writer.writeheader()
                writer.writerows(self.rows)

        atomic_write(self.path, write, RESUME_HINT)


def _parse_number(text):
    if text is None or text == "":
        return float("nan")
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value


def read_metrics(run_dir):
    return MetricsLog(Path(run_dir) / "metrics.csv").load().rows


def progress_line(row, max_steps, extra=""):
    """One update's line: steps, speed, return, episode length, the curriculum's lesson where there is
    one, the update's statistics where one policy trains, and ``extra`` (a multi-skill run's)."""
    ret = "   n/a" if math.isnan(row["mean_return"]) else f"{row['mean_return']:8.2f}"
    length = "n/a" if math.isnan(row["mean_length"]) else f"{row['mean_length']:.0f}"
    assist = f"  lesson {row['lesson']:.1f} assist {row['assist_scale']:.2f}" if "lesson" in row else ""
    stats = (f"  kl {row['approx_kl']:.4f}  clip {row['clip_fraction']:.3f}  ev {row['explained_variance']:.2f}"
             if "approx_kl" in row else "")
    return (f"update {row['update']:4d}  steps {row['env_steps']:>9d}/{max_steps}  "
            f"{row['steps_per_second']:6.0f} steps/s  return {ret}  length {length}{assist}{stats}{extra}")
