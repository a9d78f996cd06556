"""`edubiped train / evaluate / plot / bench train` through click's CliRunner, on the toy env.

The toy env is chosen with ``--set run.env=toy`` (the [run] table's ``env`` key), so these tests run
the same code path as a real training, in a second or two.
"""
import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from edubiped.rl.checkpoints import CheckpointError, load_checkpoint, load_policy, policy_state
from edubiped.cli import main
from edubiped.rl.metrics import read_metrics
from edubiped.rl.training import train_run

torch.set_num_threads(1)

TOY = ["--set", "run.env=toy", "--set", "ppo.buffer_size=512", "--set", "ppo.batch_size=128",
       "--set", "ppo.num_layers=2", "--set", "ppo.hidden_units=32", "--set", "run.torch_threads=1",
       "--set", "run.checkpoint_interval=1024", "--set", "env.skill=reach"]


def train(runner, tmp_path, *args):
    return runner.invoke(main, ["train", "walk", "--results-dir", str(tmp_path), *TOY, *args],
                         catch_exceptions=False)


def test_train_writes_the_run_folder_and_refuses_to_overwrite(tmp_path):
    runner = CliRunner()
    result = train(runner, tmp_path, "--run-id", "a", "--max-steps", "2048", "--num-agents", "4")
    assert result.exit_code == 0, result.output
    assert "steps/s" in result.output and "return" in result.output
    run = tmp_path / "a"
    for name in ("config.toml", "metrics.csv", "checkpoints/latest.pt", "checkpoints/best.pt",
                 "checkpoints/step_1024.pt", "checkpoints/step_2048.pt", "plots/returns.png",
                 "plots/losses.png", "plots/reward_terms.png"):
        assert (run / name).exists(), name
    rows = read_metrics(run)
    assert [r["env_steps"] for r in rows] == [512, 1024, 1536, 2048]
    for column in ("mean_return", "mean_length", "reward/reach", "policy_loss", "value_loss", "approx_kl",
                   "clip_fraction", "entropy", "explained_variance", "steps_per_second", "wall_seconds"):
        assert column in rows[0], column
    assert "num_agents = 4" in (run / "config.toml").read_text()

    again = train(runner, tmp_path, "--run-id", "a", "--max-steps", "2048")
    assert again.exit_code == 1 and "already exists" in again.output and "--resume" in again.output
    forced = train(runner, tmp_path, "--run-id", "a", "--max-steps", "512", "--force")
    assert forced.exit_code == 0 and len(read_metrics(run)) == 1


def test_resume_continues_and_drops_rows_after_the_checkpoint(tmp_path):
    runner = CliRunner()
    assert train(runner, tmp_path, "--run-id", "r", "--max-steps", "1024").exit_code == 0
    # a process killed after writing a metrics row but before its checkpoint leaves an extra row
    metrics = tmp_path / "r" / "metrics.csv"
    lines = metrics.read_text().splitlines()
    metrics.write_text("\n".join(lines + [lines[-1].replace("2,1024", "3,1536", 1)]) + "\n")
    result = train(runner, tmp_path, "--run-id", "r", "--resume", "--max-steps", "2048")
    assert result.exit_code == 0, result.output
    assert "resuming r at update 2" in result.output
    assert [r["update"] for r in read_metrics(tmp_path / "r")] == [1, 2, 3, 4]
    assert load_checkpoint(tmp_path / "r" / "checkpoints" / "latest.pt")["env_steps"] == 2048


def test_resumed_run_equals_uninterrupted_run(tmp_path):
    runner = CliRunner()
    # else max_steps changes the schedules (the learning rate's, walk.toml's σ)
    constant = ["--set", "ppo.learning_rate_schedule=constant", "--set", 'ppo.log_std_schedule="learned"']
    assert train(runner, tmp_path, "--run-id", "full", "--max-steps", "2048", *constant).exit_code == 0
    assert train(runner, tmp_path, "--run-id", "half", "--max-steps", "1024", *constant).exit_code == 0
    assert train(runner, tmp_path, "--run-id", "half", "--resume", "--max-steps", "2048").exit_code == 0
    full = load_checkpoint(tmp_path / "full" / "checkpoints" / "latest.pt")
    half = load_checkpoint(tmp_path / "half" / "checkpoints" / "latest.pt")
    assert full["env_steps"] == half["env_steps"] == 2048
    full, half = policy_state(full)["model"], policy_state(half)["model"]
    for key in full:
        assert torch.equal(full[key], half[key]), key
    assert read_metrics(tmp_path / "full")[-1]["mean_return"] == read_metrics(tmp_path / "half")[-1]["mean_return"]


