"""Training that shares a machine and a disk safely (toy env, seconds each): one trainer per run
folder, stale locks taken over, a full disk or SIGTERM loses nothing, checkpoint retention,
thread counts that reach numba and torch."""
import errno
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numba
import pytest
import torch
from click.testing import CliRunner

from edubiped.cli import main
from edubiped.files import WriteError, atomic_write
from edubiped.rl import checkpoints as checkpoints_module
from edubiped.rl import ppo as ppo_module
from edubiped.rl.checkpoints import load_checkpoint, policy_state
from edubiped.rl.metrics import read_metrics
from edubiped.rl.runlock import RunLock, RunLocked, read_lock

TOY = ["--set", "run.env=toy", "--set", "ppo.buffer_size=512", "--set", "ppo.batch_size=128",
       "--set", "ppo.num_layers=2", "--set", "ppo.hidden_units=32", "--set", "run.torch_threads=1",
       "--set", "run.checkpoint_interval=1024", "--set", "env.skill=reach",
       "--set", "ppo.learning_rate_schedule=constant", "--set", "ppo.log_std_schedule=learned"]


def train(tmp_path, *args):
    return CliRunner().invoke(main, ["train", "walk", "--results-dir", str(tmp_path), *TOY, *args],
                              catch_exceptions=False)


def dead_pid():
    """The PID of a process that has exited (and been reaped)."""
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def assert_same_run(a, b):
    """Run folders a and b end with the same weights and logged the same returns."""
    wa = policy_state(load_checkpoint(a / "checkpoints" / "latest.pt"))["model"]
    wb = policy_state(load_checkpoint(b / "checkpoints" / "latest.pt"))["model"]
    assert all(torch.equal(wa[key], wb[key]) for key in wa)
    assert [r["mean_return"] for r in read_metrics(a)] == \
        pytest.approx([r["mean_return"] for r in read_metrics(b)], nan_ok=True)


def test_a_held_run_folder_refuses_a_second_trainer(tmp_path):
    assert train(tmp_path, "--run-id", "r", "--max-steps", "512").exit_code == 0
    with RunLock(tmp_path / "r"):  # this process holds it, as another trainer would
        holder = read_lock(tmp_path / "r")
        for extra in ([], ["--resume"], ["--force"]):
            result = train(tmp_path, "--run-id", "r", "--max-steps", "1024", *extra)
            assert result.exit_code == 1, (extra, result.output)
            line = result.output.strip().splitlines()[-1]
            assert f"PID {os.getpid()}" in line and holder["host"] in line and "in use" in line, line
        with pytest.raises(RunLocked):
            RunLock(tmp_path / "r").acquire()
    assert not (tmp_path / "r" / ".lock").exists()  # released
    assert len(read_metrics(tmp_path / "r")) == 1  # nothing the refused trainers could have written


def test_a_stale_lock_is_taken_over_and_said_so(tmp_path):
    run = tmp_path / "s"
    run.mkdir()
    (run / ".lock").write_text(f'{{"pid": {dead_pid()}, "host": "{os.uname().nodename}", "started": "then"}}')
    result = train(tmp_path, "--run-id", "s", "--max-steps", "512")
    assert result.exit_code == 0, result.output
    assert "took over the lock" in result.output and "no longer runs" in result.output
    assert not (run / ".lock").exists()


def test_a_lock_from_another_host_is_not_taken(tmp_path):
    run = tmp_path / "o"
    run.mkdir()
    (run / ".lock").write_text('{"pid": 1, "host": "elsewhere", "started": "then"}')
    result = train(tmp_path, "--run-id", "o", "--max-steps", "512")
    assert result.exit_code == 1 and "elsewhere" in result.output and "delete" in result.output


def test_force_keeps_the_lock_it_holds(tmp_path):
    assert train(tmp_path, "--run-id", "f", "--max-steps", "512").exit_code == 0
    assert train(tmp_path, "--run-id", "f", "--max-steps", "512", "--force").exit_code == 0
    assert len(read_metrics(tmp_path / "f")) == 1


