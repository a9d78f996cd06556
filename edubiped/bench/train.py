"""`edubiped bench train`: end-to-end PPO speed (rollout + update) in env steps per second."""
import numba
import numpy as np
import torch

from edubiped.rl.runs import apply_threads
from edubiped.rl.training import make_env, make_trainer

def bench_training(config, steps=40960, echo=print):
    """Train for ``steps`` env steps (no files) and time rollouts and updates separately.

    The first call of the env (Numba compilation) is excluded by a few warm-up steps before timing.
    """
    rollout_threads = apply_threads(config)
    env = make_env(config, seed=config["run"]["seed"])
    trainer = make_trainer(config, env, rollout_threads)
    for _ in range(3):  # warm-up: JIT compilation and first-touch allocations
        obs, *_ = env.step(np.zeros((env.num_envs, trainer.act_dim), dtype=np.float32))
    trainer.state.obs = np.asarray(obs, dtype=np.float32)
    rollout_seconds = update_seconds = 0.0
    done_steps = 0
    while done_steps < steps:
        row = trainer.train_one_update()
        rollout_seconds += row["rollout_seconds"]
        update_seconds += row["update_seconds"]
        done_steps += trainer.steps_per_update
        echo(f"  {done_steps} steps: {row['steps_per_second']:.0f} steps/s")
    env.close()
    per = 20480 / done_steps
    return {
        "steps": done_steps,
        "num_agents": env.num_envs,
        "steps_per_second": done_steps / (rollout_seconds + update_seconds),
        "rollout_seconds": rollout_seconds * per,
        "update_seconds": update_seconds * per,
        "rollout_steps_per_second": done_steps / rollout_seconds,
        "torch_threads": torch.get_num_threads(),
        "numba_threads": numba.get_num_threads(),
        "network": f"{config['ppo']['num_layers']}x{config['ppo']['hidden_units']}",
        "buffer_size": trainer.steps_per_update,
        "env": config["run"]["env"],
        "skill": config["env"]["skill"],
    }