def test_keyboard_interrupt_saves_and_resume_matches(tmp_path, monkeypatch):
    from edubiped.rl import ppo as ppo_module
    from edubiped.config import load_config

    config = load_config("walk", [a for a in TOY if a != "--set"] + ["ppo.max_steps=2048"])
    train_run(config, tmp_path / "straight", echo=lambda _: None, make_plots_at_end=False)

    original = ppo_module.PPOTrainer.train_one_update
    calls = {"n": 0}

    def interrupted(self):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(ppo_module.PPOTrainer, "train_one_update", interrupted)
    messages = []
    train_run(config, tmp_path / "cut", echo=messages.append, make_plots_at_end=False)
    assert any("interrupted" in m and "update 2" in m for m in messages)
    monkeypatch.setattr(ppo_module.PPOTrainer, "train_one_update", original)
    train_run(config, tmp_path / "cut", resume=True, echo=lambda _: None, make_plots_at_end=False)

    a = load_checkpoint(tmp_path / "straight" / "checkpoints" / "latest.pt")
    b = load_checkpoint(tmp_path / "cut" / "checkpoints" / "latest.pt")
    assert a["env_steps"] == b["env_steps"] == 2048
    a, b = policy_state(a)["model"], policy_state(b)["model"]
    for key in a:
        assert torch.equal(a[key], b[key]), key
    straight = [r["mean_return"] for r in read_metrics(tmp_path / "straight")]
    cut = [r["mean_return"] for r in read_metrics(tmp_path / "cut")]
    np.testing.assert_array_equal(straight, cut)  # NaN (no episode ended yet) counts as equal


def test_bad_config_is_a_one_line_usage_error(tmp_path):
    result = CliRunner().invoke(main, ["train", "walk", "--run-id", "x", "--results-dir", str(tmp_path),
                                       "--set", "ppo.gama=0.9"])
    assert result.exit_code == 2
    assert "unknown key ppo.gama" in result.output and "Traceback" not in result.output
    result = CliRunner().invoke(main, ["train", "nosuch", "--run-id", "x", "--results-dir", str(tmp_path)])
    assert result.exit_code == 2 and "shipped configs" in result.output


def test_bad_env_key_is_reported_by_the_env(tmp_path):
    result = CliRunner().invoke(main, ["train", "walk", "--run-id", "x", "--results-dir", str(tmp_path),
                                       *TOY, "--set", "env.gravity=1"])
    assert result.exit_code == 2 and "gravity" in result.output and "valid keys" in result.output


