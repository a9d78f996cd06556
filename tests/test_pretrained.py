"""edubiped.pretrained: the shipped policies as callables, and a short run of the acceptance check
(`edubiped evaluate --pretrained`), so that a change that breaks the shipped walker is caught."""
import json

import gymnasium
import numpy as np
import pytest
from click.testing import CliRunner

import edubiped  # noqa: F401  (registers the Gymnasium envs)
from edubiped import pretrained
from edubiped.cli import main


def test_the_shipped_walk_policy_is_a_deterministic_numpy_callable():
    walk = pretrained.load("walk")
    env = gymnasium.make("EduBiped-Walk-v0", config=walk.env_config)
    obs, _ = env.reset(seed=0)
    action = walk(obs)
    assert isinstance(action, np.ndarray) and action.shape == env.action_space.shape
    assert np.all(np.abs(action) <= 1.0) and np.array_equal(action, walk(obs))
    batch = walk(np.stack([obs, obs]))
    assert batch.shape == (2,) + env.action_space.shape and np.allclose(batch[0], action)
    env.step(action)
    # a clock of a stride a second at 1 m/s, a stride of 1 m at every speed, paused at rest; and it turns
    assert walk.env_config == {"gait_period": 1.0, "gait_cadence_exponent": 1.0, "gait_clock_pauses": True,
                               "turn_rate": 0.0}
    wrong, _ = gymnasium.make("EduBiped-Walk-v0").reset(seed=0)  # no clock
    with pytest.raises(ValueError, match="it lacks gait_clock and turn_rate; make the env with the env.gait_period"):
        walk(wrong)
    stand = pretrained.load("stand")  # trained beside the walk: the same observation and clock
    assert stand.env_config == walk.env_config and stand(obs).shape == action.shape


def test_a_skill_without_a_shipped_policy_is_one_line():
    with pytest.raises(ValueError, match=r"no shipped policy for 'run'; shipped: walk, stand"):
        pretrained.load("run")


#: The short run's size: 8 seeds x 5 s (walk, stand), switching 8 x 30 s, and the falls each check may
#: have. A closed-loop trajectory does not repeat bit for bit across CPUs (numba and LLVM pick vector
#: widths and fused multiply-adds per CPU; the policy's matrix products depend on the batch), and
#: switching is chaotic: one last-bit difference becomes another episode. So the verdicts are counts
#: with a margin, sized from the fall rate measured (docs/results.md, "Figures across CPUs"): on an AMD
#: EPYC the shipped biped fell under switching 4 times in 4,980 agent-seconds (83 episodes of 20-60 s),
#: on an Intel Xeon once in 10 x 60 s; at one fall per 1,200 s, more than 2 falls in 8 x 30 s has a
#: chance under 1e-3, while a broken walk or stand falls in nearly every episode.
SHORT = {"episodes": 8, "seconds": 5.0, "switching_seconds": 30.0}