def test_no_space_during_a_checkpoint_keeps_the_last_good_one(tmp_path, monkeypatch):
    """The third save fails half-way, as torch does on a full disk: one line naming the file and
    what to do, no temp file, the previous latest.pt intact; --resume then continues exactly."""
    assert train(tmp_path, "--run-id", "straight", "--max-steps", "2048").exit_code == 0
    real_save = torch.save
    calls = {"n": 0}

    def full_disk(obj, path, *args, **kwargs):
        calls["n"] += Path(path).name == ".latest.pt.tmp"
        if calls["n"] == 3:  # the third update's latest.pt
            Path(path).write_bytes(b"half a checkpoint")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(obj, path, *args, **kwargs)

    monkeypatch.setattr(checkpoints_module.torch, "save", full_disk)
    result = CliRunner().invoke(main, ["train", "walk", "--results-dir", str(tmp_path), *TOY, "--run-id", "full",
                                       "--max-steps", "2048"])
    assert result.exit_code == 1
    line = result.output.strip().splitlines()[-1]
    assert "latest.pt" in line and "no space left" in line and "--resume" in line, line
    assert not list((tmp_path / "full").rglob("*.tmp")), "a temp file was left behind"
    kept = load_checkpoint(tmp_path / "full" / "checkpoints" / "latest.pt")
    assert kept["updates"] == 2  # the last good one
    monkeypatch.setattr(checkpoints_module.torch, "save", real_save)
    assert train(tmp_path, "--run-id", "full", "--resume").exit_code == 0
    assert_same_run(tmp_path / "straight", tmp_path / "full")


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "metrics.csv"
    target.write_text("old")

    def fails(tmp):
        Path(tmp).write_text("new, half")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 64 vs 0")

    with pytest.raises(WriteError, match=r"could not write .*metrics.csv: .*; "):
        atomic_write(target, fails)
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["metrics.csv"]


def test_sigterm_saves_and_resume_matches(tmp_path, monkeypatch):
    assert train(tmp_path, "--run-id", "straight", "--max-steps", "2048").exit_code == 0
    original = ppo_module.PPOTrainer.train_one_update
    calls = {"n": 0}

    def terminated_in_the_third_update(self):
        calls["n"] += 1
        if calls["n"] == 3:
            os.kill(os.getpid(), signal.SIGTERM)  # the real signal, through the real handler
        return original(self)

    monkeypatch.setattr(ppo_module.PPOTrainer, "train_one_update", terminated_in_the_third_update)
    result = train(tmp_path, "--run-id", "cut", "--max-steps", "2048")
    assert result.exit_code == 143, result.output
    assert "interrupted (SIGTERM)" in result.output and "update 2" in result.output
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is put back
    monkeypatch.setattr(ppo_module.PPOTrainer, "train_one_update", original)
    assert train(tmp_path, "--run-id", "cut", "--resume").exit_code == 0
    assert_same_run(tmp_path / "straight", tmp_path / "cut")


def test_retention_keeps_the_newest_k_step_checkpoints(tmp_path):
    result = train(tmp_path, "--run-id", "k", "--max-steps", "3072", "--set", "run.checkpoint_interval=512",
                   "--set", "run.keep_checkpoints=2")
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (tmp_path / "k" / "checkpoints").iterdir())
    assert names == ["best.pt", "latest.pt", "step_2560.pt", "step_3072.pt"] or \
        names == ["latest.pt", "step_2560.pt", "step_3072.pt"], names


def test_threads_reach_numba_and_torch(tmp_path, monkeypatch):
    seen = []
    original = ppo_module.PPOTrainer.train_one_update

    def record(self):
        seen.append((numba.get_num_threads(), torch.get_num_threads()))
        return original(self)

    monkeypatch.setattr(ppo_module.PPOTrainer, "train_one_update", record)
    before = numba.get_num_threads(), torch.get_num_threads()
    try:
        assert train(tmp_path, "--run-id", "t", "--max-steps", "512", "--threads", "1").exit_code == 0
        assert seen == [(1, 1)]
        if numba.config.NUMBA_NUM_THREADS >= 2:
            seen.clear()
            assert train(tmp_path, "--run-id", "t2", "--max-steps", "512", "--threads", "2").exit_code == 0
            assert seen == [(2, 2)]
    finally:
        numba.set_num_threads(before[0])
        torch.set_num_threads(before[1])


def test_a_real_small_filesystem(tmp_path):
    """A 6 MB tmpfs: the checkpoints (about 1 MB each here) fill it; the run stops with one line and
    every file on it is whole. Needs root and mount (skipped elsewhere: the injected test above covers it)."""
    mount = tmp_path / "small"
    mount.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None or \
            subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mount)],
                           capture_output=True).returncode != 0:
        pytest.skip("mounting a small tmpfs needs root and mount")
    try:
        result = CliRunner().invoke(main, ["train", "walk", "--results-dir", str(mount), *TOY, "--run-id", "d",
                                           "--max-steps", "200000", "--set", "ppo.hidden_units=256",
                                           "--set", "run.checkpoint_interval=512"])
        assert result.exit_code == 1, result.output
        line = result.output.strip().splitlines()[-1]
        assert "could not write" in line and "space" in line and "--resume" in line, line
        assert not list(mount.rglob("*.tmp"))
        load_checkpoint(mount / "d" / "checkpoints" / "latest.pt")  # the last good one loads
    finally:
        unmounted = subprocess.run(["umount", str(mount)], capture_output=True).returncode == 0
        if not unmounted:
            subprocess.run(["umount", "-l", str(mount)], check=False)
    assert unmounted, "a file on the full filesystem was still open after the failed write"
