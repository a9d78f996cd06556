"""Train your own walker: the whole pipeline with your own pieces where they fit (docs/walker.md).

    python examples/train_your_own_walker.py [--path docs/examples] [--config walk] [--steps N]
        [--run-id walker] [--results-dir results] [--threads 1] [--seed 0] [--compare] [--force]
        [--set KEY=VALUE ...] [--quick]
    python examples/train_your_own_walker.py --path tests/solutions --quick     # see it work in seconds

What it shows. It imports your exercise files from --path (as ``edubiped grade`` does), tries each
piece that the pipeline can use on a small input next to the package's own, and then trains with
yours in place of the package's:

- plugged into the real training: your GAE (5.1, ``compute_gae``, once per update), your clipped
  losses (5.2, in every minibatch of the update: ``ppo_losses`` with your two terms; the clipped
  value loss only with ``ppo.clip_value_loss = true``, which the shipped configs leave false), your
  explained variance (6.1, metrics.csv's ``explained_variance``), and, when the run has the Balance
  Assistant curriculum (the biped with ``curriculum.enabled``, walk.toml's default), your milestone
  rule (7.1: ``assistance_scale`` and ``MilestoneAgent.episode_ended`` run every agent's lessons);
- checked side by side only: your reward terms (4.1; the env's reward is compiled from the terms
  declared in edubiped/envs/rewards.py, so to train with them, paste them there as the exercise
  says), your stable PD (2.5, its hinge) and your ABA (2.4, the pendulum dropped for 0.5 s): the
  biped's physics runs in physics/'s compiled kernels, which a Python function cannot replace.

A piece that is not done yet (it raises NotImplementedError, or its file or function is missing)
or that fails on the small input is left out, and the package's own trains in its place; the
report says which and why. A piece that runs but disagrees with the package's is used anyway, with
a warning: what a wrong GAE does to training is worth seeing (``edubiped grade`` says where it is
wrong). The run folder is an ordinary one: ``edubiped evaluate``, ``plot`` and ``play`` read it.
--compare trains a second run, ``<run-id>-package``, with the package's pieces and the same seed,
and prints how far the two ended apart.

What you should see. The table of your pieces (yours, not done, differs), one line per PPO update,
what was trained with whose pieces and how often each of yours was called, then the policy
evaluated alone. With the solutions every piece is yours and agrees, and the run with the
package's pieces ends with the same weights to float32 rounding (both runs have the same seed);
with the untouched exercises every piece is the package's and the two runs are identical.
--quick trains the toy env (``run.env=toy``, a point mass) for 2 updates of 512 steps with the
clipped value loss on, always with --compare, and evaluates 4 episodes: seconds, for the test suite. Without --quick it trains
walk.toml's biped (``--steps 8000000 --set curriculum.enabled=false`` is the shipped walker's
recipe: about 35 minutes on 2 cores, docs/walker.md).
"""
import argparse
import contextlib
import dataclasses
import math
import sys
import traceback
from pathlib import Path

import numpy as np
import torch

from curriculum import AgentCurriculumController, Curriculum, GlobalCurriculumController
from edubiped.config import ConfigError, load_config
from edubiped.grading.check import GradeFailure, load_student
from edubiped.grading.exercises import BY_ID, EXERCISES
from edubiped.rl import ppo, training
from edubiped.rl.runlock import RunLock, RunLocked
from edubiped.rl.runs import RunError, prepare_run_dir, run_dir_path
from edubiped.rl.training import evaluate_run, train_run

#: --quick: the toy env (a point mass reaching a target), 2 updates of 512 steps, a 2 x 32 network.
QUICK = ["run.env=toy", "env.skill=reach", "env.num_agents=4", "ppo.buffer_size=512", "ppo.batch_size=128",
         "ppo.num_layers=2", "ppo.hidden_units=32", "ppo.learning_rate=1e-3", "ppo.gamma=0.99",
         "ppo.clip_value_loss=true", "run.checkpoint_interval=1000000"]
