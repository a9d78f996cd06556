"""Exercise 7.1: the milestone rule against curriculum.Curriculum and AgentCurriculumController.

Random curricula and episodes, and pinned scenarios that always run: episodes exactly at each
threshold (τ = T, mean τ = z T, mean R = L eR: random inputs never land there, the docstring's
example does), scenarios where one condition alone decides (the reward, the mean rather than the
last episode, n episodes, k milestones, the last lesson), and an agent kept ready without advancing
(``episode_ended`` is True on the episode that made it ready, False on the next ones). The pinned
values are exact in binary floating point, so any order of the same arithmetic gives them.
"""
import pytest

from curriculum import Curriculum, GlobalCurriculumController
from curriculum.controllers import AgentCurriculumController
from edubiped.grading.check import check, close
from edubiped.grading.remote import call_many

EXERCISE = "7.1"
STATE = ("milestones", "ready", "lesson", "last", "scale")  # what is compared after each episode


def _curriculum(rng, n=None):
    lessons = sorted(rng.uniform(0.05, 1.0, int(rng.integers(1, 5))), reverse=True) + [0.0]
    return Curriculum({"enabled": True, "lessons": [float(s) for s in lessons], "milestone_time": float(rng.uniform(1, 4)),
                       "milestone_count": int(rng.integers(1, 4)), "advance_factor": float(rng.uniform(1, 2)),
                       "reward_ratio": float(rng.uniform(0.5, 1.0)), "progress_mix": float(rng.uniform(0, 1)),
                       "episodes_averaged": int(n if n is not None else rng.integers(1, 4))})


@pytest.mark.points(2)
def test_scale(student, rng):
    """assistance_scale matches Curriculum.scale in every lesson, for every milestone count"""
    for _ in range(4):
        c = _curriculum(rng)
        for lesson in range(len(c.lessons)):
            for milestones in range(c.k + 2):
                close(student.assistance_scale(c.lessons, c.k, lesson, milestones), c.scale(lesson, milestones),
                      f"assistance_scale(lessons={[round(s, 3) for s in c.lessons]}, k={c.k}, lesson={lesson}, "
                      f"milestones={milestones})")


@pytest.mark.points(1)
def test_progress(student, rng):
    """progress matches Curriculum.progress (walking, standing, walking backwards, v̂ < 0)"""
    c = _curriculum(rng)
    for t, d, speed in [(5.0, 3.0, 1.2), (4.0, 2.0, 0.0), (3.0, -1.0, 0.8), (3.0, 2.0, -0.5),
                        *rng.uniform(0, 5, (5, 3))]:
        close(student.progress(float(t), float(d), float(speed), c.w), c.progress(t, d, speed),
              f"progress(t={t:.3f} s, d={d:.3f} m, v̂={speed:.3f} m/s, w={c.w:.3f})")


class _Pair:
    """The student's MilestoneAgent (in the sandbox: its methods are called and its attributes read
    there, by handle) and the package's controller, fed the same episodes and advances, compared
    after each. The package's controller runs as the scenario is written; the student's agent gets
    the same calls in one request (``check()``), and the two are compared call by call."""

    def __init__(self, student, c, scenario):
        self.student, self.c, self.scenario = student, c, scenario
        self.mine = student.MilestoneAgent(c)
        self.theirs = AgentCurriculumController(c)
        self.episodes = 0
        self.steps = []  # (method, args, what the package's controller returned and was after it, message)

    def _what(self, t, d, R, speed):
        c = self.c
        tau = c.progress(t, d, speed)
        return (f"episode {self.episodes} (t = {t:.4g} s, d = {d:.4g} m, v̂ = {speed:g} m/s: τ = {tau:.4g} s; "
                f"R = {R:.4g}) {self.scenario}, a curriculum with T = {c.T:.4g} s, k = {c.k}, z = {c.z:.4g} "
                f"(z T = {c.z * c.T:.4g} s), L = {c.L:.4g}, w = {c.w:.4g}, n = {c.n}, lessons = "
                f"{[round(s, 3) for s in c.lessons]}, in lesson {self.theirs.lesson} with eR = "
                f"{self.theirs.expert_reward:.4g}")

    def episode(self, t, d, R, speed):
        t, d, R, speed = float(t), float(d), float(R), float(speed)
        self.episodes += 1
        what = self._what(t, d, R, speed)
        expected = self.theirs.episode_ended(t, d, R, speed)
        state = {name: getattr(self.theirs, name) for name in STATE}
        self.steps.append(("episode_ended", (t, d, R, speed), (expected, state), what))
        return expected

    def advance(self, R):
        self.theirs.advance(R)
        self.steps.append(("advance", (float(R),), None, None))

    def check(self):
        """The student's agent through the same calls, compared with the package's after each."""
        outcomes = call_many(self.mine, [(method, args, STATE if method == "episode_ended" else ())
                                         for method, args, _, _ in self.steps])
        for (method, _, reference, what), outcome in zip(self.steps, outcomes):
            if isinstance(outcome, BaseException):
                raise outcome
            if method != "episode_ended":
                continue
            (got, mine), (expected, theirs) = outcome, reference
            check(bool(got) == expected, f"episode_ended returned {got!r}, expected {expected}"
                  f"{' (True only on the episode that made the agent ready)' if theirs['ready'] else ''}: {what}")
            for name in ("milestones", "ready", "lesson"):
                check(mine[name] == theirs[name], f"after {what}: {name} = {mine[name]!r}, expected {theirs[name]!r}")
            close(mine["last"], theirs["last"], f"last = (τ, R) after {what}")
            close(mine["scale"], theirs["scale"], f"scale after {what}")
        self.steps = []


