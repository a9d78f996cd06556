"""`edubiped sweep` and the trial runners (edubiped.cluster): the grid and its folders, the summary,
resume (finished trials skipped, an interrupted one continued to the same numbers), a failing trial
retried then reported while the others finish, side by side, one-line errors before anything trains,
and, where Ray is installed and a network namespace can be made, the same on a local Ray cluster."""
import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from click.testing import CliRunner

from edubiped.cli import main
from edubiped.config import ConfigError
from edubiped.rl.metrics import read_metrics
from edubiped.experiments.sweep import expand, parse_grid, run_sweep

TOY = ["run.env=toy", "ppo.buffer_size=512", "ppo.batch_size=256", "ppo.num_layers=1", "ppo.hidden_units=16",
       "run.torch_threads=1", "env.num_agents=4"]
GRID = ["ppo.learning_rate=1e-3,3e-4", "ppo.gamma=0.99,0.9"]
NAMES = ["learning_rate=0.001__gamma=0.99", "learning_rate=0.001__gamma=0.9",
         "learning_rate=0.0003__gamma=0.99", "learning_rate=0.0003__gamma=0.9"]
TIMING = {"rollout_seconds", "update_seconds", "steps_per_second", "wall_seconds"}


def sweep(results_dir, grid=GRID, **kwargs):
    lines = []
    kwargs = {"seeds": 1, "steps": 1024, "slice_steps": 512, "echo": lines.append, **kwargs}
    rows = run_sweep("stand", grid, results_dir=results_dir, run_id="s", overrides=TOY, **kwargs)
    return rows, lines


def numbers(run_dir):
    """Every metrics.csv number that does not measure time, as text (NaN equals NaN): what the same
    seed must reproduce."""
    return [{k: repr(v) for k, v in row.items() if k not in TIMING} for row in read_metrics(run_dir)]


# Faults, injected through run_sweep's slice_function (module level: a Ray worker imports it by name).
def faulty_slice(task, run_dir):
    """train_slice, except (EDUBIPED_TEST_FAULTS = folder[:die]): learning_rate=0.001__gamma=0.9 fails
    its second slice's first attempt (raises, or with :die its worker process exits); the
    learning_rate=0.0003__gamma=0.99 trial fails every attempt of its second slice."""
    from edubiped.cluster.trial import train_slice

    folder, _, mode = os.environ["EDUBIPED_TEST_FAULTS"].partition(":")
    second = task.stop_at_env_steps > 512
    if second and task.key.startswith("learning_rate=0.001__gamma=0.9/"):
        marker = Path(folder) / "failed_once"
        if not marker.exists():
            marker.write_text("x")
            if mode == "die":
                os._exit(3)
            raise RuntimeError("injected fault, once")
    if second and task.key.startswith("learning_rate=0.0003__gamma=0.99/"):
        raise RuntimeError("injected fault, every time")
    return train_slice(task, run_dir)


