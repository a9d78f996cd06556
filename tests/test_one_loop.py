"""One training loop (``training.train_run``) for one skill or many: what it does for a single-skill
run it does for a multi-skill run too. Each test here checks a behaviour the two trainers once had
each in their own loop and that drifted apart: torch's threads while collecting, the Ctrl-C line
naming what ``latest.pt`` holds, the warning for a non-finite loss, the device, and the curriculum's
file from the first step."""
import csv
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from edubiped.config import ConfigError, load_config
from edubiped.rl import ppo
from edubiped.rl.checkpoints import FORMAT, load_checkpoint
from edubiped.rl.ppo import tensors_to_numpy
from edubiped.rl.runs import load_run_config
from edubiped.rl.training import train_run

TINY = ["env.num_agents=4", "ppo.buffer_size=128", "ppo.batch_size=64", "ppo.num_layers=1", "ppo.hidden_units=16",
        "ppo.max_steps=512", "curriculum.enabled=false"]


def quiet(lines):
    return lines.append


@pytest.fixture
def threads_restored():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def spy(monkeypatch, module, name, before):
    """Wrap ``module.name`` so that ``before(*args)`` runs first on each call."""
    original = getattr(module, name)

    def wrapped(*args, **kwargs):
        before(*args)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, wrapped)


@pytest.mark.parametrize("name", ["walk", "multiskill"])
def test_the_rollout_runs_on_run_rollout_threads(tmp_path, monkeypatch, threads_restored, name):
    """run.threads = 0: the update on run.torch_threads, the rollout on run.rollout_threads."""
    seen = []
    spy(monkeypatch, ppo, "collect_rollout", lambda *args: seen.append(torch.get_num_threads()))
    config = load_config(name, TINY + ["ppo.max_steps=128", "run.threads=0", "run.torch_threads=2",
                                       "run.rollout_threads=1"])
    train_run(config, tmp_path / name, echo=lambda line: None, make_plots_at_end=False)
    assert seen == [1] and torch.get_num_threads() == 2


class Stop(KeyboardInterrupt):
    pass


@pytest.mark.parametrize("name", ["walk", "multiskill"])
def test_ctrl_c_during_an_update_names_what_latest_holds(tmp_path, monkeypatch, name):
    """Ctrl-C in the second update's optimisation: latest.pt and the line both say update 1."""
    calls = []

    def count(*args):
        calls.append(1)
        if len(calls) > (1 if name == "walk" else 2):  # the multi-skill run updates two policies a round
            raise Stop()

    spy(monkeypatch, ppo, "ppo_update", count)
    lines = []
    trainer = train_run(load_config(name, TINY + ["run.threads=1"]), tmp_path / name, echo=quiet(lines),
                        make_plots_at_end=False)
    latest = tmp_path / name / "checkpoints" / "latest.pt"
    held = load_checkpoint(latest)
    assert trainer.interrupted == "SIGINT" and trainer.updates == held["updates"] == 1
    assert lines[-1].startswith("interrupted (SIGINT): checkpoints/latest.pt holds update 1 ("), lines[-1]
    with open(tmp_path / name / "metrics.csv") as handle:
        assert [row["update"] for row in csv.DictReader(handle)] == ["1"]


@pytest.mark.parametrize("name", ["walk", "multiskill"])
def test_a_non_finite_loss_is_reported_in_one_line(tmp_path, monkeypatch, name):
    def nan_loss(model, *args, **kwargs):
        return {"nan_stopped": 1.0}

    monkeypatch.setattr(ppo, "ppo_update", nan_loss)
    lines = []
    train_run(load_config(name, TINY + ["ppo.max_steps=128", "run.threads=1"]), tmp_path / name,
              echo=quiet(lines), make_plots_at_end=False)
    assert "warning: non-finite loss at update 1; update stopped, last good weights kept" in lines


def test_a_multi_skill_run_on_cuda_is_refused_in_one_line_before_anything_runs(tmp_path, monkeypatch):
    """Its rollouts, values and updates are CPU tensors: refused (where torch sees a GPU too)."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    config = load_config("multiskill", TINY + ["run.device=cuda"])
    with pytest.raises(ConfigError, match=r"^run.device = 'cuda': a multi-skill run trains on the CPU; "
                                          r"set run.device = \"cpu\"$"):
        train_run(config, tmp_path / "gpu", echo=lambda line: None)
    assert not (tmp_path / "gpu" / "metrics.csv").exists()


@pytest.mark.parametrize("name, files", [("walk", ["curriculum.csv"]),
                                         ("multiskill", ["curriculum_walk.csv", "curriculum_stand.csv"])])
def test_the_curriculum_file_exists_from_the_first_step(tmp_path, name, files):
    """Before any lesson changes, each curriculum's file has its header and lesson 0 at env step 0."""
    config = load_config(name, [key for key in TINY if not key.startswith("curriculum")] + ["run.threads=1"])
    train_run(config, tmp_path / name, echo=lambda line: None, make_plots_at_end=False, stop_after_updates=0)
    for file in files:
        with open(tmp_path / name / file) as handle:
            rows = list(csv.DictReader(handle))
        assert [(row["env_step"], row["lesson"], row["rule"]) for row in rows] == [("0", "0", "start")], file
        assert np.isclose(float(rows[0]["scale"]), 1.0)


