"""Does the first lesson's Balance Assistant hold an untrained biped up?

What it shows: the curriculum only helps if its first lesson keeps a policy that knows nothing on its
feet long enough to learn what to do. This drives the walk skill's biped with the actions of an
untrained policy (Gaussian joint targets around the standing pose, σ = 0 and the trainer's initial
σ = e⁻¹ = 0.37) at assistance scale 1, with the gains of a training config, and reports how often it
falls, how fast the push moves it and how hard the assistant works.

Run it:

    python examples/does_the_help_hold_it_up.py                       # the shipped walk config
    python examples/does_the_help_hold_it_up.py --set curriculum.balance_stiffness=2000 \\
        --set curriculum.balance_damping=200                          # a balancing torque

What you should see (measured 2026-12-17 on the dev machine, 16 agents, 12 s): walk.toml's first
lesson holds nothing up by design (no balancing torque, only the push forward: docs/curriculum.md),
and its push, 100 N at rest, topples a biped that holds still every 1.4 s (128 falls) and one under
the untrained policy every 1.1 s (163; half the push, propel_damping = 60 N s/m: every 2.2 and
1.2 s). With a balancing torque of 2000 N m/rad up to 1000 N m (the defaults) none falls, and the push moves the untrained
policy along at about 0.3 m/s: that help holds it up, and the policy learned to lean on it
(docs/results.md).
--quick runs 4 agents for 2 s (the test suite's run).
"""
import argparse

import numpy as np

from curriculum import Curriculum
from edubiped import config as config_module
from edubiped.envs import BipedVecEnv


def hold_up(curriculum_table, sigma, agents=16, seconds=12.0, seed=1):
    """Falls, mean episode length (s), forward speed (m/s) and mean |assistant wrench| of ``agents``
    bipeds driven by N(0, σ²) actions at assistance scale 1 for ``seconds``."""
    table = dict(curriculum_table, enabled=True, lessons=[1.0, 0.0], milestone_time=3600.0)  # never withdrawn
    env = BipedVecEnv(agents, skill="walk", curriculum=Curriculum(table))
    obs, info = env.reset(seed=seed)
    x0 = info["pelvis_position"][:, 0].copy()
    rng = np.random.default_rng(seed)
    lengths, wrench = [], []
    steps = round(seconds / env.control_dt)
    for _ in range(steps):
        actions = np.clip(rng.normal(0.0, sigma, (agents, env.single_action_space.shape[0])), -1.0, 1.0)
        obs, _, terminated, truncated, info = env.step(actions)
        lengths += list(info["episode"]["l"][terminated] * env.control_dt)
        wrench.append(np.abs(info["assist_wrench"]).mean(axis=0))
    distance = info["pelvis_position"][:, 0] - x0  # since the last reset for agents that fell: a lower bound
    return {"falls": len(lengths), "mean_time_to_fall": float(np.mean(lengths)) if lengths else float("nan"),
            "forward_speed": float(np.mean(distance) / seconds), "torque": float(np.linalg.norm(np.mean(wrench, 0)[:3])),
            "force": float(np.linalg.norm(np.mean(wrench, 0)[3:]))}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="walk", help="a shipped config name or a TOML path")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--agents", type=int, default=16)
    parser.add_argument("--quick", action="store_true", help="4 agents, 2 s (for the tests)")
    args = parser.parse_args(argv)
    if args.quick:
        args.agents, args.seconds = 4, 2.0
    table = config_module.load_config(args.config, args.overrides)["curriculum"]
    gains = ", ".join(f"{key} {table[key]:g}" for key in ("balance_stiffness", "max_torque", "propel_damping"))
    print(f"assistance scale 1 ({gains}); {args.agents} agents, {args.seconds:g} s")
    print("σ      falls   mean time to fall (s)   forward speed (m/s)   |torque| (N m)   |force| (N)")
    for sigma in (0.0, 0.37):
        r = hold_up(table, sigma, args.agents, args.seconds)
        print(f"{sigma:<6.2f} {r['falls']:5d}   {r['mean_time_to_fall']:21.2f}   {r['forward_speed']:19.2f}   "
              f"{r['torque']:14.0f}   {r['force']:11.0f}")


if __name__ == "__main__":
    main()