def test_evaluate_plot_and_load_policy(tmp_path):
    runner = CliRunner()
    # episodes of 20 steps: some end in every update, so there is a best.pt
    assert train(runner, tmp_path, "--run-id", "e", "--max-steps", "1024",
                 "--set", "env.max_episode_steps=20").exit_code == 0
    result = runner.invoke(main, ["evaluate", "e", "--results-dir", str(tmp_path), "--episodes", "3", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["episodes"] == 3 and data["mean_episode_length"] > 0
    assert set(data["reward_terms"]) == {"reach", "effort"}
    assert data["mean_forward_speed"] is None  # the toy env has no pelvis
    table = runner.invoke(main, ["evaluate", "e", "--results-dir", str(tmp_path), "--episodes", "2",
                                 "--checkpoint", "best"])
    assert table.exit_code == 0 and "mean_return" in table.output

    plots = runner.invoke(main, ["plot", str(tmp_path / "e")])
    assert plots.exit_code == 0 and "returns.png" in plots.output

    policy = load_policy(tmp_path / "e")
    assert policy.metadata["skill"] == "reach" and policy.obs_dim == 4
    action = policy.act([0.1, 0.2, 0.0, 0.0], deterministic=True)
    assert action.shape == (2,) and abs(action).max() <= 1.0


def test_export_policy_keeps_what_acting_needs_and_nothing_to_resume(tmp_path):
    runner = CliRunner()
    # episodes of 20 steps: some end in every update, so there is a best.pt
    assert train(runner, tmp_path, "--run-id", "x", "--max-steps", "1024",
                 "--set", "env.max_episode_steps=20").exit_code == 0
    out = tmp_path / "reach.pt"
    result = runner.invoke(main, ["export-policy", "x", str(out), "--results-dir", str(tmp_path)])
    assert result.exit_code == 0 and "wrote" in result.output, result.output
    slim = load_checkpoint(out)
    assert "env_state" not in slim and "optimizer" not in policy_state(slim) and set(slim["policies"]) == {"reach"}
    assert out.stat().st_size < (tmp_path / "x" / "checkpoints" / "best.pt").stat().st_size
    full, shipped = load_policy(tmp_path / "x", checkpoint="best"), load_policy(out)
    obs = [0.1, 0.2, 0.0, 0.0]
    assert np.array_equal(full.act(obs, deterministic=True), shipped.act(obs, deterministic=True))
    missing = runner.invoke(main, ["export-policy", "nosuch", str(out), "--results-dir", str(tmp_path)])
    assert missing.exit_code == 1 and "no run or checkpoint" in missing.output


def test_corrupt_and_mismatched_checkpoints_are_one_line_errors(tmp_path):
    runner = CliRunner()
    assert train(runner, tmp_path, "--run-id", "c", "--max-steps", "512").exit_code == 0
    latest = tmp_path / "c" / "checkpoints" / "latest.pt"
    data = latest.read_bytes()
    latest.write_bytes(data[: len(data) // 2])
    result = runner.invoke(main, ["evaluate", "c", "--results-dir", str(tmp_path)])
    assert result.exit_code == 1 and "corrupt" in result.output and "Traceback" not in result.output
    result = train(runner, tmp_path, "--run-id", "c", "--resume")
    assert result.exit_code == 1 and "corrupt" in result.output

    # weights trained on a 2-D point mass cannot start a 3-D one (observation size 6, not 4)
    assert train(runner, tmp_path, "--run-id", "d2", "--max-steps", "512").exit_code == 0
    result = train(runner, tmp_path, "--run-id", "d3", "--max-steps", "512", "--set", "env.dim=3",
                   "--initialize-from", "d2")
    assert result.exit_code == 1 and "observations of size 4" in result.output
    result = train(runner, tmp_path, "--run-id", "walker", "--max-steps", "512", "--set", "env.skill=walk",
                   "--initialize-from", "d2")
    assert result.exit_code == 1 and "skill 'reach'" in result.output

    not_ours = tmp_path / "evil.pt"
    torch.save({"format": "something else"}, not_ours)
    with pytest.raises(CheckpointError, match="not an edubiped"):
        load_checkpoint(not_ours)


def test_initialize_from_copies_weights(tmp_path):
    runner = CliRunner()
    assert train(runner, tmp_path, "--run-id", "src", "--max-steps", "1024").exit_code == 0
    result = train(runner, tmp_path, "--run-id", "dst", "--max-steps", "512", "--initialize-from", "src")
    assert result.exit_code == 0 and "initialised" in result.output
    assert load_checkpoint(tmp_path / "dst" / "checkpoints" / "latest.pt")["env_steps"] == 512
    other = train(runner, tmp_path, "--run-id", "wider", "--max-steps", "512", "--initialize-from", "src",
                  "--set", "ppo.hidden_units=48")  # a network of another shape: one line, saying what fits
    assert other.exit_code != 0 and "holds a network of 2 layers of 32, this one has 2 of 48: add --set " \
        "ppo.num_layers=2 --set ppo.hidden_units=32" in other.output and "Traceback" not in other.output


def test_bench_train_json():
    result = CliRunner().invoke(main, ["bench", "train", "--json", "--steps", "1024", *TOY])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["steps"] == 1024 and data["steps_per_second"] > 0
    assert {"rollout_seconds", "update_seconds"} <= set(data)
    assert data["rollout_floor_seconds"] is None  # the toy env has no physics to time
    assert data["update_gflop"] > 0 and data["matmul_gflops"] > 0 and data["update_floor_seconds"] > 0


def test_the_update_floor_counts_every_linear_layer_forward_and_backward():
    """6 B W per pass: a 1 x 8 network on the toy (4 inputs, 2 actions): actor 4x8 + 8x2 = 48 weights,
    critic 4x8 + 8x1 = 40; one actor pass without the mirror loss, two with it."""
    from edubiped.bench.train import update_flops
    from edubiped.config import load_config
    from edubiped.envs.toy import PointMassVecEnv
    from edubiped.rl.ppo import PPOTrainer

    config = load_config("stand", ["run.env=toy", "env.skill=reach", "ppo.num_layers=1", "ppo.hidden_units=8",
                                   "ppo.buffer_size=256", "ppo.batch_size=64", "ppo.num_epoch=3"])
    trainer = PPOTrainer(PointMassVecEnv(4, skill="reach"), dict(config["ppo"], symmetry_weight=0.0))
    assert update_flops(trainer) == 3 * (256 // 64) * 64 * 6 * (48 + 40)

    class Mirror:  # any mirror maps: the count needs only that there are some
        pass

    mirrored = PPOTrainer(PointMassVecEnv(4, skill="reach"), dict(config["ppo"], symmetry_weight=1.0), mirror=Mirror())
    assert update_flops(mirrored) == 3 * (256 // 64) * 64 * 6 * (2 * 48 + 40)  # the actor: its mean, then mirrored


def test_short_training_on_the_biped(tmp_path):
    runner = CliRunner()
    small = ["--set", "ppo.buffer_size=256", "--set", "ppo.batch_size=128", "--set", "ppo.num_layers=2",
             "--set", "ppo.hidden_units=64", "--set", "run.torch_threads=1", "--num-agents", "4"]
    result = runner.invoke(main, ["train", "walk", "--run-id", "b", "--results-dir", str(tmp_path),
                                  "--max-steps", "512", *small], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    rows = read_metrics(tmp_path / "b")
    assert [r["env_steps"] for r in rows] == [256, 512]
    assert any(k.startswith("reward/") for k in rows[0])
    result = runner.invoke(main, ["evaluate", "b", "--results-dir", str(tmp_path), "--episodes", "1", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["mean_forward_speed"] is not None


def test_bench_walker_finds_the_first_checkpoint_that_walks_alone(tmp_path):
    """A joystick run started from the shipped walk (its weights kept: a learning rate of 1e-12) walks
    at its first checkpoint, 5 of 5; an untrained small walk run does not; a folder without step
    checkpoints is one line."""
    runner = CliRunner()
    common = ["--results-dir", str(tmp_path), "--set", "ppo.buffer_size=256", "--set", "ppo.batch_size=128",
              "--set", "run.torch_threads=1", "--set", "run.checkpoint_interval=256", "--num-agents", "4",
              "--max-steps", "512"]
    result = runner.invoke(main, ["train", "joystick", "--run-id", "shipped", "--initialize-from",
                                  "edubiped/policies/walk.pt", "--set", "ppo.learning_rate=1e-12", *common],
                           catch_exceptions=False)
    assert result.exit_code == 0, result.output
    result = runner.invoke(main, ["train", "walk", "--run-id", "fresh", "--set", "ppo.num_layers=1",
                                  "--set", "ppo.hidden_units=16", *common], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    result = runner.invoke(main, ["bench", "walker", str(tmp_path / "shipped"), str(tmp_path / "fresh"), "--json"])
    assert result.exit_code == 0, result.output
    shipped, fresh = json.loads(result.output)
    assert shipped["env_steps"] == 256 and shipped["checked"][0]["walked"] == 5 and not shipped["upper_bound"]
    assert shipped["minutes"] == pytest.approx(read_metrics(tmp_path / "shipped")[0]["wall_seconds"] / 60)
    assert all(0.8 <= v <= 1.2 for v in shipped["checked"][0]["speeds"])
    assert fresh["env_steps"] is None and [c["walked"] for c in fresh["checked"]] == [0, 0]
    table = runner.invoke(main, ["bench", "walker", str(tmp_path / "fresh")]).output
    assert "none of 2 checkpoints walks" in table
    result = runner.invoke(main, ["bench", "walker", str(tmp_path)])
    assert result.exit_code == 1 and "no checkpoints/step_<N>.pt" in result.output and "Traceback" not in result.output


def test_a_missing_start_leaves_no_run_folder(tmp_path):
    """A mistyped --initialize-from is one line before anything is written: the same command with the
    right source then runs without --force."""
    runner = CliRunner()
    assert train(runner, tmp_path, "--run-id", "src", "--max-steps", "512").exit_code == 0
    result = train(runner, tmp_path, "--run-id", "dst", "--max-steps", "512", "--initialize-from", "walk=src")
    assert result.exit_code == 1 and "single-skill run takes --initialize-from RUN" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "dst").exists()
    assert train(runner, tmp_path, "--run-id", "dst", "--max-steps", "512", "--initialize-from", "src").exit_code == 0
