"""Let the shipped walk policy walk, with a push now and then, and print where it gets to.

    python examples/walk_with_the_shipped_policy.py [--seconds 20] [--push 150] [--quick]

Uses only the Gymnasium API and edubiped.rl.checkpoints.load_policy; no rendering (see
`edubiped play` for video). The pushes, --push N to the left for 0.2 s every 4 s, go through the
env's ``push``; examples/push_the_walker.py pushes harder, many agents at once, and counts the falls.

What you should see: a line every 2 s, the pelvis position and forward speed: about 0.8 m per
second forward and a drift to the left (+y, edubiped/policies/README.md), and at the end whether it
fell, reached the episode's time limit or was still walking, with the distance it covered.
--quick walks 5 s (one push, at 4 s).
"""
import argparse

import gymnasium

import edubiped  # noqa: F401  (registers EduBiped-Walk-v0)
from edubiped.pretrained import env_config
from edubiped.rl.checkpoints import load_policy, shipped_policy_path


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--push", type=float, default=150.0, help="sideways push every 4 s (N)")
    parser.add_argument("--quick", action="store_true", help="5 s (the test suite's run)")
    args = parser.parse_args()
    if args.quick:
        args.seconds = 5.0

    policy = load_policy(str(shipped_policy_path("walk")))
    env = gymnasium.make("EduBiped-Walk-v0", config=env_config(policy))  # the policy's clock and turn input
    obs, info = env.reset(seed=0)
    control_dt = env.unwrapped.control_dt
    for step in range(int(round(args.seconds / control_dt))):
        if args.push and step > 0 and step % int(round(4.0 / control_dt)) == 0:
            env.unwrapped.push((0.0, args.push, 0.0), duration=0.2)
        obs, reward, terminated, truncated, info = env.step(policy.act(obs, deterministic=True))
        if step % int(round(2.0 / control_dt)) == 0 or terminated:
            x, y, z = info["pelvis_position"]
            print(f"t {info['time']:5.1f} s  x {x:6.2f} m  y {y:+5.2f} m  speed {info['pelvis_velocity'][0]:5.2f} m/s")
        if terminated or truncated:
            break
    ending = "fell" if terminated else "reached the time limit" if truncated else "still walking"
    x, y, _ = info["pelvis_position"]
    print(f"{ending} at t {info['time']:.1f} s: {x:.2f} m forward, {y:+.2f} m to the side, "
          f"{x / info['time']:.2f} m/s on average")
    env.close()


if __name__ == "__main__":
    main()
