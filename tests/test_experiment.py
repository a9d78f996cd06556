"""`edubiped experiment`: every arm and seed trained in slices, evaluated unassisted after each, a
summary, and a second call that resumes (skips what is done)."""
import csv

import pytest
from click.testing import CliRunner

from edubiped.cli import main
from edubiped.experiments.experiment import run_experiment

TINY = ["ppo.buffer_size=512", "ppo.batch_size=256", "ppo.num_layers=1", "ppo.hidden_units=16",
        "run.torch_threads=1", "env.num_agents=4"]


def test_a_tiny_experiment_runs_summarises_and_resumes(tmp_path):
    lines = []
    rows = run_experiment("curriculum", steps=1024, seeds=1, results_dir=tmp_path, eval_every=512, eval_episodes=2,
                          eval_seconds=0.3, echo=lines.append, extra_overrides=TINY)
    root = tmp_path / "curriculum"
    for arm in ("curriculum", "no_curriculum"):
        evals = list(csv.DictReader(open(root / arm / "seed_0" / "eval.csv")))
        assert [int(float(row["env_steps"])) for row in evals] == [512, 1024]
        assert all(float(row["mean_time_alive"]) <= 0.3 + 1e-6 for row in evals)
    assert {row["arm"] for row in rows} == {"curriculum", "no_curriculum"}
    assert (root / "summary.md").exists() and (root / "curves.png").exists()
    assert not (root / "no_curriculum" / "seed_0" / "curriculum.csv").exists()  # that arm has no curriculum
    assert sum("[" in line and "survive" in line for line in lines) == 4  # 2 arms x 2 slices trained
    again = []
    run_experiment("curriculum", steps=1024, seeds=1, results_dir=tmp_path, eval_every=512, eval_episodes=2,
                   eval_seconds=0.3, echo=again.append, extra_overrides=TINY)
    assert not any(line.startswith("[") for line in again)  # everything was done: nothing trained again
    assert again[-3].startswith("done:") and "seeds walk unassisted" in again[-1]  # the summary's headline


def test_an_unknown_experiment_is_a_usage_error():
    result = CliRunner().invoke(main, ["experiment", "sprint"])
    assert result.exit_code == 2 and "curriculum" in result.output


def test_a_resumed_run_keeps_its_own_config(tmp_path):
    """A slice after an edit of the shipped config (here: a different override) continues with the
    run's own config.toml, and says so once per run; a longer --steps still extends the run."""
    run_experiment("curriculum", steps=512, seeds=1, results_dir=tmp_path, eval_every=512, eval_episodes=1,
                   eval_seconds=0.3, echo=lambda line: None, extra_overrides=TINY)
    lines = []
    run_experiment("curriculum", steps=1024, seeds=1, results_dir=tmp_path, eval_every=512, eval_episodes=1,
                   eval_seconds=0.3, echo=lines.append, extra_overrides=[*TINY, "curriculum.milestone_time=7.25"])
    notes = [line for line in lines if line.startswith("note:")]
    assert len(notes) == 2 and all("curriculum.milestone_time" in note for note in notes)  # once per run (2 arms)
    from edubiped.rl.runs import load_run_config

    own = load_run_config(tmp_path / "curriculum" / "curriculum" / "seed_0")
    assert own["curriculum"]["milestone_time"] != 7.25 and own["ppo"]["max_steps"] == 512
    evals = list(csv.DictReader(open(tmp_path / "curriculum" / "curriculum" / "seed_0" / "eval.csv")))
    assert [int(float(row["env_steps"])) for row in evals] == [512, 1024]


def test_progress_counts_the_slices_and_ends_with_the_headline(tmp_path):
    import io

    from edubiped.progress import Progress

    out = io.StringIO()
    progress = Progress(unit="slices", desc="experiment curriculum", stream=out, message_stream=out,
                        interactive=False, unit_scale=False)
    run_experiment("curriculum", steps=512, seeds=1, results_dir=tmp_path, eval_every=512, eval_episodes=1,
                   eval_seconds=0.3, extra_overrides=TINY, progress=progress)
    text = out.getvalue()
    assert "[1/2] curriculum seed 0" in text and "[2/2] no_curriculum seed 0" in text and "left" in text
    assert "done:" in text and "no_curriculum: 0/1 seeds walk unassisted" in text


MULTISKILL_TINY = ["env.num_agents=4", "ppo.buffer_size=128", "ppo.batch_size=64", "ppo.num_layers=1",
                   "ppo.hidden_units=16", "run.threads=1", "curriculum.enabled=false"]


def _first_layer(path, policy=None):
    from edubiped.rl.checkpoints import load_checkpoint, policy_state

    return policy_state(load_checkpoint(path), policy)["model"]["actor_mean.0.weight"]


