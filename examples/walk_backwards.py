"""A third skill in one entry: walking backwards, next to stand and walk (docs/multiskill.md).

    python examples/walk_backwards.py [--seconds 2] [--quick]

``add_skill`` adds it to the skill table: the walk's reward terms (the velocity term -|v̄ - v̂| works
for a negative target as for a positive one), a speed range below zero, the walk's termination and
curriculum. Then the player's speed axis picks it for a negative speed, an env of three skills
rewards each agent by its own skill, and a multi-skill run trains a third policy with
``--set 'multiskill.skills=["stand", "walk", "walk_backwards"]'``. No learning here: the agents hold
the ready stance (action 0), so the reward shows what each skill asks. --quick runs 0.5 s (the test
suite's run).
"""
import argparse

import numpy as np

from edubiped.config import load_config
from edubiped.envs import OBSERVATION_SLICES, BipedVecEnv, rewards
from edubiped.envs.controller import PlayerInput
from edubiped.envs.skills import Skill, add_skill
from edubiped.rl.multiskill import check_multiskill, policy_names

# The one configuration entry.
add_skill(Skill("walk_backwards", reward=rewards.WALK, target_velocity=-0.5, speed_range=(-0.8, -0.3),
                termination_height=0.55, termination_angle=60.0, curriculum="walk"))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--quick", action="store_true", help="0.5 s (the test suite's run)")
    args = parser.parse_args()
    if args.quick:
        args.seconds = 0.5
    skills = ("stand", "walk", "walk_backwards")

    player = PlayerInput(skills)
    for speed in (0.0, 1.0, -0.5, -2.0):
        print(f"player's speed axis {speed:+.1f} m/s -> skill {player.choose(speed)[0]!r}, target "
              f"{player.choose(speed)[1]:+.2f} m/s")

    env = BipedVecEnv(3, skill="stand", skills=skills, seed=0)
    env.reset(seed=0)
    totals = np.zeros(3)
    for agent, speed in enumerate((0.0, 1.0, -0.5)):  # one skill per agent, through the player mapping
        name, target = player.choose(speed)
        env.set_skill([agent], name, target)
    for _ in range(round(args.seconds / env.control_dt)):
        _, reward, *_ = env.step(np.zeros((3, 14)))
        totals += reward
    targets = env.observation()[:, OBSERVATION_SLICES["target_velocity"]][:, 0]
    for agent, name in enumerate(env.active_skills()):
        print(f"agent {agent} ({name}, target {targets[agent]:+.1f} m/s) standing still for "
              f"{args.seconds:g} s: return {totals[agent]:.1f}")

    config = load_config("multiskill", ['multiskill.skills=["stand", "walk", "walk_backwards"]'])
    check_multiskill(config)
    print(f"a multi-skill run of this config trains {len(policy_names(config['multiskill']))} policies: "
          f"{', '.join(policy_names(config['multiskill']))}")


if __name__ == "__main__":
    main()
