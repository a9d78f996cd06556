"""`edubiped bench train`: end-to-end PPO speed (rollout + update) in env steps per second, each
beside its floor.

The update's floor is its arithmetic at the rate of a matrix product of its own shapes, timed in the
same process with the same threads: F = epochs x minibatches x 6 B (passes_actor W_actor + W_critic)
floating-point operations a round (a linear layer of W = in x out weights costs 2 B W in the forward
pass and 4 B W in the backward pass for B samples; the actor runs once for the losses and, with the
mirror-symmetry loss, once more on the mirrored observations), so floor = F / rate.
The rollout's floor is the physics alone: the time of ``physics.step`` for one decision of every
agent (``decision_period`` sub-steps), times the decisions of a round.
"""
import time

import numba
import numpy as np
import torch

import physics
from edubiped.rl.runs import apply_threads
from edubiped.rl.training import make_env, make_trainer


def linear_weights(module):
    """Σ in x out over the linear layers of ``module``."""
    return sum(layer.in_features * layer.out_features for layer in module.modules()
               if isinstance(layer, torch.nn.Linear))


def update_flops(trainer):
    """Floating-point operations of one round's PPO update (module docstring)."""
    ppo, model = trainer.ppo, trainer.model
    minibatches = -(-trainer.steps_per_update // ppo["batch_size"])
    actor_passes = 2 if trainer.symmetry is not None else 1
    per_sample = 6 * (actor_passes * linear_weights(model.actor_mean) + linear_weights(model.critic))
    return ppo["num_epoch"] * minibatches * min(ppo["batch_size"], trainer.steps_per_update) * per_sample


def matmul_rate(batch, width, seconds=1.0):
    """FLOP/s of a (batch x width) @ (width x width) float32 product, timed for about ``seconds``."""
    a, b = torch.randn(batch, width), torch.randn(width, width)
    for _ in range(5):
        a @ b
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(20):
            a @ b
        count += 20
    return 2.0 * batch * width * width * count / (time.perf_counter() - start)


def physics_seconds_per_decision(env, repeats=50):
    """Seconds of ``physics.step`` for one decision of every agent of a biped env (None for another env)."""
    if not hasattr(env, "scene"):
        return None
    config = env.config
    physics.step(env.model, env.scene, config["physics_dt"], config["decision_period"])
    start = time.perf_counter()
    for _ in range(repeats):
        physics.step(env.model, env.scene, config["physics_dt"], config["decision_period"])
    return (time.perf_counter() - start) / repeats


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
    flops = update_flops(trainer)
    rate = matmul_rate(min(trainer.ppo["batch_size"], trainer.steps_per_update), trainer.ppo["hidden_units"])
    physics_seconds = physics_seconds_per_decision(env)
    env.close()
    per = 20480 / done_steps
    rounds = done_steps / trainer.steps_per_update
    return {
        "steps": done_steps,
        "num_agents": env.num_envs,
        "steps_per_second": done_steps / (rollout_seconds + update_seconds),
        "rollout_seconds": rollout_seconds * per,
        "update_seconds": update_seconds * per,
        "rollout_steps_per_second": done_steps / rollout_seconds,
        "update_gflop": flops / 1e9 * 20480 / trainer.steps_per_update,
        "matmul_gflops": rate / 1e9,
        "update_gflops": flops * rounds / update_seconds / 1e9,
        "update_floor_seconds": flops / rate * 20480 / trainer.steps_per_update,
        "rollout_floor_seconds": (physics_seconds * 20480 / env.num_envs) if physics_seconds else None,
        "torch_threads": torch.get_num_threads(),
        "numba_threads": numba.get_num_threads(),
        "network": f"{config['ppo']['num_layers']}x{config['ppo']['hidden_units']}",
        "buffer_size": trainer.steps_per_update,
        "env": config["run"]["env"],
        "skill": config["env"]["skill"],
    }
