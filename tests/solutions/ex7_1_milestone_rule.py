"""Instructor solution of Exercise 7.1 (the milestone rule), written out in full."""
import math


def assistance_scale(lessons, k, lesson, milestones):
    if lesson >= len(lessons) - 1:
        return lessons[-1]
    here, there = lessons[lesson], lessons[lesson + 1]
    return here + min(milestones, k) / k * (there - here)


def progress(time_alive, distance, target_speed, w):
    if target_speed <= 0.0:
        return time_alive
    return (1.0 - w) * time_alive + w * max(distance, 0.0) / target_speed


class MilestoneAgent:
    def __init__(self, curriculum):
        self.curriculum = curriculum
        self.lesson = 0
        self.milestones = 0
        self.expert_reward = -math.inf
        self.ready = False
        self.last = (0.0, 0.0)
        self.recent = []

    @property
    def scale(self):
        c = self.curriculum
        return assistance_scale(c.lessons, c.k, self.lesson, self.milestones)

    def advance(self, expert_reward):
        self.lesson += 1
        self.milestones = 0
        self.ready = False
        self.expert_reward = float(expert_reward)

    def episode_ended(self, time_alive, distance, episode_return, target_speed):
        c = self.curriculum
        tau = progress(time_alive, distance, target_speed, c.w)
        self.last = (tau, float(episode_return))
        self.recent = (self.recent + [self.last])[-c.n:]
        if self.lesson >= c.last_lesson:
            return False
        if tau >= c.T and self.milestones < c.k:
            self.milestones += 1
        was_ready = self.ready
        if len(self.recent) == c.n and self.milestones >= c.k:
            mean_tau = sum(t for t, _ in self.recent) / c.n
            mean_return = sum(r for _, r in self.recent) / c.n
            if mean_tau >= c.z * c.T and mean_return >= c.L * self.expert_reward:
                self.ready = True
        return self.ready and not was_ready
