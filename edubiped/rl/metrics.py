"""``metrics.csv``: one row of numbers per PPO update, written atomically, read back for plots."""
import csv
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