#: The exercises this script does something with; the others are listed as graded only.
USED = ("5.1", "5.2", "6.1", "7.1", "4.1", "2.5", "2.4")
TOLERANCE = 1e-4  # float32 arithmetic in another order differs by ~1e-7 relative; a real mistake by far more


class NotDone(Exception):
    """A piece the student has not written yet (NotImplementedError, a missing file or function)."""


class StudentError(RuntimeError):
    """A student's function failed during training: one line naming the exercise and the error."""


def short_error(error, path=None):
    """'ValueError at line 30 of ex5_1_gae.py: ...': the error and the line of the student's file."""
    where = ""
    for frame in reversed(traceback.extract_tb(error.__traceback__)):
        if path is not None and Path(frame.filename) == Path(path):
            where = f" at line {frame.lineno} of {Path(path).name}"
            break
    return f"{type(error).__name__}{where}: {error}"


@dataclasses.dataclass
class Piece:
    """One exercise's contribution: whose it is, how it compared with the package's, how often it ran."""
    exercise: str  # "5.1"
    what: str  # what it is, for the report
    status: str = "not done"  # "yours", "differs" (yours, used with a warning), "not done", "broken"
    detail: str = ""
    functions: dict = dataclasses.field(default_factory=dict)  # the student's functions, counted and guarded
    calls: dict = dataclasses.field(default_factory=dict)  # function name: calls during training

    @property
    def usable(self):
        return self.status in ("yours", "differs")

    def guarded(self, name, function, path):
        """``function`` counting its calls, its failures raised as one StudentError line."""
        self.calls[name] = 0

        def call(*args, **kwargs):
            self.calls[name] += 1
            try:
                return function(*args, **kwargs)
            except Exception as error:
                raise StudentError(f"your {self.what} (exercise {self.exercise}) failed during training: "
                                   f"{short_error(error, path)}") from None
        return call


# ================================================================================================
# Each piece on a small input, next to the package's own
# ================================================================================================
def max_difference(got, expected, shape):
    """max |got - expected| for a torch tensor or array of ``shape``; ValueError if it is not one."""
    got = got.detach() if isinstance(got, torch.Tensor) else got
    got = np.asarray(got, dtype=np.float64)
    if got.shape != tuple(shape):
        raise ValueError(f"returned shape {got.shape}, expected {tuple(shape)}")
    expected = np.asarray(expected.detach() if isinstance(expected, torch.Tensor) else expected, dtype=np.float64)
    if not np.all(np.isfinite(got)):
        raise ValueError("returned NaN or inf")
    return float(np.max(np.abs(got - expected))) if got.size else 0.0


def sample_rollout(generator, steps=16, agents=4):
    """A random (T, N) rollout with terminations and truncations, as ``collect_rollout`` returns it."""
    rand = lambda: torch.rand(steps, agents, generator=generator)
    rewards, values, next_values = (torch.randn(steps, agents, generator=generator) for _ in range(3))
    terminated = rand() < 0.1
    segment_ends = terminated | (rand() < 0.1)
    segment_ends[-1] = True
    return rewards, values, next_values, terminated, segment_ends


def check_gae(student):
    rollout = sample_rollout(torch.Generator().manual_seed(1))
    expected = ppo.compute_gae(*rollout, 0.99, 0.95)
    got = student.compute_gae(*rollout, 0.99, 0.95)
    if not (isinstance(got, tuple) and len(got) == 2 and all(isinstance(x, torch.Tensor) for x in got)):
        raise ValueError("compute_gae must return (advantages, returns), two torch tensors")
    shape = rollout[0].shape
    return max(max_difference(got[0], expected[0], shape), max_difference(got[1], expected[1], shape))


