"""Push the shipped walk policy while it walks: a few agents per push size, and how many stay up.

    python examples/push_the_walker.py [--forces 0 100 200 400 600 800] [--trials 4] [--direction left]
                                       [--push-at 3] [--duration 0.2] [--seconds 8] [--quick]

What it shows. ``BipedVecEnv.push(agent, force, duration)`` applies a world-frame force to an agent's
pelvis for a while (edubiped play's P key does the same). Here each agent walks with the shipped walk
policy (edubiped/policies/walk.pt, deterministic, no Balance Assistant); --trials agents per force,
each from its own random start (the env seeds agent i with seed + i), so each is pushed at another
moment of its gait. At --push-at seconds each gets its push, its force in newtons for --duration
seconds towards --direction: an impulse of
F · duration N s, which changes the 60 kg body's velocity by about F · duration / 60 m/s. The policy
never saw pushes in training, so whatever it recovers from, it recovers from by its gait alone.

What you should see. One line per force: the push (N and N s), how many of its agents fell before
the end (and how soon after the push, on average), and the median of the agents' largest sideways
pelvis speed after it; then the largest force that toppled none and the smallest that toppled any.
The unpushed agents (force 0) are the control: they should all stay up, or the falls are not the
pushes'. Agents pushed equally hard can fare differently: each is caught at another moment of its
gait (which foot is down, how far through the step).
--quick runs 2 agents each at 0 and 1200 N for 3 s, the push at 1 s.
"""
import argparse
import math
import sys

import numpy as np
import torch

from edubiped.envs import BipedVecEnv
from edubiped.rl.checkpoints import load_policy, shipped_policy_path

DIRECTIONS = {"left": (0.0, 1.0, 0.0), "right": (0.0, -1.0, 0.0), "forward": (1.0, 0.0, 0.0),
              "back": (-1.0, 0.0, 0.0)}


def push_and_watch(policy, env_table, forces, direction, push_at, duration, seconds, seed=0):
    """Per agent: (time it fell after its push, s, or NaN if it stayed up to the end; its largest
    |v_y| after the push, m/s). Agent i gets forces[i] N along ``direction`` at ``push_at`` s."""
    agents = len(forces)
    env = BipedVecEnv(agents, config=env_table)
    obs, _ = env.reset(seed=seed)
    fell_at, peak_side = np.full(agents, math.nan), np.zeros(agents)
    watching = np.ones(agents, bool)  # the agent's first episode, the one that is pushed
    push_step = int(round(push_at / env.control_dt))
    for step in range(int(round(seconds / env.control_dt))):
        if step == push_step:
            for agent in np.flatnonzero(np.asarray(forces) > 0):
                env.push(agent, forces[agent] * np.asarray(DIRECTIONS[direction]), duration=duration)
        obs, _, terminated, truncated, info = env.step(policy.act(obs, deterministic=True))
        if step >= push_step:
            peak_side = np.where(watching, np.maximum(peak_side, np.abs(info["pelvis_velocity"][:, 1])), peak_side)
        fell_at[watching & terminated] = (step + 1 - push_step) * env.control_dt  # negative: before the push
        watching &= ~(terminated | truncated)  # the env resets an agent that ended: another episode
        if not watching.any():
            break
    env.close()
    return fell_at, peak_side


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--forces", type=float, nargs="+", default=[0, 100, 200, 400, 600, 800],
                        help="push forces to try (N)")
    parser.add_argument("--trials", type=int, default=4, help="agents per force, each from its own start")
    parser.add_argument("--direction", choices=sorted(DIRECTIONS), default="left")
    parser.add_argument("--push-at", type=float, default=3.0, help="when the pushes come (s)")
    parser.add_argument("--duration", type=float, default=0.2, help="how long each push lasts (s)")
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--quick", action="store_true", help="0 and 1200 N, 2 agents each, 3 s (the test suite's run)")
    args = parser.parse_args()
    if args.quick:
        args.forces, args.trials, args.push_at, args.seconds = [0.0, 1200.0], 2, 1.0, 3.0
    bad = [f"--forces {f:g} (valid: >= 0 N)" for f in args.forces if not f >= 0] + \
          [f"--trials {args.trials} (valid: >= 1)"] * (args.trials < 1) + \
          [f"--duration {args.duration:g} (valid: > 0 s)"] * (not args.duration > 0) + \
          [f"--push-at {args.push_at:g} (valid: 0 <= push-at < seconds = {args.seconds:g})"] * \
          (not 0 <= args.push_at < args.seconds)
    if bad:
        sys.exit(f"error: {bad[0]}")

    torch.set_num_threads(1)  # one small batch per step: more threads only wait on each other
    policy = load_policy(shipped_policy_path("walk"), "latest")
    config = policy.metadata.get("config") or {}
    env_table = {k: v for k, v in config.get("env", {}).items() if k not in ("skill", "num_agents")}
    per_agent = np.repeat(args.forces, args.trials)
    fell_at, peak_side = push_and_watch(policy, env_table, per_agent, args.direction, args.push_at,
                                        args.duration, args.seconds)
    print(f"pushed {args.direction} at t = {args.push_at:g} s for {args.duration:g} s, {args.trials} agents per "
          f"force, watched {args.seconds - args.push_at:g} s after")
    toppled_any, toppled_none = [], []
    for force in args.forces:
        mine = per_agent == force
        falls = fell_at[mine][~np.isnan(fell_at[mine])]
        when = f", {falls.mean():+.2f} s after the push on average" if len(falls) else ""
        print(f"push {force:6.0f} N ({force * args.duration:5.1f} N s): fell {len(falls)} of {args.trials}{when}; "
              f"median peak sideways speed {np.median(peak_side[mine]):4.2f} m/s")
        (toppled_any if len(falls) else toppled_none).append(force)
    print(f"summary: largest force that toppled none {max(toppled_none):g} N" if toppled_none else
          "summary: every force toppled some", f"smallest that toppled any {min(toppled_any):g} N"
          if toppled_any else "none toppled any", sep="; ")


if __name__ == "__main__":
    main()