def interrupting_slice(task, run_dir):
    """Ctrl-C during the second slice of learning_rate=0.001__gamma=0.9."""
    from edubiped.cluster.trial import train_slice

    if task.stop_at_env_steps > 512 and task.key.startswith("learning_rate=0.001__gamma=0.9/"):
        raise KeyboardInterrupt
    return train_slice(task, run_dir)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The 2 x 2 grid trained once, uninterrupted, one trial after another: the numbers to match.
    Made on this machine in this run, so "the same numbers" holds on any CPU."""
    root = tmp_path_factory.mktemp("reference")
    ray_before = "ray" in sys.modules
    rows, lines = sweep(root)
    assert ray_before or "ray" not in sys.modules  # trials on this machine never import Ray
    return root / "s", rows, lines


def test_grid_expansion_and_folder_names():
    grid = parse_grid(["ppo.learning_rate=1e-4,3e-4", "env.target_velocity=[0.5,1.0],1.2", 'env.skill="walk"'])
    assert grid == [("ppo.learning_rate", [1e-4, 3e-4]), ("env.target_velocity", [[0.5, 1.0], 1.2]),
                    ("env.skill", ["walk"])]
    combinations = expand(grid)
    assert [c["name"] for c in combinations] == [
        "learning_rate=0.0001__target_velocity=0.5_1.0__skill=walk", "learning_rate=0.0001__target_velocity=1.2__skill=walk",
        "learning_rate=0.0003__target_velocity=0.5_1.0__skill=walk", "learning_rate=0.0003__target_velocity=1.2__skill=walk"]
    assert combinations[0]["overrides"] == ["ppo.learning_rate=0.0001", "env.target_velocity=[0.5, 1.0]",
                                            'env.skill="walk"']
    # two keys of the same name in different tables keep their table in the name
    both = expand(parse_grid(["env.target_velocity=1.0", "curriculum.enabled=true,false"]))
    assert [c["name"] for c in both] == ["target_velocity=1.0__enabled=true", "target_velocity=1.0__enabled=false"]


@pytest.mark.parametrize("specs, says", [
    ([], "empty grid"),
    (["ppo.gamma="], "no empty value"),
    (["ppo.gamma=0.9,,0.99"], "no empty value"),
    (["ppo.lr=1e-3,1e-4"], "unknown key ppo.lr; valid [ppo] keys: gamma"),
    (["optimiser.lr=1"], "unknown table 'optimiser'"),
    (["ppo.gamma=0.9", "ppo.gamma=0.99"], "given twice"),
    (["ppo.gamma=0.9,0.9"], "a value is given twice"),
    (["run.seed=1,2"], "--seeds"),
])
def test_a_bad_grid_is_one_line(specs, says):
    with pytest.raises(ConfigError) as error:
        expand(parse_grid(specs))
    assert says in str(error.value) and "\n" not in str(error.value)


def test_bad_values_are_one_line_before_anything_trains(tmp_path):
    runner = CliRunner()
    base = ["sweep", "stand", "--results-dir", str(tmp_path), "--steps", "512", *sum((["--set", s] for s in TOY), [])]
    for grid, says in ((["--grid", "ppo.num_epoch=2,1.5"], "ppo.num_epoch = 1.5 has the wrong type; valid: an int > 0"),
                       (["--grid", "ppo.gamma=0.9,1.5"], "ppo.gamma = 1.5 is out of range; valid: a float in [0, 1]"),
                       (["--grid", "env.dimension=2,3"], "unknown toy env key(s) ['dimension']"),
                       ([], "empty grid")):
        result = runner.invoke(main, base + grid)
        assert result.exit_code == 2 and says in result.output, result.output
        assert len(result.output.strip().splitlines()[-1]) > 0 and "Traceback" not in result.output
    assert not list(tmp_path.rglob("trial.json")) and not list(tmp_path.rglob("config.toml"))  # nothing trained


def test_a_sweep_trains_every_combination_and_seed_and_summarises(tmp_path, reference):
    root, rows, lines = reference
    assert [row["combination"] for row in rows] == NAMES and all(row["seeds"] == 1 for row in rows)
    for name in NAMES:
        run_dir = root / name / "seed_0"
        assert read_metrics(run_dir)[-1]["env_steps"] == 1024 and (run_dir / "checkpoints" / "latest.pt").exists()
        assert json.loads((run_dir / "trial.json").read_text())["env_steps"] == 1024
    trials = list(csv.DictReader(open(root / "trials.csv")))
    assert [t["status"] for t in trials] == ["done"] * 4 and trials[0]["ppo.learning_rate"] == "0.001"
    summary = list(csv.DictReader(open(root / "summary.csv")))
    assert [row["combination"] for row in summary] == NAMES
    first = read_metrics(root / NAMES[0] / "seed_0")
    finite = [row["mean_return"] for row in first if row["mean_return"] == row["mean_return"]]
    assert float(summary[0]["final_return_mean"]) == pytest.approx(sum(finite[-5:]) / len(finite[-5:]), rel=1e-5)
    assert (root / "curves.png").stat().st_size > 1000 and "| 0.001 | 0.99 | 1 | 1,024 |" in (root / "summary.md").read_text()
    assert lines[0].startswith("sweep stand: 4 combinations") and lines[-9].startswith("done:") and lines[-4].startswith("| 0.001 | 0.99 |")


def test_seeds_give_separate_runs_and_a_spread(tmp_path):
    rows, _ = sweep(tmp_path, grid=["ppo.learning_rate=1e-3"], seeds=2, steps=512)
    assert rows[0]["seeds"] == 2 and rows[0]["final_return_spread"] > 0  # two seeds, two different runs
    assert numbers(tmp_path / "s" / "learning_rate=0.001" / "seed_0") != numbers(tmp_path / "s" / "learning_rate=0.001" / "seed_1")


def test_resume_skips_finished_trials_and_continues_an_interrupted_one(tmp_path, reference):
    with pytest.raises(KeyboardInterrupt):
        sweep(tmp_path, slice_function=interrupting_slice)
    root = tmp_path / "s"
    interrupted = root / NAMES[1] / "seed_0"
    assert json.loads((root / NAMES[0] / "seed_0" / "trial.json").read_text())["env_steps"] == 1024  # kept
    assert json.loads((interrupted / "trial.json").read_text())["env_steps"] == 512
    assert [t["status"] for t in csv.DictReader(open(root / "trials.csv"))] == ["done", "to do", "to do", "to do"]
    rows, lines = sweep(tmp_path)
    trained = [line for line in lines if line.startswith("[")]
    assert "(1 finished already)" in lines[0] and not any(NAMES[0] + "/" in line for line in trained)
    assert sum(NAMES[1] + "/" in line for line in trained) == 1  # only its second slice
    for name in NAMES:  # the same numbers as the uninterrupted reference, the resumed trial included
        assert numbers(root / name / "seed_0") == numbers(reference[0] / name / "seed_0")


def test_a_failing_trial_is_retried_then_reported_while_the_others_finish(tmp_path, monkeypatch, reference):
    monkeypatch.setenv("EDUBIPED_TEST_FAULTS", str(tmp_path))
    rows, lines = sweep(tmp_path, retries=1, slice_function=faulty_slice)
    assert any(line.startswith(f"{NAMES[1]}/seed_0: failed (attempt 1 of 2): RuntimeError: injected fault, once")
               for line in lines)
    assert any(line.startswith(f"{NAMES[2]}/seed_0: given up after 2 attempts: RuntimeError: injected fault, every time")
               for line in lines)
    assert any(line.startswith("given up: " + NAMES[2]) for line in lines)  # again in the closing summary
    root = tmp_path / "s"
    trials = {t["combination"]: t for t in csv.DictReader(open(root / "trials.csv"))}
    assert [trials[name]["status"] for name in NAMES] == ["done", "done", "failed", "done"]
    assert "every time" in trials[NAMES[2]]["error"] and trials[NAMES[2]]["attempts"] == "2"
    assert [row["combination"] for row in rows] == [NAMES[0], NAMES[1], NAMES[3]]
    assert list(rows.given_up) == [f"{NAMES[2]}/seed_0"]  # the command exits 1 for it
    rows, lines = sweep(tmp_path)  # fixed: the given-up trial continues from its first slice's checkpoint
    assert [row["combination"] for row in rows] == NAMES
    for name in NAMES:
        assert numbers(root / name / "seed_0") == numbers(reference[0] / name / "seed_0")


def test_side_by_side_gives_the_same_numbers_with_the_cores_split(tmp_path, reference):
    rows, lines = sweep(tmp_path, grid=["ppo.learning_rate=1e-3", "ppo.gamma=0.99,0.9"], parallel=2)
    assert "2 trials side by side with 1 thread(s) each" in lines[0]
    for name in NAMES[:2]:
        run_dir = tmp_path / "s" / name / "seed_0"
        assert numbers(run_dir) == numbers(reference[0] / name / "seed_0")
        assert "threads = 1" in (run_dir / "config.toml").read_text()


def test_ray_asked_for_without_ray_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed: import ray raises ImportError
    for command in (["sweep", "stand", "--grid", "ppo.gamma=0.9,0.99", *sum((["--set", s] for s in TOY), [])],
                    ["experiment", "curriculum", "--steps", "512"]):
        result = CliRunner().invoke(main, [*command, "--results-dir", str(tmp_path), "--ray"])
        assert result.exit_code == 1 and 'pip install -e ".[cluster]"' in result.output, result.output
        assert len(result.output.strip().splitlines()) == 1
    assert not list(tmp_path.rglob("config.toml"))


def test_an_unreachable_ray_address_is_one_line(tmp_path):
    pytest.importorskip("ray")
    result = CliRunner().invoke(main, ["sweep", "stand", "--grid", "ppo.gamma=0.9", "--results-dir", str(tmp_path),
                                       *sum((["--set", s] for s in TOY), []), "--ray", "127.0.0.1:1"])
    assert result.exit_code == 1 and "cannot reach a Ray cluster at '127.0.0.1:1'" in result.output, result.output
    assert not list(tmp_path.rglob("config.toml"))


RAY_SCRIPT = """
import json, os, sys
from test_sweep import faulty_slice, sweep
from pathlib import Path
root = Path(sys.argv[1])
os.environ["EDUBIPED_TEST_FAULTS"] = f"{root}:die"
out = {}
out["first"] = sweep(root, ray_address="", retries=1, slice_function=faulty_slice)[1]
out["second"] = sweep(root, ray_address="")[1]
print("RESULT " + json.dumps(out))
"""


def _netns_ok():
    return shutil.which("unshare") and subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0


def test_on_a_local_ray_cluster_the_same_numbers_retries_and_resume(tmp_path, reference):
    """A real Ray cluster in a network namespace of its own (loopback only, 2 CPUs): the 2 x 2 grid,
    a worker that dies once (retried), a trial that always fails its second slice (given up, the
    others finish), then the same command again: finished trials skipped, the given-up one continued
    from its checkpoint shipped to the worker; every trial's numbers as on this machine, one by one."""
    pytest.importorskip("ray")
    if not _netns_ok():
        pytest.skip("cannot make a network namespace here (unshare -n needs root)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]),
           "RAY_USAGE_STATS_ENABLED": "0"}
    script = tmp_path / "ray_sweep.py"
    script.write_text(textwrap.dedent(RAY_SCRIPT))
    done = subprocess.run(["timeout", "300", "unshare", "-n", "sh", "-c",
                           f'ip link set lo up && exec "{sys.executable}" "{script}" "{tmp_path}"'],
                          capture_output=True, text=True, env=env, timeout=330)
    result = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    assert done.returncode == 0 and result, done.stdout[-3000:] + done.stderr[-3000:]
    out = json.loads(result[0][len("RESULT "):])
    first, second = out["first"], out["second"]
    assert "on Ray (local: 2 CPUs, 1 node(s)), 1 CPU(s) per trial" in first[0]
    assert any(line.startswith(f"{NAMES[1]}/seed_0: failed (attempt 1 of 2): WorkerCrashedError") for line in first)
    assert any(line.startswith(f"{NAMES[2]}/seed_0: given up after 2 attempts: RuntimeError") for line in first)
    assert "(3 finished already)" in second[0]
    assert [line.split("] ")[1].split(" at ")[0] for line in second if line.startswith("[")] == [f"{NAMES[2]}/seed_0"]
    for name in NAMES:
        run_dir = tmp_path / "s" / name / "seed_0"
        assert numbers(run_dir) == numbers(reference[0] / name / "seed_0")
        assert (run_dir / "checkpoints" / "latest.pt").exists() and (run_dir / "config.toml").exists()