def losses_with(clipped_surrogate_loss, clipped_value_loss):
    """``ppo.ppo_losses`` with the two clipped terms computed by the given functions (Exercise 5.2):
    the same distribution, entropy, per-minibatch advantage normalisation and diagnostics."""
    def losses(model, obs, actions, old_log_probs, advantages, returns, old_values,
               clip_epsilon=0.2, clip_value_loss=True, normalize_advantage=True, mean=None):
        dist = model.distribution(obs, mean)  # mean: μ(obs) where the update has it (the mirror loss reads it too)
        log_probs = dist.log_prob(actions).sum(-1)
        entropy = dist.entropy().sum(-1).mean()
        if normalize_advantage:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        policy_loss = clipped_surrogate_loss(log_probs, old_log_probs, advantages, clip_epsilon)
        values = model.value(obs)
        if clip_value_loss:
            value_loss = clipped_value_loss(values, old_values, returns, clip_epsilon)
        else:  # the unclipped value loss is not part of the exercise
            value_loss = 0.5 * ((values - returns) ** 2).mean()
        for name, loss in (("clipped_surrogate_loss", policy_loss), ("clipped_value_loss", value_loss)):
            if not (isinstance(loss, torch.Tensor) and loss.dim() == 0 and loss.requires_grad):
                raise ValueError(f"{name} must return a scalar tensor that carries the gradient, got "
                                 f"{type(loss).__name__} {tuple(getattr(loss, 'shape', ()))}")
        with torch.no_grad():
            log_ratio = log_probs - old_log_probs
            ratio = log_ratio.exp()
            approx_kl = ((ratio - 1.0) - log_ratio).mean()
            clip_fraction = ((ratio - 1.0).abs() > clip_epsilon).float().mean()
        return {"policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy,
                "approx_kl": approx_kl, "clip_fraction": clip_fraction}
    return losses


def check_losses(student):
    torch.manual_seed(2)
    model = ppo.ActorCritic(obs_dim=5, act_dim=3, num_layers=1, hidden_units=16)
    obs, actions = torch.randn(64, 5), torch.randn(64, 3)
    with torch.no_grad():  # old log-probabilities and values off the current ones, so that clipping happens
        old_log_probs = model.distribution(obs).log_prob(actions).sum(-1) + 0.3 * torch.randn(64)
        old_values = model.value(obs) + 0.3 * torch.randn(64)
    batch = (obs, actions, old_log_probs, torch.randn(64), torch.randn(64), old_values)
    expected = ppo.ppo_losses(model, *batch)
    got = losses_with(student.clipped_surrogate_loss, student.clipped_value_loss)(model, *batch)
    return max(max_difference(got[key], expected[key], ()) for key in ("policy_loss", "value_loss"))


def check_explained_variance(student):
    generator = torch.Generator().manual_seed(3)
    predictions = torch.randn(200, generator=generator)
    targets = 0.7 * predictions + 0.5 * torch.randn(200, generator=generator)
    difference = abs(float(student.explained_variance(predictions, targets))
                     - ppo.explained_variance(predictions, targets))
    if not math.isnan(float(student.explained_variance(predictions, torch.ones(200)))):
        raise ValueError("constant targets (Var(R) = 0) must give NaN")
    if math.isnan(difference):
        raise ValueError("returned NaN for targets that vary")
    return difference


class YourMilestoneAgent(AgentCurriculumController):
    """The package's agent (its episode draws and checkpoint state) with the student's milestone rule:
    ``scale`` from their ``assistance_scale``, ``episode_ended`` their ``MilestoneAgent.episode_ended``
    run on this agent (the attributes it reads and writes are the same: lesson, milestones,
    expert_reward, ready, last, recent). Set ``rule`` before making one: (assistance_scale, episode_ended)."""
    rule = None

    @property
    def scale(self):
        c = self.curriculum
        return float(self.rule[0](c.lessons, c.k, self.lesson, self.milestones))

    def episode_ended(self, time_alive, distance, episode_return, target_speed):
        return bool(self.rule[1](self, time_alive, distance, episode_return, target_speed))


def milestone_rule_of(student):
    """(assistance_scale, episode_ended) of the student's file, as functions."""
    return student.assistance_scale, student.MilestoneAgent.episode_ended


def use_agents(controller, agent_class):
    """Give a GlobalCurriculumController new agents of ``agent_class``, in the state its own had."""
    fresh = controller.state_dict()
    controller.agents = [agent_class(controller.curriculum) for _ in controller.agents]
    controller.load_state_dict(fresh)  # the same episode draws, lesson 0; the scales refreshed