def _episodes(student, rng, n_averaged, count=80):
    c = _curriculum(rng, n_averaged)
    pair = _Pair(student, c, "of random episodes")
    wait = 0
    for e in range(count):
        t = float(rng.uniform(0, 2.5 * c.z * c.T))
        d, speed, R = float(rng.uniform(-1, 8)), float(rng.choice([0.0, 0.5, 1.0, 1.5])), float(rng.normal(100, 30))
        pair.episode(t, d, R, speed)
        if pair.theirs.ready:  # advanced at once or after a few more episodes (as under the majority rule)
            if wait == 0:
                wait = int(rng.integers(1, 4))
            wait -= 1
            if wait == 0:
                pair.advance(R)
    pair.check()


@pytest.mark.points(2)
def test_single_episodes(student, rng):
    """episode by episode, milestones, ready and lessons match the package's controller (n = 1)"""
    for _ in range(3):
        _episodes(student, rng, 1)


@pytest.mark.points(2)
def test_averaged_episodes(student, rng):
    """the same with the criteria on the mean of the last n = 2 or 3 episodes"""
    for n in (2, 3):
        _episodes(student, rng, n)


def _pinned(**table):
    """A curriculum of exact numbers: T = 2 s, k = 1, z = 1.5 (z T = 3 s), L = 0.5, w = 0.5, n = 1,
    lessons (1, 0.5, 0), unless ``table`` says otherwise."""
    base = {"enabled": True, "lessons": [1.0, 0.5, 0.0], "milestone_time": 2.0, "milestone_count": 1,
            "advance_factor": 1.5, "reward_ratio": 0.5, "progress_mix": 0.5, "episodes_averaged": 1}
    return Curriculum(base | table)


def _run(student, scenario, table, steps):
    """steps: (t, d, R, v̂) episodes, or ("advance", R); w = 0.5 and v̂ = 1 give τ = (t + d) / 2."""
    pair = _Pair(student, _pinned(**table), scenario)
    for step in steps:
        if step[0] == "advance":
            pair.advance(step[1])
        else:
            pair.episode(*step)
    pair.check()
    return pair


@pytest.mark.points(1)
def test_thresholds(student):
    """exactly at each threshold (τ = T, mean τ = z T, mean R = L eR) it counts; the docstring's example"""
    _run(student, "where τ = T = 2 s exactly (a milestone: τ ≥ T)", {"advance_factor": 1.0},
         [(1.0, 1.0, 10.0, 1.0), (2.0, 2.0, 10.0, 1.0), (2.0, 2.0, 10.0, 0.0)])
    _run(student, "where τ = z T = 3 s exactly (ready: τ ≥ z T)", {},
         [(2.5, 2.5, 10.0, 1.0), (3.0, 3.0, 10.0, 1.0)])
    _run(student, "where the mean τ over n = 2 is z T = 3 s exactly", {"episodes_averaged": 2},
         [(2.5, 2.5, 10.0, 1.0), (3.5, 3.5, 10.0, 1.0)])
    _run(student, "where R = L eR = 0.5 × 80 exactly (ready: R ≥ L eR)", {},
         [(4.0, 4.0, 80.0, 1.0), ("advance", 80.0), (4.0, 4.0, 39.0, 1.0), (4.0, 4.0, 40.0, 1.0)])
    _run(student, "where the mean R over n = 2 is L eR = 0.5 × 80 exactly", {"episodes_averaged": 2},
         [(4.0, 4.0, 80.0, 1.0), (4.0, 4.0, 80.0, 1.0), ("advance", 80.0), (4.0, 4.0, -10.0, 1.0),
          (4.0, 4.0, 90.0, 1.0)])
    # The exercise's docstring: τ = (1 - 0.5) 7 + 0.5 × 5 / 1 = 6 s = z T (T = 3 s, z = 2) on the third episode.
    c = Curriculum({"enabled": True, "global_rule": "first"})
    mine, theirs = GlobalCurriculumController(c, n_agents=4), GlobalCurriculumController(c, n_agents=4)
    mine.agents = [student.MilestoneAgent(c) for _ in range(4)]  # the student's agents, in the sandbox
    for episode in range(3):
        expected = theirs.episode_ended(0, 7.0, 5.0, 100.0, 1.0)
        got = mine.episode_ended(0, 7.0, 5.0, 100.0, 1.0)
        check([(e["agent"], e["lesson"]) for e in got] == [(e["agent"], e["lesson"]) for e in expected],
              f"the docstring's example (the default curriculum, global_rule 'first', 4 agents; agent 0's episode "
              f"{episode + 1} with t = 7 s, d = 5 m, v̂ = 1 m/s, R = 100: τ = 6 s = z T exactly): the controller "
              f"with your agents made the lesson changes {[(e['agent'], e['lesson']) for e in got]}, expected "
              f"{[(e['agent'], e['lesson']) for e in expected]} ((agent or -1 for all, new lesson))")