@pytest.mark.slow
def test_an_experiment_on_a_local_ray_cluster_matches_the_local_one(tmp_path):
    """`edubiped experiment curriculum --ray` (tiny, the biped): the same evaluation rows and metrics as
    the same experiment run here, its run folders complete on this machine."""
    pytest.importorskip("ray")
    if not _netns_ok():
        pytest.skip("cannot make a network namespace here (unshare -n needs root)")
    tiny = sum((["--set", s] for s in TOY[1:]), [])  # the biped, tiny networks
    args = ["experiment", "curriculum", "--steps", "1024", "--seeds", "1", "--eval-every", "512",
            "--eval-episodes", "1", "--eval-seconds", "0.3", *tiny]
    local = CliRunner().invoke(main, [*args, "--results-dir", str(tmp_path / "local")])
    assert local.exit_code == 0, local.output
    command = " ".join(f"'{a}'" for a in [sys.executable, "-m", "edubiped", *args, "--results-dir",
                                          str(tmp_path / "ray"), "--ray"])
    done = subprocess.run(["timeout", "300", "unshare", "-n", "sh", "-c", f"ip link set lo up && exec {command}"],
                          capture_output=True, text=True, env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}, timeout=330)
    assert done.returncode == 0 and "on Ray (local" in done.stdout, done.stdout[-3000:] + done.stderr[-3000:]
    for arm in ("curriculum", "no_curriculum"):
        here, there = (tmp_path / where / "curriculum" / arm / "seed_0" for where in ("local", "ray"))
        assert numbers(here) == numbers(there)
        rows = [[{k: v for k, v in row.items() if k != "wall_seconds"} for row in csv.DictReader(open(d / "eval.csv"))]
                for d in (here, there)]
        assert rows[0] == rows[1] and len(rows[0]) == 2
        assert (there / "checkpoints" / "latest.pt").exists()