def check_milestones(student, curriculum_table, agents=4, episodes=300):
    """Both rules on the same episodes, getting better with time: the same lessons and scales after each?"""
    table = dict(curriculum_table, enabled=True)
    package = GlobalCurriculumController(Curriculum(table), agents)
    yours = GlobalCurriculumController(Curriculum(table), agents)
    your_class = type("Yours", (YourMilestoneAgent,), {"rule": milestone_rule_of(student)})
    use_agents(yours, your_class)
    rng = np.random.default_rng(4)
    changes, worst = 0, 0.0
    for episode in range(episodes):
        k = int(rng.integers(agents))
        skill = episode / episodes  # a learner that walks further as training goes
        args = (k, rng.uniform(1.0, 30.0), rng.uniform(-1.0, 5.0 + 25.0 * skill), rng.uniform(0.0, 100.0 + 300 * skill), 1.0)
        expected = package.episode_ended(*args)
        yours.episode_ended(*args)
        changes += len(expected)
        if not np.array_equal(yours.lessons(), package.lessons()):
            raise ValueError(f"after episode {episode} the lessons are {yours.lessons().tolist()}, "
                             f"the package's rule gives {package.lessons().tolist()}")
        worst = max(worst, float(np.max(np.abs(yours.scales() - package.scales()))))
    return worst, f"the same {changes} lesson changes in {episodes} episodes as the package's rule"


def random_reward_state(n=256, seed=5):
    from edubiped.envs.rewards import standing_state

    rng = np.random.default_rng(seed)
    return standing_state(n, average_velocity=rng.normal(size=(n, 2)), pelvis_height=rng.uniform(0.0, 1.2, n),
                          feet_contact=np.zeros((n, 2), bool),
                          hip_pitch_velocity=rng.normal(scale=4.0, size=(n, 2)), episode_seconds=10.0)


def check_rewards(student):
    from edubiped.envs.rewards import TERMS

    s = random_reward_state()
    worst = 0.0
    for name in ("height", "limb"):
        got = np.array([float(getattr(student, name)(s, k)) for k in range(len(s.pelvis_height))])
        worst = max(worst, max_difference(got, [TERMS[name](s, k) for k in range(len(got))], got.shape))
    return worst


def hinge(stable_pd_torque):
    """Exercise 2.5's hinge: 0.25 kg m², kp = 1e5 N m/rad, kd = 100 N m s/rad, dt = 10 ms, 50 steps to 0.5 rad."""
    q, qd = 0.0, 0.0
    for _ in range(50):
        tau, implicit = stable_pd_torque(1e5, 100.0, q, qd, 0.5, 0.01, 0.0)
        qd = qd + 0.01 * float(tau) / (0.25 + float(implicit))
        q = q + 0.01 * qd
    return q


def check_stable_pd(student):
    from physics.reference import stable_pd_torque

    rng = np.random.default_rng(6)
    args = (rng.uniform(10, 1e4, 8), rng.uniform(1, 100, 8), rng.normal(size=8), rng.normal(size=8),
            rng.normal(size=8), 0.01, np.where(rng.random(8) < 0.5, 50.0, 0.0))
    got, expected = student.stable_pd_torque(*args), stable_pd_torque(*args)
    worst = max(max_difference(got[i], expected[i], (8,)) for i in range(2))  # τ and the implicit term
    yours, package = hinge(student.stable_pd_torque), hinge(stable_pd_torque)
    return max(worst, abs(yours - package)), f"the hinge ends at {yours:.3f} rad (the package's: {package:.3f})"


def pendulum_drop(aba):
    """Exercise 2.4's pendulum: its hinge swinging at 2 rad/s, dropped for 0.5 s (semi-implicit Euler)."""
    from physics.reference import example_pendulum, forward_kinematics, integrate_positions

    model = example_pendulum()
    q, qd, dt = model.neutral_configuration(), np.zeros(model.nv), 0.005
    qd[6] = 2.0
    for _ in range(100):
        qd = qd + dt * np.asarray(aba(model, q, qd, np.zeros(model.nv)), dtype=np.float64)
        q = integrate_positions(model, q, qd, forward_kinematics(model, q, qd)[4], dt)
    return q


