"""Exercise 7.1: the curriculum's milestone rule (docs/curriculum.md, Lessons and milestones;
curriculum/lessons.py and curriculum/controllers.py; the seed paper's §5.4).

The Balance Assistant helps the biped with a strength, the *scale*, that lessons take away. Lesson l
has the scale s_l (``lessons``, non-increasing, the last 0). Within a lesson, each milestone an agent
reaches takes 1/k of the way to the next lesson's scale:

    scale(l, c) = s_l + (min(c, k) / k) (s_(l+1) - s_l)     c = milestones in lesson l; the last lesson: s_last

An episode's progress mixes its time alive t (s) and its distance d (m) walked at the target speed v̂:

    τ = (1 - w) t + w max(d, 0) / v̂        (τ = t when v̂ ≤ 0: standing)

When an episode ends (``episode_ended``), in this order:

    1. τ from the episode; remember (τ, R) as ``self.last`` and append it to ``self.recent``, which
       keeps only the last n (``curriculum.n``) episodes, oldest first
    2. in the last lesson nothing more happens: return False
    3. τ ≥ T and fewer than k milestones: one more milestone (at most one per episode)
    4. ready once it has k milestones, n episodes in ``recent`` and their means satisfy
       mean τ ≥ z T and mean R ≥ L eR  (eR = ``self.expert_reward``, -inf before the first advance)
    5. return True only on the episode that made the agent ready (False if it already was: it stays
       ready, whatever its next episodes, until ``advance``)

Each threshold reached exactly counts (≥, not >): τ = T is a milestone, mean τ = z T and
mean R = L eR make it ready (the example below has τ = z T = 6 s).

Symbols (a ``curriculum.Curriculum`` c): c.lessons (tuple of floats), c.k milestones per lesson,
c.T (s), c.z the advance factor, c.L the reward ratio, c.w the progress mix, c.n episodes averaged,
c.last_lesson = len(c.lessons) - 1. Units: t, τ, T in s; d in m; v̂ in m/s; R, eR returns.

Task: write ``assistance_scale``, ``progress`` and ``MilestoneAgent.episode_ended`` (its
``__init__``, ``scale`` and ``advance`` are given), without calling Curriculum.scale / progress.

Plugged in: your agents can run the real curriculum, in place of the package's:

    from curriculum import Curriculum, GlobalCurriculumController
    c = Curriculum({"enabled": True, "global_rule": "first"})
    controller = GlobalCurriculumController(c, n_agents=4)
    controller.agents = [MilestoneAgent(c) for _ in range(4)]
    for episode in range(3):     # τ = 6 s ≥ z T = 6 s: the third milestone, and the lesson for all
        print(controller.episode_ended(0, 7.0, 5.0, 100.0, 1.0))   # [], [], [{... 'lesson': 1, 'scale': 0.6 ...}]

Grade it:  edubiped grade 7.1 --path ~/my-answers    (your copy: cp -r docs/examples ~/my-answers)
"""
import math


def assistance_scale(lessons, k, lesson, milestones):
    """The assistance scale (a float in [0, 1]) in ``lesson`` after ``milestones`` milestones."""
    raise NotImplementedError("Exercise 7.1: write assistance_scale = s_l + (min(c, k) / k) (s_(l+1) - s_l)")


def progress(time_alive, distance, target_speed, w):
    """τ = (1 - w) t + w max(d, 0) / v̂ (s); τ = t when v̂ ≤ 0."""
    raise NotImplementedError("Exercise 7.1: write progress τ = (1 - w) t + w max(d, 0) / v̂")


class MilestoneAgent:
    """The milestone rule of one agent (the interface of curriculum.AgentCurriculumController)."""

    def __init__(self, curriculum):
        self.curriculum = curriculum
        self.lesson = 0
        self.milestones = 0
        self.expert_reward = -math.inf  # eR: no reward condition before the first advance
        self.ready = False
        self.last = (0.0, 0.0)  # (τ, R) of the last episode
        self.recent = []  # (τ, R) of the last n episodes, oldest first

    @property
    def scale(self):
        c = self.curriculum
        return assistance_scale(c.lessons, c.k, self.lesson, self.milestones)

    def advance(self, expert_reward):
        """The next lesson: milestones back to 0, not ready, eR = the return that advanced it."""
        self.lesson += 1
        self.milestones = 0
        self.ready = False
        self.expert_reward = float(expert_reward)

    def episode_ended(self, time_alive, distance, episode_return, target_speed):
        """Apply steps 1-5 of the module docstring; True when this episode made the agent ready."""
        raise NotImplementedError("Exercise 7.1: write MilestoneAgent.episode_ended (steps 1-5)")
