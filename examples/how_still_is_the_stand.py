"""How still does a stand stand? Its pelvis' speed, how far it creeps, and how often its feet lift.

    python examples/how_still_is_the_stand.py [--policy RUN_OR_PT] [--agents 4] [--seconds 12] [--quick]

A few agents of the stand skill from the ready stance, no pushes, unassisted and deterministic (the
policy's mean), in an env with the policy's own gait clock and turn input. For each agent, from the
second 2 s on: the pelvis' mean horizontal speed (the acceptance's "mean |velocity|", which asks for
under 0.05 m/s), its net displacement, the feet's lift-offs a second (a foot whose contact goes
from down to up; standing still is 0) and how much the actions change from one decision to the next
(mean (Δa)² over the joints, the action_rate reward term unsigned). --policy takes a run folder or a .pt with a stand policy
(default: the shipped stand).

What you should see with the shipped stand: a pelvis at about 0.94 m, standing still (0.000 m/s,
no creep) with its actions unchanged from one decision to the next; the stands trained before it
crouched at 0.85 m or stepped in place at 0.2-0.3 m/s (docs/results.md, "A stand rewarded for
keeping still" and "A stand started from the walk"). --quick runs 2 agents for 4 s (the test
suite's run).
"""
import argparse

import numpy as np

from edubiped import pretrained
from edubiped.envs import OBSERVATION_SLICES
from edubiped.rl.checkpoints import env_config
from edubiped.rl.evaluation import unassisted_env

SETTLE_SECONDS = 2.0  # the first seconds from the ready stance are not counted
FEET = (4, 7)  # foot_left and foot_right in ground_contact (pelvis first, docs/environment.md)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=None, help="a run folder or .pt holding a stand policy")
    parser.add_argument("--agents", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--quick", action="store_true", help="2 agents for 4 s (the test suite's run)")
    args = parser.parse_args()
    if args.quick:
        args.agents, args.seconds = 2, 4.0
    if args.seconds <= SETTLE_SECONDS or args.agents < 1:
        parser.error(f"--seconds must be over {SETTLE_SECONDS:g} and --agents at least 1")

    policy = pretrained.load("stand") if args.policy is None else pretrained.load_candidate("stand", args.policy)
    config = env_config(policy)  # its gait clock (and how it runs) and turn input
    env = unassisted_env("stand", args.agents, args.seconds, config=config, skills=("stand",))
    obs, info = env.reset(seed=0)
    dt, settle = env.control_dt, round(SETTLE_SECONDS / env.control_dt)
    speed, lift_offs, change = np.zeros(args.agents), np.zeros(args.agents), np.zeros(args.agents)
    start = feet = None
    previous = np.zeros((args.agents, env.single_action_space.shape[0]))  # the env's a_prev at a start
    steps = round(args.seconds / dt)
    for step in range(steps):
        actions = np.clip(policy(obs), -1.0, 1.0)
        obs, _, terminated, truncated, info = env.step(actions)
        down = obs[:, OBSERVATION_SLICES["ground_contact"]][:, FEET] > 0.5
        if step == settle:
            start, feet = info["pelvis_position"][:, :2].copy(), down
        elif step > settle:
            speed += np.hypot(*info["pelvis_velocity"][:, :2].T)
            lift_offs += np.sum(feet & ~down, axis=1)
            change += np.mean((actions - previous) ** 2, axis=1)  # the action_rate reward term, unsigned
            feet = down
        previous = actions
        if np.any(terminated | truncated):
            break
    counted = max(step - settle, 1)
    creep = np.linalg.norm(info["pelvis_position"][:, :2] - start, axis=1)
    print(f"{args.agents} agents, seconds {SETTLE_SECONDS:g}-{(step + 1) * dt:.0f}, fell: {int(np.sum(terminated))}")
    for k in range(args.agents):
        print(f"agent {k}: pelvis {info['pelvis_position'][k, 2]:.3f} m high, speed {speed[k] / counted:.3f} m/s, "
              f"crept {creep[k]:.2f} m, {lift_offs[k] / (counted * dt):.1f} lift-offs a second, "
              f"mean (Δa)² {change[k] / counted:.4f}")
    env.close()


if __name__ == "__main__":
    main()