def check_aba(student):
    from physics.reference import aba

    got, expected = pendulum_drop(student.aba), pendulum_drop(aba)
    return (max_difference(got, expected, expected.shape),
            f"the pendulum fell {-got[2]:.2f} m, its hinge at {got[7]:.2f} rad (the package's: {-expected[2]:.2f} m, "
            f"{expected[7]:.2f} rad)")


CHECKS = {  # exercise: (what, the check, where it is used)
    "5.1": ("compute_gae", check_gae, "trains: once per update"),
    "5.2": ("clipped losses", check_losses, "trains: in every minibatch"),
    "6.1": ("explained_variance", check_explained_variance, "trains: metrics.csv's explained_variance"),
    "7.1": ("milestone rule", check_milestones, "trains: the curriculum's lessons"),
    "4.1": ("height, limb", check_rewards, "side by side only (the env's compiled reward)"),
    "2.5": ("stable_pd_torque", check_stable_pd, "side by side only (the biped's drives are compiled)"),
    "2.4": ("aba", check_aba, "side by side only (the biped steps in compiled kernels)"),
}


def examine(folder, exercise_id, curriculum_table):
    """Import the student's file and try their piece; a Piece saying whose it is and why."""
    exercise = BY_ID[exercise_id]
    what, check, _ = CHECKS[exercise_id]
    piece = Piece(exercise_id, what)
    try:
        module = load_student(folder, exercise)
        for name in exercise.functions:
            if not callable(getattr(module, name, None)):
                raise NotDone(f"{exercise.stem}.py has no function {name!r}")
        result = check(module, curriculum_table) if exercise_id == "7.1" else check(module)
    except NotDone as missing:
        piece.detail = str(missing)
        return piece
    except GradeFailure as failure:  # no file, or one that does not import
        piece.status = "not done" if str(failure).startswith("no file") else "broken"
        piece.detail = str(failure)
        return piece
    except NotImplementedError as stub:
        piece.detail = f"NotImplementedError: {stub}"
        return piece
    except Exception as error:
        piece.status, piece.detail = "broken", short_error(error, folder / f"{exercise.stem}.py")
        return piece
    difference, note = result if isinstance(result, tuple) else (result, "")
    if difference <= TOLERANCE:
        piece.status, piece.detail = "yours", f"agrees with the package's (max difference {difference:.1e})"
    else:
        piece.status = "differs"
        piece.detail = (f"DIFFERS from the package's by up to {difference:.3g}: `edubiped grade {exercise_id}` "
                        "says where; used anyway")
    piece.detail += f"; {note}" if note else ""
    path = folder / f"{exercise.stem}.py"
    if exercise_id == "7.1":  # its progress is called by its episode_ended, from the student's module
        functions = {"assistance_scale": module.assistance_scale, "episode_ended": module.MilestoneAgent.episode_ended}
    else:
        functions = {name: getattr(module, name) for name in exercise.functions}
    piece.functions = {name: piece.guarded(name, function, path) for name, function in functions.items()}
    return piece