def test_the_short_acceptance_run():
    """The acceptance of `edubiped evaluate --pretrained`, shortened (the full run, 10 seeds x 20 s and
    60 s of switching, is the command itself, not a test: docs/results.md). 5 s: at one stride a second,
    3 s hold only one stride of the foot that starts second."""
    result = CliRunner().invoke(main, ["evaluate", "--pretrained", "--episodes", str(SHORT["episodes"]),
                                       "--seconds", str(SHORT["seconds"]),
                                       "--switching-seconds", str(SHORT["switching_seconds"]), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    n = SHORT["episodes"]
    walk = report["walk"]  # 5 s of a walk that survives 20 s on every seed: no fall is chaotic there
    assert walk["shipped"] and walk["survived"] == n and walk["mean_forward_speed"] > 0.5
    assert 0.9 < walk["gait"]["pelvis_height_ratio"] < 1.05
    # the gait: walking, not hopping, at about one stride a second (5 s: under 1% both feet up, 1.00 strides/s)
    assert set(walk["checks"]) >= {"pelvis at 90% of standing or more", "both feet up under 5% of the time",
                                   "0.7-1.3 strides per second per foot"}
    assert walk["checks"]["both feet up under 5% of the time"] and walk["checks"]["0.7-1.3 strides per second per foot"]
    assert report["stand"]["survived"] == n and report["stand"]["mean_abs_velocity"] < 0.5  # 5 s: still settling
    assert report["stand_pushed"]["survived"] >= n - 2  # one 50 N push each, at 4 s
    switching = report["switching"]
    assert switching["seconds"] == SHORT["switching_seconds"]
    assert switching["survived"] >= n - 2 and switching["switches"] >= n * SHORT["switching_seconds"] / 4
    slowing = report["slow_down"]  # 12 s each: the full check's episodes, 8 seeds of each of the 12
    assert slowing["episodes"] == 12 * n and slowing["survived"] >= slowing["episodes"] - 6
    drive = report["drive"]  # the scripted drive's first 30 s: walk, turn, speed up, slow down, stand, walk
    assert drive["seconds"] == SHORT["switching_seconds"] and drive["survived"] >= n - 2 and drive["switches"] >= n


def test_the_switching_controller_stands_where_the_target_is_zero_and_walks_elsewhere():
    from edubiped.envs import OBSERVATION_SLICES

    controller = pretrained.SwitchingController({"stand": lambda obs: np.full((len(obs), 14), -0.5),
                                                 "walk": lambda obs: np.full((len(obs), 14), 0.5)})
    obs = np.zeros((3, OBSERVATION_SLICES["target_velocity"].stop + 40), np.float32)
    obs[:, OBSERVATION_SLICES["target_velocity"]] = np.array([[0.0], [1.0], [0.02]])
    assert controller(obs)[:, 0].tolist() == [-0.5, 0.5, -0.5]
    assert controller(obs[1]).shape == (14,) and controller(obs[1])[0] == 0.5


def test_a_candidate_run_is_checked_on_every_acceptance_figure(tmp_path):
    from edubiped.config import load_config
    from edubiped.rl.training import train_run

    tiny = ["env.num_agents=2", "ppo.buffer_size=64", "ppo.batch_size=32", "ppo.num_layers=1", "ppo.hidden_units=8",
            "ppo.max_steps=64", "run.threads=1", "curriculum.enabled=false"]
    train_run(load_config("stand", tiny), tmp_path / "stand-run", echo=lambda line: None, make_plots_at_end=False)
    policies = {"walk": pretrained.load("walk"),
                "stand": pretrained.load_candidate("stand", str(tmp_path / "stand-run"))}  # what --policy loads
    report = pretrained.acceptance(seeds=2, seconds=4.5, policies=policies, switching_seconds=6.0)
    assert report["stand"]["episodes"] == 2 and report["stand_pushed"]["push"] == pretrained.PUSH
    assert set(report["stand"]["checks"]) == {"survive 2 of 2", "pelvis at 95% of standing or more",
                                              "mean |velocity| under 0.05 m/s"}
    assert report["switching"]["seconds"] == 6.0 and list(report) == list(pretrained.CHECKS)
    assert report["drive"]["seconds"] == pretrained.DRIVE_SECONDS and report["drive"]["commands"] == pretrained.DRIVE
    slowing = report["slow_down"]  # every moment with every turn rate, 2 seeds each, pooled
    moments, turns = len(pretrained.SLOWING["at"]), len(pretrained.SLOWING["turns"])
    assert slowing["episodes"] == 2 * moments * turns == 2 * len(slowing["commands"])
    assert sum(slowing["survived_per_schedule"]) == slowing["survived"]
    assert slowing["commands"][0] == "0:1.5,5:0.5:-0.5" and slowing["seconds"] == pretrained.SLOWING["seconds"]
    for speed in pretrained.TRACKING["speeds"]:
        row = report[f"follow_speed_{speed:.1f}"]
        assert row["target_velocity"] == speed and row["episodes"] == 2 and "mean_speed_second_half" in row
    assert report["switching"]["switches"] >= 1 or report["switching"]["survived"] < 2
    bad = CliRunner().invoke(main, ["evaluate", "--pretrained", "--policy", f"jump={tmp_path / 'stand-run'}"])
    assert bad.exit_code != 0 and "expected SKILL=RUN with SKILL one of walk, stand" in bad.output
    assert "Traceback" not in bad.output


def test_evaluate_needs_a_run_or_pretrained():
    result = CliRunner().invoke(main, ["evaluate"])
    assert result.exit_code == 2 and "--pretrained" in result.output
