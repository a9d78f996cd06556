"""Train the stand skill in a small budget through the Python API, then evaluate it unassisted.

    python examples/train_stand_quickly.py [--steps 102400] [--run-id stand-quick] [--results-dir results]
                                           [--threads 1] [--force] [--quick]

What it shows. ``edubiped train stand`` is a thin layer over ``edubiped.rl.training``; this script
calls the same functions a notebook would: ``load_config("stand", overrides)`` (the shipped
configs/stand.toml with --set style overrides for a small budget), ``prepare_run_dir`` while holding
the folder's ``RunLock``, ``train_run`` (PPO, one line per update) and ``evaluate_run`` (the policy
alone, deterministic). The small budget: 8 agents, 4096 steps per update, a 2 x 128 network, less
exploration noise (init_log_std -2: σ = 0.14 instead of stand.toml's 0.37, whose noise topples the
biped within about 1.3 s) and a larger learning rate (1e-3), the Balance Assistant off (PPO alone;
``--set curriculum.enabled=true`` puts it back, docs/curriculum.md). The same run from the shell:

    edubiped train stand --run-id stand-quick --max-steps 102400 --num-agents 8 --threads 1 \
        --set ppo.buffer_size=4096 --set ppo.batch_size=512 --set ppo.num_layers=2 \
        --set ppo.hidden_units=128 --set ppo.init_log_std=-2.0 --set ppo.learning_rate=1e-3 \
        --set curriculum.enabled=false

What you should see. An update line per 4096 steps: the mean return and length (decisions of 30 ms)
of the episodes that ended, and PPO's diagnostics (approx KL, clip fraction, explained variance);
then the evaluation without help, and the run folder (metrics.csv, checkpoints/, plots/; try
``edubiped play`` on it). Measured on a busy 2-core machine, 102,400 steps in 25 to 40 s: the
training episodes (with exploration noise) last 87 decisions at the first update and 96 at the
17th, the best mean return is 133, and the deterministic policy alone stands through all 8
evaluation episodes of 30 s (0 falls). The first update's approx KL, 0.69, is far above the
0.01-0.03 PPO is happy with: 1e-3 is a bold rate, which this short run gets away with. With stand.toml's noise and learning rate instead, the same
budget ends with a policy that falls after 1.6 s: the settings matter as much as the steps. This is
the pipeline, not a robust stand (stand.toml trains 1M steps with a 3 x 512 network).
--quick trains 2 updates of 1024 steps (4 agents, 3 s episodes, a 2 x 64 network) into the run folder
and evaluates 4 episodes: seconds, for the test suite.
"""
import argparse
import math
import sys

from edubiped.config import ConfigError, load_config
from edubiped.envs.config import resolve_config
from edubiped.rl.runlock import RunLock, RunLocked
from edubiped.rl.runs import RunError, prepare_run_dir, run_dir_path
from edubiped.rl.training import evaluate_run, train_run

#: The small budget, as --set overrides of configs/stand.toml.
SMALL = ["env.num_agents=8", "ppo.buffer_size=4096", "ppo.batch_size=512", "ppo.num_layers=2",
         "ppo.hidden_units=128", "ppo.init_log_std=-2.0", "ppo.learning_rate=1e-3", "curriculum.enabled=false",
         "run.checkpoint_interval=1000000"]
#: --quick: seconds, not minutes (short episodes so the evaluation ends quickly too).
QUICK = ["env.num_agents=4", "env.episode_steps=100", "ppo.buffer_size=1024", "ppo.batch_size=256",
         "ppo.num_layers=2", "ppo.hidden_units=64", "ppo.init_log_std=-2.0", "ppo.learning_rate=1e-3",
         "curriculum.enabled=false", "run.checkpoint_interval=1000000"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=102400, help="env steps to train (ppo.max_steps)")
    parser.add_argument("--run-id", default="stand-quick")
    parser.add_argument("--results-dir", default="results")
    parser.add_argument("--threads", type=int, default=1, help="numba's and torch's threads (run.threads)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--force", action="store_true", help="overwrite an existing run of this id")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="any config key, as edubiped train --set (e.g. ppo.learning_rate=1e-3)")
    parser.add_argument("--quick", action="store_true", help="2 updates of 1024 steps (the test suite's run)")
    args = parser.parse_args()
    if args.quick:
        args.steps = 2048
    overrides = (QUICK if args.quick else SMALL) + [f"ppo.max_steps={args.steps}", f"run.threads={args.threads}",
                                                    f"run.seed={args.seed}"] + args.overrides
    try:
        config = load_config("stand", overrides)  # every key checked: a bad value is one line
        if (run_dir_path(args.results_dir, args.run_id) / "config.toml").exists() and not args.force:
            sys.exit(f"error: run {args.run_id!r} exists in {args.results_dir}; use --force to overwrite it "
                     "or another --run-id")
        with RunLock(run_dir_path(args.results_dir, args.run_id)):
            run_dir = prepare_run_dir(args.results_dir, args.run_id, force=args.force)
            trainer = train_run(config, run_dir, echo=print, make_plots_at_end=not args.quick)
        if trainer.interrupted:
            sys.exit(f"interrupted: {run_dir}/checkpoints/latest.pt holds update {trainer.updates}")
        episodes = config["env"]["num_agents"]
        result = evaluate_run(run_dir, episodes=episodes, num_agents=episodes)
    except (ConfigError, RunError, RunLocked) as error:
        sys.exit(f"error: {error}")

    env = resolve_config("stand", config["env"])  # the env's keys with its defaults filled in
    seconds_per_step = env["decision_period"] * env["physics_dt"]
    best = trainer.best_return if math.isfinite(trainer.best_return) else float("nan")
    print(f"trained {trainer.env_steps} env steps in {trainer.updates} updates; best mean return {best:.2f}")
    print(f"evaluation, unassisted: {result['episodes']} episodes, mean return {result['mean_return']:.2f}, "
          f"mean length {result['mean_episode_length'] * seconds_per_step:.1f} s of "
          f"{env['episode_steps'] * seconds_per_step:.0f} s, {result['falls']} falls")
    print(f"run folder: {run_dir} (edubiped plot {run_dir}; edubiped play {run_dir})")


if __name__ == "__main__":
    main()