# ================================================================================================
# Plugging the pieces in, for the length of a training
# ================================================================================================
@contextlib.contextmanager
def plugged_in(pieces):
    """The student's usable pieces in place of the package's, restored afterwards.

    PPOTrainer looks ``compute_gae`` and ``explained_variance`` up in edubiped.rl.ppo at each update
    and ``ppo_update`` looks up ``ppo_losses`` there at each minibatch, so assigning those module
    attributes swaps them (Exercise 5.1's docstring does the same); ``make_env`` builds the env from
    ``training.ENV_FACTORIES`` (an extension point), whose biped entry is wrapped to give its
    curriculum controllers the student's milestone rule.
    """
    saved = ppo.compute_gae, ppo.ppo_losses, ppo.explained_variance, training.ENV_FACTORIES["biped"]
    try:
        if pieces["5.1"].usable:
            ppo.compute_gae = pieces["5.1"].functions["compute_gae"]
        if pieces["5.2"].usable:
            functions = pieces["5.2"].functions
            ppo.ppo_losses = losses_with(functions["clipped_surrogate_loss"], functions["clipped_value_loss"])
        if pieces["6.1"].usable:
            ppo.explained_variance = pieces["6.1"].functions["explained_variance"]
        if pieces["7.1"].usable:
            functions = pieces["7.1"].functions
            agent_class = type("YourMilestoneAgent", (YourMilestoneAgent,),
                               {"rule": (functions["assistance_scale"], functions["episode_ended"])})
            make_biped = saved[3]

            def biped_with_your_milestones(*args, **kwargs):
                env = make_biped(*args, **kwargs)
                for controller in env.curricula.values():
                    use_agents(controller, agent_class)
                return env
            training.ENV_FACTORIES["biped"] = biped_with_your_milestones
        yield
    finally:
        ppo.compute_gae, ppo.ppo_losses, ppo.explained_variance, training.ENV_FACTORIES["biped"] = saved


def refuse_to_overwrite(results_dir, run_ids):
    """RunError for the first of ``run_ids`` that is a run already (checked before any training)."""
    for run_id in run_ids:
        if (run_dir_path(results_dir, run_id) / "config.toml").exists():
            raise RunError(f"run {run_id!r} exists in {results_dir}; use --force to overwrite it or another --run-id")


def train(config, args, run_id):
    """One training into results_dir/run_id (``train_run``, holding the folder's lock)."""
    with RunLock(run_dir_path(args.results_dir, run_id)):
        run_dir = prepare_run_dir(args.results_dir, run_id, force=args.force)
        trainer = train_run(config, run_dir, echo=print, make_plots_at_end=not args.quick)
    if trainer.interrupted:
        sys.exit(f"interrupted: {run_dir}/checkpoints/latest.pt holds update {trainer.updates}")
    return run_dir, trainer


