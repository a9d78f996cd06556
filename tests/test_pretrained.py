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
    env = gymnasium.make("EduBiped-Walk-v0")
    obs, _ = env.reset(seed=0)
    action = walk(obs)
    assert isinstance(action, np.ndarray) and action.shape == env.action_space.shape
    assert np.all(np.abs(action) <= 1.0) and np.array_equal(action, walk(obs))
    batch = walk(np.stack([obs, obs]))
    assert batch.shape == (2,) + env.action_space.shape and np.allclose(batch[0], action)
    env.step(action)


def test_a_skill_without_a_shipped_policy_is_one_line():
    with pytest.raises(ValueError, match=r"no shipped policy for 'run'; shipped: walk"):
        pretrained.load("run")


def test_the_short_acceptance_run():
    """3 seeds x 3 s: the shipped walk stays up and moves on; stand, not shipped yet, is not passed."""
    result = CliRunner().invoke(main, ["evaluate", "--pretrained", "--episodes", "3", "--seconds", "3", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    walk = report["walk"]
    assert walk["shipped"] and walk["survived"] == 3 and walk["mean_forward_speed"] > 0.5
    assert walk["checks"]["survive 3 of 3"] and 0.9 < walk["gait"]["pelvis_height_ratio"] < 1.05
    assert report["stand"] == {"shipped": False, "passed": False}


def test_evaluate_needs_a_run_or_pretrained():
    result = CliRunner().invoke(main, ["evaluate"])
    assert result.exit_code == 2 and "--pretrained" in result.output
