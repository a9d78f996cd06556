"""Run a policy with the Balance Assistant helping at a given scale, then alone, and compare.

    python examples/assisted_and_alone.py RUN [--scale 0.6] [--seconds 10] [--agents 4] [--quick]

RUN is a run folder trained with the curriculum (e.g. results/curriculum-3M/curriculum/seed_0), or
omitted for the shipped walk policy. For each case it prints how long the agents stayed up, their
mean forward speed, the pelvis pitch (negative: leaning back) and the assistant's mean forward
force. A policy that walks only while helped leans on the help: alone it falls within a second or
two, often backwards, against a push that is no longer there (docs/results.md).
--quick runs 1 s with 2 agents (the test suite's run).
"""
import argparse
import math

import numpy as np

from curriculum import Curriculum
from edubiped.envs import BipedVecEnv
from edubiped.rl.checkpoints import load_policy, shipped_policy_path


def run(policy, env_table, curriculum_table, scale, seconds, agents, seed=123):
    """(time alive s, mean forward speed m/s, mean pelvis pitch deg, mean assistant forward force N)."""
    curriculum = None
    if scale > 0.0:  # one lesson at this scale, milestones out of reach: the help stays as it is
        curriculum = Curriculum(dict(curriculum_table, enabled=True, lessons=[scale, 0.0], milestone_time=3600.0))
    env = BipedVecEnv(agents, config=env_table, curriculum=curriculum)
    obs, info = env.reset(seed=seed)
    alive = np.ones(agents, bool)
    speed, pitch, force, steps = [], [], [], 0
    for steps in range(1, math.ceil(seconds / env.control_dt) + 1):
        obs, _, terminated, truncated, info = env.step(policy.act(obs, deterministic=True))
        alive &= ~(terminated | truncated)
        if not alive.any():
            break
        w, x, y, z = env.scene.q[alive, 3:7].T
        speed.append(info["pelvis_velocity"][alive, 0].mean())
        pitch.append(np.degrees(np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))).mean())
        force.append(info["assist_wrench"][alive, 3].mean() if curriculum else 0.0)
    return steps * env.control_dt, float(np.mean(speed)), float(np.mean(pitch)), float(np.mean(force))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", nargs="?", help="a run folder (default: the shipped walk policy)")
    parser.add_argument("--scale", type=float, default=0.6, help="assistance scale in (0, 1] for the helped run")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--agents", type=int, default=4)
    parser.add_argument("--quick", action="store_true", help="1 s, 2 agents (the test suite's run)")
    args = parser.parse_args()
    if args.quick:
        args.seconds, args.agents = 1.0, 2
    policy = load_policy(args.run or shipped_policy_path("walk"), "latest")
    config = policy.metadata.get("config") or {}
    env_table = {k: v for k, v in config.get("env", {}).items() if k not in ("skill", "num_agents")}
    for scale in (args.scale, 0.0):
        alive, speed, pitch, force = run(policy, env_table, config.get("curriculum", {}), scale, args.seconds,
                                         args.agents)
        label = f"helped at scale {scale:g}" if scale else "alone"
        print(f"{label:>20}: up {alive:4.1f} s, forward speed {speed:+.2f} m/s, pelvis pitch {pitch:+5.1f} deg, "
              f"assistant's forward force {force:5.0f} N")


if __name__ == "__main__":
    main()