def weight_difference(a, b):
    """max |w_a - w_b| over every network weight of two trainers."""
    sa, sb = a.model.state_dict(), b.model.state_dict()
    return max(float((sa[key] - sb[key]).abs().max()) for key in sa)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--path", type=Path, default=Path("docs/examples"), help="your exercise files")
    parser.add_argument("--config", default="walk", help="walk, stand, paper or a TOML file (edubiped train's CONFIG)")
    parser.add_argument("--steps", type=int, default=None, help="env steps to train (ppo.max_steps; default the config's)")
    parser.add_argument("--run-id", default="walker")
    parser.add_argument("--results-dir", default="results")
    parser.add_argument("--threads", type=int, default=1,
                        help="numba's and torch's threads (run.threads; 0: every core, fastest alone, as edubiped train)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--compare", action="store_true",
                        help="also train <run-id>-package with the package's pieces (twice the time)")
    parser.add_argument("--force", action="store_true", help="overwrite existing runs of these ids")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="any config key, as edubiped train --set (e.g. curriculum.enabled=false)")
    parser.add_argument("--quick", action="store_true", help="the toy env, 2 updates, with --compare (the test suite's run)")
    args = parser.parse_args()
    if not args.path.is_dir():
        sys.exit(f"error: --path {args.path} is not a folder; give the folder of your exercise files "
                 "(docs/examples, a copy of it, or tests/solutions)")
    if args.quick:
        args.steps, args.compare = args.steps or 1024, True
    overrides = (QUICK if args.quick else []) + [f"run.threads={args.threads}", f"run.seed={args.seed}"]
    overrides += [f"ppo.max_steps={args.steps}"] if args.steps else []
    try:
        config = load_config(args.config, overrides + args.overrides)
    except ConfigError as error:
        sys.exit(f"error: {error}")
    has_curriculum = config["run"]["env"] == "biped" and config["curriculum"]["enabled"]

    pieces = {exercise_id: examine(args.path.resolve(), exercise_id, config["curriculum"]) for exercise_id in USED}
    print(f"your pieces, from {args.path}:")
    for exercise_id, piece in pieces.items():
        where = CHECKS[exercise_id][2]
        if exercise_id == "7.1" and not has_curriculum:
            where = "trains only with the biped's curriculum: not in this run"
        if exercise_id == "5.2" and not config["ppo"]["clip_value_loss"]:
            where += " (the value loss only with ppo.clip_value_loss = true)"
        whose = {"yours": "yours", "differs": "yours (!)", "not done": "not done yet", "broken": "broken"}[piece.status]
        fallback = " -> the package's own trains" if where.startswith("trains:") and not piece.usable else ""
        print(f"  {exercise_id} {piece.what:19s} {whose:13s} {where}{fallback}")
        print(f"      {piece.detail}")
    graded_only = [e.id for e in EXERCISES if e.id not in USED]
    print(f"  graded only (edubiped grade), not used by training: {', '.join(graded_only)}")
    missing = [exercise_id for exercise_id, piece in pieces.items() if not piece.usable]
    print(f"{len(USED) - len(missing)} of {len(USED)} pieces are yours" +
          (f"; not done yet or broken: {', '.join(missing)} (the package's own where training needs one)"
           if missing else ""))

    trained_with = [piece for exercise_id, piece in pieces.items() if piece.usable and
                    (exercise_id in ("5.1", "5.2", "6.1") or (exercise_id == "7.1" and has_curriculum))]
    environment = f"the {config['run']['env']} env (skill {config['env']['skill']})"
    try:
        if not args.force:
            refuse_to_overwrite(args.results_dir, [args.run_id] + [f"{args.run_id}-package"] * args.compare)
        yours = ", ".join("your " + piece.what for piece in trained_with) or "the package's pieces only"
        print(f"\ntraining {args.run_id} on {environment} with {yours}:")
        with plugged_in(pieces):
            run_dir, trainer = train(config, args, args.run_id)
        if args.compare:
            print(f"\ntraining {args.run_id}-package, the same seed, with the package's pieces:")
            _, package_trainer = train(config, args, f"{args.run_id}-package")
        episodes = min(config["env"]["num_agents"], 5 if not args.quick else 4)
        result = evaluate_run(run_dir, episodes=episodes, num_agents=episodes)
    except (ConfigError, RunError, RunLocked, StudentError) as error:
        sys.exit(f"error: {error}")

    print(f"\ntrained {args.run_id}: {trainer.env_steps} env steps in {trainer.updates} updates on {environment}")
    for exercise_id in ("5.1", "5.2", "6.1", "7.1"):
        piece = pieces[exercise_id]
        if exercise_id == "7.1" and not has_curriculum:
            print(f"  {exercise_id} {piece.what}: none in this run (no curriculum)")
        elif piece.usable:
            calls = ", ".join(f"{name} {count} times" for name, count in piece.calls.items())
            print(f"  {exercise_id} {piece.what}: yours, called: {calls}")
            if exercise_id == "5.2" and not config["ppo"]["clip_value_loss"]:
                print("      (ppo.clip_value_loss = false: the value loss was the plain ½ (V - R)²; "
                      "--set ppo.clip_value_loss=true trains with your clipped_value_loss)")
        else:
            print(f"  {exercise_id} {piece.what}: the package's ({piece.status})")
    if args.compare:
        difference = weight_difference(trainer, package_trainer)
        verdict = ("nothing of yours trained: the same run" if not trained_with else
                   "the same run" if difference <= TOLERANCE else "different runs")
        print(f"yours against the package's pieces, the same seed: largest weight difference {difference:.2e}"
              f" ({verdict})")
    print(f"evaluation, alone: {result['episodes']} episodes, mean return {result['mean_return']:.2f}, "
          f"mean length {result['mean_episode_length']:.0f} steps, {result['falls']} falls")
    print(f"run folder: {run_dir}; next: edubiped evaluate {args.run_id} --results-dir {args.results_dir}"
          + (f"; edubiped play {run_dir} --headless --record {args.run_id}.mp4" if config["run"]["env"] == "biped"
             else ""))


if __name__ == "__main__":
    main()