def test_the_multiskill_experiment_side_by_side_every_arm_started_from_a_walker(tmp_path):
    """`experiment multiskill --parallel 2 --initialize-from ...`: the four arms on the shared runner,
    each policy starting from a (tiny) walker's weights, one evaluation under switching each."""
    import torch

    from edubiped.config import load_config
    from edubiped.experiments.multiskill_experiment import ARMS
    from edubiped.rl.training import train_run

    walker = tmp_path / "walker"  # another seed than the arms': its weights are not theirs by chance
    # without walk.toml's gait clock, as multiskill.toml: the same observation
    train_run(load_config("walk", [*MULTISKILL_TINY, "ppo.max_steps=128", "run.seed=7", "env.gait_period=0.0"]),
              walker, echo=lambda line: None)
    lines = []
    paper_arms = [arm for arm in ARMS if not arm.startswith("commands_")]  # multiskill.toml's, no commands
    rows = run_experiment("multiskill", steps=128, seeds=1, results_dir=tmp_path, eval_every=128, eval_episodes=2,
                          eval_seconds=0.5, echo=lines.append, extra_overrides=MULTISKILL_TINY, parallel=2,
                          initialize_from=[f"{policy}={walker}" for policy in ("walk", "stand", "shared")],
                          arms=paper_arms)
    assert {row["arm"] for row in rows} == set(paper_arms) and len(paper_arms) == 4
    assert "2 trials side by side" in lines[0] and sum("starts from" in line for line in lines) == 7  # 3 x 2 + 1
    start = _first_layer(walker / "checkpoints" / "latest.pt")
    for arm in paper_arms:
        run_dir = tmp_path / "multiskill" / arm / "seed_0"
        assert len(list(csv.DictReader(open(run_dir / "eval.csv")))) == 1
        for policy in (("shared",) if arm == "switched_reward" else ("stand", "walk")):
            # one small update away from the walker, far from a fresh network of seed 0
            assert torch.allclose(_first_layer(run_dir / "checkpoints" / "latest.pt", policy), start, atol=0.02)
    again = []
    run_experiment("multiskill", steps=256, seeds=1, results_dir=tmp_path, eval_every=128, eval_episodes=2,
                   eval_seconds=0.5, echo=again.append, extra_overrides=MULTISKILL_TINY,
                   initialize_from=[f"walk={walker}"], arms=paper_arms)
    assert not any("starts from" in line for line in again)  # every trial resumed from its own checkpoint


def test_the_players_biped_as_two_policies_and_as_one_that_sees_the_commands(tmp_path):
    """`experiment multiskill --arms commands_two_policies,commands_one_policy`: joystick_stand.toml
    as a policy per skill and as one policy for both, each evaluated under switching; an arm the
    experiment lacks is refused in one line that names the valid ones."""
    from edubiped.config import ConfigError
    from edubiped.rl.checkpoints import load_checkpoint
    from edubiped.rl.runs import load_run_config

    arms = ["commands_two_policies", "commands_one_policy"]
    rows = run_experiment("multiskill", steps=128, seeds=1, results_dir=tmp_path, eval_every=128, eval_episodes=2,
                          eval_seconds=0.5, echo=lambda line: None, extra_overrides=MULTISKILL_TINY, arms=arms)
    assert [row["arm"] for row in rows] == arms
    root = tmp_path / "multiskill"
    assert not (root / "two_policies").exists()  # the arms not asked for do not train
    for arm, policies in zip(arms, (["stand", "walk"], ["shared"])):
        run_dir = root / arm / "seed_0"
        config = load_run_config(run_dir)
        assert config["multiskill"]["skill_env"]["walk"]["reward"] == "joystick_tracking"  # joystick_stand.toml's
        assert sorted(load_checkpoint(run_dir / "checkpoints" / "latest.pt")["policies"]) == policies
    with pytest.raises(ConfigError, match="has no arm 'both'; valid: two_policies, .*commands_one_policy"):
        run_experiment("multiskill", steps=128, seeds=1, results_dir=tmp_path, arms=["both"])


def test_initialize_from_names_a_policy_of_the_arms(tmp_path):
    from edubiped.config import ConfigError, load_config
    from edubiped.experiments.experiment import EXPERIMENTS, initial_checkpoints

    configs = {arm: load_config("multiskill", [*MULTISKILL_TINY, *overrides])
               for arm, overrides in {"two": [], "shared": ['multiskill.policy="shared"']}.items()}
    for bad in ("run=results/x", "results/x", "jump=results/x"):
        with pytest.raises(ConfigError, match="expected POLICY=RUN with POLICY one of shared, stand, walk"):
            initial_checkpoints(configs, [bad], tmp_path)
    single = {arm: load_config("walk", overrides) for arm, overrides in EXPERIMENTS["curriculum"]["arms"].items()}
    with pytest.raises(ConfigError, match="give one RUN"):
        initial_checkpoints(single, ["walk=a", "stand=b"], tmp_path)
    assert initial_checkpoints(single, [], tmp_path) == {arm: {} for arm in single}
    from edubiped.rl.training import train_run

    train_run(load_config("walk", [*MULTISKILL_TINY, "ppo.max_steps=128"]), tmp_path / "w", echo=lambda line: None)
    latest = tmp_path / "w" / "checkpoints" / "latest.pt"
    assert initial_checkpoints(single, [str(tmp_path / "w")], tmp_path) == {arm: {"": latest} for arm in single}


def test_eval_rows_keep_their_counts_exact_when_rewritten(tmp_path):
    """Every slice rewrites eval.csv from the rows read back (as floats): a count of 7 digits stays
    the integer it was, not 1.01581e+06."""
    from edubiped.experiments.experiment import read_rows, write_rows

    path = tmp_path / "eval.csv"
    write_rows(path, [{"env_steps": 1015808, "mean_forward_speed": 0.7391234567}], ("env_steps", "mean_forward_speed"))
    write_rows(path, read_rows(path), ("env_steps", "mean_forward_speed"))
    assert path.read_text().splitlines()[1] == "1015808,0.739123"
