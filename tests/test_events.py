"""TensorBoard events beside metrics.csv (edubiped/rl/events.py): read back with TensorBoard's own
EventAccumulator, every numeric column of every row, at step env_steps, equals float32 of the CSV.
Skips only if the tensorboard extra is not installed; without it, training says once how to get it.
"""
import math
import shutil

import numpy as np
import torch
from click.testing import CliRunner

from edubiped.cli import main
from edubiped.rl import events as events_module
from edubiped.rl.metrics import MetricsLog, read_metrics
from extras import require

torch.set_num_threads(1)

TOY = ["--set", "run.env=toy", "--set", "ppo.buffer_size=512", "--set", "ppo.batch_size=128",
       "--set", "ppo.num_layers=2", "--set", "ppo.hidden_units=32", "--set", "run.torch_threads=1",
       "--set", "run.checkpoint_interval=1024", "--set", "env.skill=reach"]


def train(tmp_path, *args):
    result = CliRunner().invoke(main, ["train", "walk", "--results-dir", str(tmp_path), "--run-id", "tb", *TOY,
                                       *args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


def assert_events_equal_csv(run_dir):
    rows = read_metrics(run_dir)
    scalars = events_module.read_events(run_dir)
    numeric = [key for key in rows[0] if all(isinstance(r.get(key), (int, float)) for r in rows)]
    assert {"mean_return", "mean_length", "reward/reach", "policy_loss", "value_loss", "approx_kl",
            "clip_fraction", "explained_variance", "steps_per_second", "entropy"} <= set(numeric)
    assert set(scalars) == set(numeric)
    steps = [r["env_steps"] for r in rows]
    for key in numeric:
        assert [step for step, _ in scalars[key]] == steps, key
        expected = np.float32([r[key] for r in rows])
        np.testing.assert_array_equal(np.float32([value for _, value in scalars[key]]), expected, err_msg=key)
    return scalars


def test_events_hold_every_scalar_of_metrics_csv(tmp_path):
    require("tensorboard", extra="tensorboard")
    result = train(tmp_path, "--max-steps", "2048")
    run_dir = tmp_path / "tb"
    assert list(run_dir.glob("events.out.tfevents.*"))
    assert f"tensorboard --logdir {tmp_path}" in result.output
    scalars = assert_events_equal_csv(run_dir)
    assert len(scalars["mean_return"]) == 4


def test_resume_hides_the_events_of_rows_the_csv_dropped(tmp_path):
    """A trainer killed after writing rows 3 and 4 but before their checkpoint: the resume drops
    them from the CSV and trains them again; TensorBoard shows the new ones only (purge_step)."""
    require("tensorboard", extra="tensorboard")
    train(tmp_path, "--max-steps", "2048")
    run_dir = tmp_path / "tb"
    before = read_metrics(run_dir)
    shutil.copy(run_dir / "checkpoints" / "step_1024.pt", run_dir / "checkpoints" / "latest.pt")
    train(tmp_path, "--resume", "--max-steps", "2048")
    assert len(list(run_dir.glob("events.out.tfevents.*"))) == 2
    after = read_metrics(run_dir)
    assert [r["env_steps"] for r in after] == [512, 1024, 1536, 2048]
    assert after[2]["wall_seconds"] != before[2]["wall_seconds"]  # rows 3 and 4 were trained again
    assert_events_equal_csv(run_dir)


def test_every_number_of_a_row_and_nothing_else(tmp_path):
    """NaN (no episode ended yet), booleans, NumPy numbers and the curriculum's columns are scalars;
    text is not."""
    require("tensorboard", extra="tensorboard")
    log = MetricsLog(tmp_path / "metrics.csv", mirror=events_module.EventMirror(tmp_path, echo=print))
    log.append({"update": 1, "env_steps": 512, "mean_return": float("nan"), "nan_stopped": False,
                "lesson": np.float64(2.5), "assist_scale": 0.75, "episodes": np.int64(3), "note": "text"})
    log.close()
    scalars = events_module.read_events(tmp_path)
    assert set(scalars) == {"update", "env_steps", "mean_return", "nan_stopped", "lesson", "assist_scale",
                            "episodes"}
    assert math.isnan(scalars["mean_return"][0][1])
    assert scalars["lesson"] == [(512, 2.5)] and scalars["nan_stopped"] == [(512, 0.0)]


def test_without_tensorboard_training_says_once_how_to_get_it(tmp_path, monkeypatch):
    real_find_spec = events_module.importlib.util.find_spec
    monkeypatch.setattr(events_module.importlib.util, "find_spec",
                        lambda name, *a: None if name == "tensorboard" else real_find_spec(name, *a))
    monkeypatch.setattr(events_module, "_hinted", False)
    result = train(tmp_path, "--max-steps", "1024")
    assert result.output.count('pip install -e ".[tensorboard]"') == 1
    assert not list((tmp_path / "tb").glob("events.out.tfevents.*"))
    assert len(read_metrics(tmp_path / "tb")) == 2  # training ran as before
    messages = []
    events_module.EventMirror(tmp_path / "again", echo=messages.append)
    assert messages == []  # once per process
