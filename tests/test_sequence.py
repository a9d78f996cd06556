"""A sequence of trainings in one command (edubiped/experiments/sequence.py), on the toy env."""
import re

import pytest
from click.testing import CliRunner

from edubiped.cli import main
from edubiped.config import ConfigError
from edubiped.experiments.sequence import is_sequence, load_sequence
from edubiped.rl.metrics import read_metrics

TINY = ('run.env = "toy"', "env.num_agents = 2", "ppo.buffer_size = 64", "ppo.batch_size = 32",
        "ppo.num_layers = 1", "ppo.hidden_units = 8", "run.threads = 1")


def _sequence(tmp_path, second_start='["first"]'):
    for name, steps in (("a", 128), ("b", 192)):
        (tmp_path / f"{name}.toml").write_text(
            "[ppo]\nmax_steps = %d\nbuffer_size = 64\nbatch_size = 32\nnum_layers = 1\nhidden_units = 8\n"
            "[env]\nnum_agents = 2\n[run]\nenv = \"toy\"\nthreads = 1\n[curriculum]\nenabled = false\n" % steps)
    path = tmp_path / "seq.toml"
    path.write_text(f'[sequence]\nstages = ["first", "second"]\n[sequence.first]\nconfig = "{tmp_path / "a.toml"}"\n'
                    f'[sequence.second]\nconfig = "{tmp_path / "b.toml"}"\ninitialize_from = {second_start}\n')
    return path


def test_a_sequence_trains_its_stages_in_order_each_from_the_last_and_continues(tmp_path, monkeypatch):
    import edubiped.cli.train as train_cli

    checked = []
    monkeypatch.setattr(train_cli, "_evaluate_pretrained", lambda *args: checked.append(args[3]))
    path = _sequence(tmp_path)
    assert is_sequence(path) and not is_sequence("walk")
    assert [stage.name for stage in load_sequence(path)] == ["first", "second"]
    results = tmp_path / "results"
    run = CliRunner().invoke(main, ["train", str(path), "--run-id", "s", "--results-dir", str(results)])
    assert run.exit_code == 0, run.output
    assert "stage 1/2 first: training" in run.output and "stage 2/2 second: training" in run.output
    assert "from first" in run.output and "initialised weights and normaliser from" in run.output
    assert read_metrics(results / "s" / "first")[-1]["env_steps"] == 128
    assert read_metrics(results / "s" / "second")[-1]["env_steps"] == 192
    assert checked == [(f"walk={results / 's' / 'second'}", f"stand={results / 's' / 'second'}")]
    assert re.search(r"first: 128 env steps in [\d.]+ s of training", run.output)
    assert re.search(r"all 2 stages: 320 env steps in [\d.]+ minutes of training", run.output)
    again = CliRunner().invoke(main, ["train", str(path), "--run-id", "s", "--results-dir", str(results)])
    assert again.exit_code == 0 and "stage 1/2 first: done" in again.output and "stage 2/2 second: done" in again.output


@pytest.mark.parametrize("start, culprit", [('["third"]', "starts from 'third', which is neither an earlier stage"),
                                            ('["second"]', "neither an earlier stage (first)")])
def test_a_sequence_that_cannot_run_is_one_line_before_anything_trains(tmp_path, start, culprit):
    with pytest.raises(ConfigError, match=re.escape(culprit)):
        load_sequence(_sequence(tmp_path, start))
    run = CliRunner().invoke(main, ["train", str(_sequence(tmp_path, start)), "--run-id", "s",
                                    "--results-dir", str(tmp_path / "results")])
    assert run.exit_code == 2 and culprit in run.output and "Traceback" not in run.output
    assert not (tmp_path / "results" / "s" / "first").exists()
    run = CliRunner().invoke(main, ["train", "biped", "--run-id", "s", "--seed", "3"])
    assert run.exit_code == 2 and "biped is a sequence of trainings" in run.output


def test_the_shipped_sequence_loads():
    stages = load_sequence("biped")
    assert [stage.config for stage in stages] == ["walk", "joystick"] + ["joystick_stand"] * 4 + \
        ["joystick", "joystick_stand"]
    assert stages[2].initialize_from == ("walk=joystick", "stand=joystick")  # from scratch: no shipped policy
    for before, stage in zip(stages[2:6], stages[3:6]):  # each from the one before
        assert stage.initialize_from == (f"walk={before.name}", f"stand={before.name}")
    # the walk alone from stage 6's walk, then beside stage 6's stand again
    assert stages[6].initialize_from == (stages[5].name,)
    assert stages[7].initialize_from == (f"walk={stages[6].name}", f"stand={stages[5].name}")
