"""Exercise 7.1: the milestone rule against curriculum.Curriculum and AgentCurriculumController."""
import pytest

from curriculum import Curriculum
from curriculum.controllers import AgentCurriculumController
from edubiped.grading.check import check, close

EXERCISE = "7.1"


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
    """progress matches Curriculum.progress (walking, standing, walking backwards)"""
    c = _curriculum(rng)
    for t, d, speed in [(5.0, 3.0, 1.2), (4.0, 2.0, 0.0), (3.0, -1.0, 0.8), *rng.uniform(0, 5, (5, 3))]:
        close(student.progress(float(t), float(d), float(speed), c.w), c.progress(t, d, speed),
              f"progress(t={t:.3f} s, d={d:.3f} m, v̂={speed:.3f} m/s, w={c.w:.3f})")


def _episodes(student, rng, n_averaged, count=80):
    c = _curriculum(rng, n_averaged)
    mine, theirs = student.MilestoneAgent(c), AgentCurriculumController(c)
    for e in range(count):
        t = float(rng.uniform(0, 2.5 * c.z * c.T))
        d, speed, R = float(rng.uniform(-1, 8)), float(rng.choice([0.0, 0.5, 1.0, 1.5])), float(rng.normal(100, 30))
        expected = theirs.episode_ended(t, d, R, speed)
        got = student.call("episode_ended", mine.episode_ended, t, d, R, speed)
        what = (f"episode {e + 1} (t = {t:.2f} s, d = {d:.2f} m, v̂ = {speed} m/s, R = {R:.1f}) of a curriculum "
                f"with T = {c.T:.2f} s, k = {c.k}, z = {c.z:.2f}, L = {c.L:.2f}, n = {c.n}, lesson {theirs.lesson}")
        check(bool(got) == expected, f"episode_ended returned {got!r}, expected {expected}: {what}")
        for name in ("milestones", "ready", "lesson"):
            check(getattr(mine, name) == getattr(theirs, name),
                  f"after {what}: {name} = {getattr(mine, name)!r}, expected {getattr(theirs, name)!r}")
        close(mine.last, theirs.last, f"last = (τ, R) after {what}")
        close(mine.scale, theirs.scale, f"scale after {what}")
        if theirs.ready:
            theirs.advance(R)
            mine.advance(R)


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