OLD_RUNS = Path(__file__).resolve().parent / "data" / "legacy_runs"


@pytest.mark.parametrize("run", ["tiny-walk", "tiny-ms"])
def test_run_folders_of_the_two_loops_before_still_resume(tmp_path, run):
    """Run folders whose checkpoints name the env's state arrays as the package did before
    ``AgentState`` (``_history``, ``_steps``, ``_return``, ...) and were written by a single-skill and
    a multi-skill loop of their own (tests/data/legacy_runs: 2 agents, a 1 x 8 network) resume here:
    the env's state comes back from the checkpoint, then one more update trains."""
    shutil.copytree(OLD_RUNS / run, tmp_path / run)
    old = torch.load(tmp_path / run / "checkpoints" / "latest.pt", weights_only=True)
    saved = tensors_to_numpy(old["env_state"])
    config = load_run_config(tmp_path / run)
    restored = train_run(config, tmp_path / run, resume=True, echo=lambda line: None, make_plots_at_end=False,
                         stop_after_updates=0)
    weights = {name: policy["model"] for name, policy in old["policies"].items()} if "policies" in old else \
        {config["env"]["skill"]: old["model"]}  # the single-skill format kept its one policy at the top
    assert set(weights) == set(restored.names)
    for policy in restored.policies:
        assert all(torch.equal(value, weights[policy.name][key]) for key, value in policy.model.state_dict().items())
    state = restored.env.state
    for old_name, value in saved["env"].items():
        name = "episode_return" if old_name == "_return" else old_name.lstrip("_")
        assert np.array_equal(getattr(state, name), value), name
    assert np.array_equal(restored.env.scene.q, saved["scene"]["q"])
    config["ppo"]["max_steps"] = restored.env_steps + 1
    more = train_run(config, tmp_path / run, resume=True, echo=lambda line: None, make_plots_at_end=False)
    assert more.updates == restored.updates + 1


@pytest.mark.parametrize("name, policies", [("walk", {"walk"}), ("multiskill", {"stand", "walk"})])
def test_every_run_writes_the_one_checkpoint_format(tmp_path, name, policies):
    """One format for one skill or many: every policy by name, the trainer's state beside them."""
    train_run(load_config(name, TINY + ["run.threads=1"]), tmp_path / name, echo=lambda line: None,
              make_plots_at_end=False, stop_after_updates=1)
    data = torch.load(tmp_path / name / "checkpoints" / "latest.pt", weights_only=True)
    assert data["format"] == FORMAT and set(data["policies"]) == policies
    assert data["skill"] == (None if name == "multiskill" else "walk") and data["updates"] == 1
    for policy in data["policies"].values():
        assert {"model", "optimizer", "normalizer", "return_stats", "ppo", "env_steps", "updates"} <= set(policy)


def test_a_policy_file_of_the_single_skill_format_before_loads_and_acts_the_same(tmp_path):
    """A policy file as ``export-policy`` wrote it before the one format (edubiped-ppo-v1: the
    policy's model and normaliser at the top level) loads as one of today's."""
    from edubiped.rl.checkpoints import SINGLE_SKILL_V1, load_policy, policy_state, shipped_policy_path

    shipped = load_checkpoint(shipped_policy_path("walk"))
    state = policy_state(shipped, "walk")
    old = {"format": SINGLE_SKILL_V1, "model": state["model"], "normalizer": state["normalizer"],
           "obs_dim": shipped["obs_dim"], "act_dim": shipped["act_dim"], "config": shipped["config"], "skill": "walk",
           "env": "biped", "env_steps": shipped["env_steps"]}
    torch.save(old, tmp_path / "walk_v1.pt")
    before, now = load_policy(tmp_path / "walk_v1.pt"), load_policy(shipped_policy_path("walk"))
    obs = np.random.default_rng(0).normal(size=(20, now.obs_dim)).astype(np.float32)
    assert np.array_equal(before.act(obs), now.act(obs)) and before.metadata["skill"] == "walk"
