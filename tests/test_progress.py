"""edubiped/progress.py: the ETA from this call's rate after the first update, plain lines when the
output is not a terminal, a tqdm bar when it is; and `train` / `evaluate` using it."""
import io
import json

import torch
from click.testing import CliRunner

from edubiped.cli import main
from edubiped.progress import Progress, format_seconds

torch.set_num_threads(1)


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_eta_counts_this_call_from_its_first_update():
    clock, out, err = Clock(), io.StringIO(), io.StringIO()
    progress = Progress(unit="steps", stream=err, message_stream=out, interactive=False, clock=clock)
    progress.start(total=1000, done=200)  # resumed at 200 of 1000
    assert progress.eta() is None and progress.status() == "20% 00:00 elapsed, ~? left"
    clock.now = 30.0  # the first update carries a 28 s compile: 100 steps in 30 s
    progress.update(300, "update 1")
    assert progress.rate() == 100 / 30 and progress.eta() == 700 / (100 / 30)
    clock.now = 40.0  # then 100 steps in 10 s
    progress.update(400, "update 2")
    assert progress.rate() == 10.0 and progress.eta() == 60.0
    assert out.getvalue().splitlines()[-1] == "update 2  | 40% 00:40 elapsed, ~01:00 left"
    assert err.getvalue() == ""
    progress.close(["done: here", "  best 1.0"])
    assert out.getvalue().splitlines()[-2:] == ["done: here", "  best 1.0"]
    clock.now = 99.0
    assert progress.elapsed() == 40.0  # frozen at close


def test_plain_status_lines_at_most_every_plain_every_seconds():
    clock, out, err = Clock(), io.StringIO(), io.StringIO()
    progress = Progress(unit="episodes", desc="evaluate", stream=err, message_stream=out, interactive=False,
                        plain_every=30.0, unit_scale=False, clock=clock)
    progress.start(total=10)
    for second, episodes in ((5, 1), (20, 2), (31, 3), (40, 4), (62, 6)):
        clock.now = float(second)
        progress.update(episodes)
    # rate from the first update (t 5 s, 1 episode): 2/26 per s at 31 s, 5/57 per s at 62 s
    assert err.getvalue().splitlines() == ["evaluate: 30% 00:31 elapsed, ~01:31 left",
                                           "evaluate: 60% 01:02 elapsed, ~00:45 left"]
    assert out.getvalue() == ""
    quiet = Progress(stream=err, message_stream=out, interactive=False, plain_every=None, clock=clock)
    quiet.start(total=10)
    clock.now = 1000.0
    quiet.update(5)
    assert len(err.getvalue().splitlines()) == 2


def test_a_terminal_gets_a_bar_with_the_messages_above_it():
    out, err = io.StringIO(), io.StringIO()
    progress = Progress(unit="steps", desc="walk1", stream=err, message_stream=out, interactive=True)
    progress.start(total=2048, done=512)
    progress.update(1024, "update 2")
    progress.write("a warning")
    progress.close(["done: results/walk1"])
    assert out.getvalue().splitlines() == ["update 2", "a warning", "done: results/walk1"]
    bar = err.getvalue()
    assert "walk1" in bar and "50%" in bar and "1.02k/2.05k" in bar and "<" in bar  # elapsed<remaining


def test_format_seconds():
    assert format_seconds(None) == "?" and format_seconds(75) == "01:15" and format_seconds(3 * 3600 + 5) == "3:00:05"


TOY = ["--set", "run.env=toy", "--set", "ppo.buffer_size=512", "--set", "ppo.batch_size=128",
       "--set", "ppo.num_layers=2", "--set", "ppo.hidden_units=32", "--set", "run.torch_threads=1",
       "--set", "env.skill=reach"]


def test_train_prints_the_eta_and_a_summary_and_evaluate_its_time(tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, ["train", "walk", "--run-id", "p", "--results-dir", str(tmp_path), *TOY,
                                  "--max-steps", "1024"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    updates = [line for line in lines if line.startswith("update")]
    assert len(updates) == 2 and "| 50% " in updates[0] and " left" in updates[0] and "| 100% " in updates[1]
    summary = lines[lines.index(f"done: {tmp_path / 'p'}"):]
    assert "1,024 env steps (1,024 in this call" in summary[1]
    assert summary[2].startswith("  mean return: last ") and "best" in summary[2]
    assert str(tmp_path / "p" / "metrics.csv") in summary[3]

    table = runner.invoke(main, ["evaluate", "p", "--results-dir", str(tmp_path), "--episodes", "3"])
    assert table.exit_code == 0 and table.output.startswith("3 episodes in ")
    as_json = runner.invoke(main, ["evaluate", "p", "--results-dir", str(tmp_path), "--episodes", "3", "--json"])
    assert json.loads(as_json.output)["episodes"] == 3  # nothing but the JSON