@pytest.mark.points(1)
def test_each_condition(student):
    """where one condition alone decides: the reward, the mean of n, n episodes, k milestones, eR = -inf, the last lesson"""
    _run(student, "where only the reward keeps it from being ready (L eR = 0.5 × 200 = 100)", {},
         [(4.0, 4.0, 200.0, 1.0), ("advance", 200.0), (4.0, 4.0, 60.0, 1.0), (4.0, 4.0, 60.0, 1.0),
          (4.0, 4.0, 150.0, 1.0)])
    _run(student, "where the mean R of the last n = 2 fails and the last R passes (L eR = 80)",
         {"episodes_averaged": 2, "reward_ratio": 0.8},
         [(4.0, 4.0, 100.0, 1.0), (4.0, 4.0, 100.0, 1.0), ("advance", 100.0), (4.0, 4.0, 20.0, 1.0),
          (4.0, 4.0, 100.0, 1.0), (4.0, 4.0, 70.0, 1.0)])
    _run(student, "where the mean τ of the last n = 2 fails and the last τ passes (z T = 3 s)", {"episodes_averaged": 2},
         [(1.0, 1.0, 10.0, 1.0), (4.0, 4.0, 10.0, 1.0), (5.0, 5.0, 10.0, 1.0)])
    _run(student, "where the mean τ of the last n = 2 passes and the last τ fails (z T = 3 s)", {"episodes_averaged": 2},
         [(5.0, 5.0, 10.0, 1.0), (2.0, 2.0, 10.0, 1.0)])
    _run(student, "where n = 3 episodes must be seen before the means count", {"episodes_averaged": 3},
         [(8.0, 8.0, 10.0, 1.0), (8.0, 8.0, 10.0, 1.0), (8.0, 8.0, 10.0, 1.0)])
    _run(student, "where k = 2 milestones are needed (one per episode)", {"milestone_count": 2},
         [(8.0, 8.0, 10.0, 1.0), (8.0, 8.0, 10.0, 1.0), (1.0, 1.0, 10.0, 1.0)])
    _run(student, "where the milestones stop at k = 2 while the agent is not ready (z T = 6 s)",
         {"milestone_count": 2, "advance_factor": 3.0},
         [(2.0, 2.0, 10.0, 1.0), (2.0, 2.0, 10.0, 1.0), (2.0, 2.0, 10.0, 1.0), (2.0, 2.0, 10.0, 1.0),
          (6.0, 6.0, 10.0, 1.0)])
    _run(student, "where the returns are negative before the first advance (eR = -inf: no reward condition)", {},
         [(4.0, 4.0, -50.0, 1.0)])
    _run(student, "where the second lesson is the last (nothing more happens there)", {"lessons": [1.0, 0.0]},
         [(4.0, 4.0, 10.0, 1.0), ("advance", 10.0), (4.0, 4.0, 10.0, 1.0), (6.0, 2.0, 30.0, 0.0)])


@pytest.mark.points(1)
def test_stays_ready(student):
    """an agent kept ready without advancing: True once, then False on every later episode, ready kept"""
    _run(student, "of an agent kept ready (not advanced)", {},
         [(4.0, 4.0, 50.0, 1.0), (4.0, 4.0, 50.0, 1.0), (0.5, 0.5, -10.0, 1.0), (4.0, 4.0, 50.0, 1.0),
          ("advance", 50.0), (4.0, 4.0, 50.0, 1.0), (4.0, 4.0, 60.0, 1.0), (1.0, 1.0, 0.0, 1.0)])
    _run(student, "of an agent kept ready over n = 2 episodes", {"episodes_averaged": 2},
         [(4.0, 4.0, 50.0, 1.0), (4.0, 4.0, 50.0, 1.0), (1.0, 1.0, 50.0, 1.0), (0.0, 0.0, 50.0, 1.0),
          (4.0, 4.0, 50.0, 1.0)])
