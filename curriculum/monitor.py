"""``CurriculumMonitor``: ``curriculum.csv``, one row per lesson change (the paper's Curriculum Monitor:
"updated Skill, updated Lesson, StepCount at update"), plus the gains now in force and the time
alive, progress and return that triggered the change. Rewritten whole at each change (a temp file,
then ``os.replace``), so a reader never sees half a file."""
import csv
import io
import os
from pathlib import Path

from curriculum.lessons import GAIN_KEYS

COLUMNS = ("env_step", "skill", "agent", "lesson", "scale", *GAIN_KEYS, "time", "distance", "progress", "return",
           "expert_reward", "rule")


def replace_text(path, text):
    """Write ``text`` to a temp file beside ``path``, then move it onto ``path`` in one step."""
    tmp = Path(path).with_name(f".{Path(path).name}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


class CurriculumMonitor:
    """``write_text(path, text)`` writes the file (default ``replace_text``; the trainer passes one
    that explains a full disk in one line)."""

    def __init__(self, path, curriculum, write_text=replace_text):
        self.path = Path(path)
        self.curriculum = curriculum
        self.write_text = write_text
        self.rows = []

    def load(self, up_to_env_step=None):
        """Read an existing file (a resumed run), dropping rows after ``up_to_env_step``."""
        if self.path.exists():
            with open(self.path, newline="") as f:
                self.rows = [row for row in csv.DictReader(f)
                             if up_to_env_step is None or int(row["env_step"]) <= up_to_env_step]
        return self

    def record(self, env_step, skill, change):
        """One lesson change (a dict from ``GlobalCurriculumController.episode_ended``)."""
        scale = change["scale"]
        row = {"env_step": int(env_step), "skill": skill, "agent": change["agent"], "lesson": change["lesson"],
               "scale": round(scale, 6), "time": round(change["time"], 3), "distance": round(change["distance"], 3),
               "progress": round(change["progress"], 3), "return": round(change["return"], 3),
               "expert_reward": round(change.get("expert_reward", change["return"]), 3), "rule": change["rule"]}
        row.update({key: round(scale * self.curriculum.gains[key], 3) for key in GAIN_KEYS})
        self.rows.append(row)
        self.write()

    def start(self, skill):
        """A new run's first row: lesson 0 at env step 0, with its gains (rule "start"), so that the
        file exists, with its header, from the start of training (nothing if it has rows already)."""
        if not self.rows:
            self.record(0, skill, {"agent": -1, "lesson": 0, "scale": self.curriculum.scale(0, 0), "time": 0.0,
                                   "distance": 0.0, "progress": 0.0, "return": 0.0, "rule": "start"})

    def write(self):
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.rows)
        self.write_text(self.path, text.getvalue())
