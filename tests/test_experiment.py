"""`edubiped experiment`: every arm and seed trained in slices, evaluated unassisted after each, a
summary, and a second call that resumes (skips what is done)."""
import csv

from click.testing import CliRunner

from edubiped.cli import main
from edubiped.rl.experiment import run_experiment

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
    from edubiped.rl.training import load_run_config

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
