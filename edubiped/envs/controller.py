"""Who picks each agent's skill and target speed: the seed paper's ControllerAgent (§5.5).

A ``ControllerAgent`` holds an *input* that proposes, at every decision, a skill and a target speed:

- ``PlayerInput``, the paper's Player Brain: the viewer's speed axis v (m/s) as the speed parameter.
  |v| < ``stand_threshold`` selects the skill whose speed range holds 0 (stand); otherwise, of the
  skills that move on the side of 0 that v is (walk for v > 0; a backwards walk, if one is added,
  for v < 0; stand if none does), the one whose speed range lies nearest v, with the target v
  clipped into that range.
- ``HeuristicInput``, the paper's Heuristic Brain with its DecisionHeuristic: at each decision, with
  probability p, switch to another skill (uniformly among the others allowed), the target speed
  drawn as v̂ ~ U(low, high) of that skill's speed range. A switch then comes after a geometric
  number of decisions, mean 1/p (p = 0.01 at 33 decisions/s: every 3 s). Or, with ``interval=(a, b)``,
  a switch every t ~ U(a, b) seconds (the evaluation's "a switch every 2-4 s").

The controller applies a proposal to one agent at a time or to all at once (``scope`` "per_agent":
one input decision per agent; "global": one for all, the agents switch together), both of which the
paper tried. With ``switch_at`` a foot event (``FOOT_EVENTS``), a requested skill becomes active
only when the agent's feet make that event, or after ``switch_timeout`` seconds (the paper's open
question, §7: constrain the activation as motion matching does, "the standing skill would only be
activated when the character places its left heel"). A switch changes the env's active skill
without a reset (``BipedVecEnv.set_skill``). All of it is numpy over the agents: no Python per agent.
"""
import numpy as np

from edubiped.config import ConfigError
from edubiped.envs.skills import SKILL_TABLE

#: Foot events a timed switch waits for: name -> what it is. A *touchdown* is a foot on the ground
#: now that was not at the decision before (the biped's foot is one body: its heel strike).
FOOT_EVENTS = {
    "none": "no wait: a requested skill is active at the next decision",
    "touchdown": "either foot touches down",
    "left_touchdown": "the left foot touches down (the paper's example: stand when the left heel is placed)",
    "right_touchdown": "the right foot touches down",
    "double_support": "both feet are on the ground",
}
SCOPES = ("per_agent", "global")


def check_choice(what, value, valid):
    """``value`` if it is one of ``valid``, else ConfigError naming it and the valid ones."""
    if value not in valid:
        raise ConfigError(f"{what} {value!r} is not valid; valid: {', '.join(map(str, valid))}")
    return value


def check_probability(p, what="switch probability"):
    if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
        raise ConfigError(f"{what} {p!r} is not valid; valid: a number in [0, 1] (per decision)")
    return float(p)


def foot_event(name, before, now):
    """(N,) bool: whether each agent's feet make the event ``name`` (``FOOT_EVENTS``), from the feet on
    the ground at the decision before and now, (N, 2) bool each (left, right)."""
    check_choice("foot event", name, FOOT_EVENTS)
    touchdown = now & ~before
    if name == "none":
        return np.ones(len(now), bool)
    if name == "touchdown":
        return touchdown.any(axis=1)
    if name == "left_touchdown":
        return touchdown[:, 0]
    if name == "right_touchdown":
        return touchdown[:, 1]
    return now.all(axis=1)  # double_support


def speed_ranges(skills):
    """(S, 2) array of the skills' speed ranges (m/s), from the skill table."""
    return np.array([SKILL_TABLE[name].speed_range for name in skills], float)


class PlayerInput:
    """The player's speed axis as the skill and speed parameter (module docstring). Set ``speed``
    (m/s) from the keys; ``choose(speed)`` gives (skill, target speed). ``ranges`` {skill: (low,
    high)} m/s: a skill's speeds where they are not the skill table's (a walk trained on a wider
    range of commanded speeds)."""

    steers_speed = True  # the axis also sets the target speed within the skill, at every decision

    def __init__(self, skills, stand_threshold=0.2, speed=0.0, ranges=None):
        self.skills = tuple(skills)
        self.ranges = speed_ranges(self.skills)
        for name, (low, high) in (ranges or {}).items():
            self.ranges[self.skills.index(name)] = (low, high)
        self.stand_threshold = float(stand_threshold)
        self.speed = float(speed)
        holds_zero = [i for i, (low, high) in enumerate(self.ranges) if low <= 0.0 <= high]
        if not holds_zero:
            raise ConfigError(f"the player input needs a skill whose speed range holds 0 (stand) among {self.skills}")
        self._still = holds_zero[0]
        self._moving = [i for i in range(len(self.skills)) if i != self._still] or [self._still]

    def choose(self, speed):
        """(skill name, target speed in m/s) for the speed axis at ``speed`` (m/s)."""
        # the moving skills on the asked side of 0 (forward or backward)
        same_side = [i for i in self._moving if np.sign(self.ranges[i].sum()) == np.sign(speed)]
        if abs(speed) < self.stand_threshold or not same_side:
            index = self._still
        else:  # of those, the one whose range lies nearest the asked speed
            distance = [max(self.ranges[i, 0] - speed, speed - self.ranges[i, 1], 0.0) for i in same_side]
            index = same_side[int(np.argmin(distance))]
        low, high = self.ranges[index]
        return self.skills[index], float(np.clip(speed, low, high))

    def propose(self, current, allowed, dt):
        """Every unit asks for the skill and speed of the axis now: (skill index, target) per unit."""
        name, target = self.choose(self.speed)
        index = self.skills.index(name)
        return np.full(len(current), index), np.full(len(current), target)

    def state_dict(self):
        return {"speed": self.speed}

    def load_state_dict(self, state):
        self.speed = float(state["speed"])


class HeuristicInput:
    """The DecisionHeuristic (module docstring): switch with probability ``switch_probability`` per
    decision, or every U(a, b) seconds with ``interval=(a, b)``; targets from the skills' ranges."""

    steers_speed = False  # the target speed changes with a switch and a new episode only

    def __init__(self, skills, switch_probability=None, interval=None, seed=0):
        if (switch_probability is None) == (interval is None):
            raise ConfigError("the heuristic input takes either a switch probability or an interval (a, b) in s")
        self.skills = tuple(skills)
        self.ranges = speed_ranges(self.skills)
        self.p = None if switch_probability is None else check_probability(switch_probability)
        if interval is not None and not (len(interval) == 2 and 0.0 < interval[0] <= interval[1]):
            raise ConfigError(f"switch interval {interval!r} is not valid; valid: (a, b) seconds with 0 < a <= b")
        self.interval = None if interval is None else (float(interval[0]), float(interval[1]))
        self.rng = np.random.default_rng(seed)
        self.countdown = None  # s until each unit's next switch (interval mode)

    def draw_targets(self, skills):
        """v̂ ~ U(low, high) of each given skill index's speed range (m/s)."""
        low, high = self.ranges[skills, 0], self.ranges[skills, 1]
        return low + (high - low) * self.rng.random(len(skills))

    def propose(self, current, allowed, dt):
        """(requested skill index or -1, target) per unit, from each unit's current skill ``current``
        and the allowed skill indices: a unit on a skill not allowed always moves to an allowed one."""
        n = len(current)
        if self.p is not None:
            due = self.rng.random(n) < self.p
        else:
            if self.countdown is None or len(self.countdown) != n:
                self.countdown = self.rng.uniform(*self.interval, n)
            self.countdown -= dt
            due = self.countdown <= 0.0
            self.countdown[due] = self.rng.uniform(*self.interval, int(due.sum()))
        allowed = np.asarray(allowed)
        position = np.searchsorted(allowed, current)  # where the current skill is among the allowed
        not_allowed = (position >= len(allowed)) | (allowed[np.minimum(position, len(allowed) - 1)] != current)
        # another allowed skill, uniformly: a shift of 1..A-1 places along the allowed ones
        shift = self.rng.integers(1, max(len(allowed), 2), n)
        other = allowed[(np.where(not_allowed, 0, position) + np.where(not_allowed, 0, shift)) % len(allowed)]
        due = (due & (len(allowed) > 1)) | not_allowed
        requested = np.where(due, other, -1)
        targets = np.zeros(n)
        if due.any():
            targets[due] = self.draw_targets(requested[due])
        return requested, targets

    def state_dict(self):
        return {"rng": self.rng.bit_generator.state,
                "countdown": None if self.countdown is None else self.countdown.tolist()}

    def load_state_dict(self, state):
        self.rng.bit_generator.state = state["rng"]
        self.countdown = None if state["countdown"] is None else np.array(state["countdown"], float)


class ControllerAgent:
    """Sets the active skill and target speed of ``env``'s agents from ``source`` (a ``PlayerInput``
    or ``HeuristicInput``), once per decision: call ``start()`` after a reset and ``decide(done)``
    after every step (``done``: the agents whose episode just ended and restarted). ``decide``
    returns the mask of agents whose skill changed: for the trainer, the end of a policy's segment.

    ``env`` needs ``num_envs``, ``skills``, ``agent_skill``, ``control_dt``, ``set_skill(agents, name,
    target_velocity)`` and, for a timed switch, ``feet_contact`` (N, 2).
    """

    def __init__(self, env, source, scope="per_agent", switch_at="none", switch_timeout=1.0):
        self.env = env
        self.source = source
        self.scope = check_choice("input scope", scope, SCOPES)
        self.switch_at = check_choice("foot event", switch_at, FOOT_EVENTS)
        if isinstance(switch_timeout, bool) or not isinstance(switch_timeout, (int, float)) or switch_timeout < 0:
            raise ConfigError(f"switch timeout {switch_timeout!r} is not valid; valid: seconds >= 0")
        self.switch_timeout = float(switch_timeout)
        if tuple(source.skills) != tuple(env.skills):
            raise ConfigError(f"the input's skills {list(source.skills)} are not the env's {list(env.skills)}")
        n = env.num_envs
        self.allowed = np.arange(len(env.skills))
        self.pending = np.full(n, -1)  # requested skill index waiting for its foot event, or -1
        self.pending_target = np.zeros(n)
        self.waited = np.zeros(n)  # s since the pending request
        self.feet_before = np.zeros((n, 2), bool)
        self.switches = 0  # switches applied so far
        self.timed_out = 0  # of which after the time-out (no foot event in time)

    def set_allowed(self, skills):
        """Only these skills from now on (a training schedule's phase); unknown names are an error."""
        for name in skills:
            check_choice("skill", name, self.env.skills)
        self.allowed = np.array(sorted(self.env.skills.index(name) for name in skills))

    def move_to_allowed(self):
        """Now: every agent on a skill no longer allowed to an allowed one (in turn over them), with a
        target from that skill's range (between two training stages). Returns the mask of those moved."""
        moved = ~np.isin(self.env.agent_skill, self.allowed)
        agents = np.flatnonzero(moved)
        if self.scope == "global":
            new = np.full(len(agents), self.allowed[0])
        else:
            new = self.allowed[np.arange(len(agents)) % len(self.allowed)]
        for index in np.unique(new):
            chosen = agents[new == index]
            if hasattr(self.source, "draw_targets"):
                target = self.source.draw_targets(np.full(len(chosen), index))
            else:
                target = None
            self.env.set_skill(chosen, self.env.skills[index], target)
        self.pending[moved] = -1
        return moved

    def start(self):
        """After a reset: no request pending, the feet as they are."""
        self.pending[:] = -1
        self.waited[:] = 0.0
        self.feet_before = self._feet()

    def _feet(self):
        return np.asarray(getattr(self.env, "feet_contact", np.zeros((self.env.num_envs, 2), bool)), bool).copy()

    def _propose(self):
        current = self.env.agent_skill
        if self.scope == "global":  # one decision for all: from the skill they share (the first agent's)
            wanted = np.where(self.pending[:1] >= 0, self.pending[:1], current[:1])
            requested, targets = self.source.propose(wanted, self.allowed, self.env.control_dt)
            requested = np.repeat(requested, self.env.num_envs)
            targets = np.repeat(targets, self.env.num_envs)
            straggler = ~np.isin(current, self.allowed) & (requested < 0)  # global: follow the shared skill
            requested[straggler], targets[straggler] = int(self.allowed[0]), 0.0
            return requested, targets
        wanted = np.where(self.pending >= 0, self.pending, current)
        return self.source.propose(wanted, self.allowed, self.env.control_dt)

    def decide(self, done=None):
        """One decision (class docstring); returns the (N,) mask of agents whose skill changed now."""
        env = self.env
        feet = self._feet()
        if done is not None and np.any(done):  # a new episode: keep its skill, wait for nothing, a new target
            self.pending[done] = -1
            feet_before = self.feet_before.copy()
            feet_before[done] = feet[done]
            if hasattr(self.source, "draw_targets"):
                agents = np.flatnonzero(done)
                env.set_target_velocity(self.source.draw_targets(env.agent_skill[agents]), agents)
        else:
            feet_before = self.feet_before
        requested, targets = self._propose()
        new = (requested >= 0) & (requested != np.where(self.pending >= 0, self.pending, env.agent_skill))
        self.pending[new], self.pending_target[new], self.waited[new] = requested[new], targets[new], 0.0
        back = (requested >= 0) & (requested == env.agent_skill) & (self.pending >= 0)  # asked for the skill it has
        self.pending[back] = -1
        waiting = self.pending >= 0
        event = foot_event(self.switch_at, feet_before, feet)
        timed_out = waiting & ~event & (self.waited >= self.switch_timeout - 1e-9)
        due = waiting & (event | timed_out)
        self.waited[waiting & ~due] += env.control_dt
        for index in np.unique(self.pending[due]):  # one call per skill, not per agent
            agents = np.flatnonzero(due & (self.pending == index))
            env.set_skill(agents, env.skills[index], self.pending_target[agents])
        if self.source.steers_speed:  # the agents on the asked skill follow the asked speed
            steady = (requested >= 0) & (requested == env.agent_skill)
            env.set_target_velocity(targets[steady], np.flatnonzero(steady))
        self.switches += int(due.sum())
        self.timed_out += int(timed_out.sum())
        self.pending[due] = -1
        self.feet_before = feet
        return due

    def state_dict(self):
        return {"source": self.source.state_dict(), "allowed": self.allowed.tolist(),
                "pending": self.pending.tolist(), "pending_target": self.pending_target.tolist(),
                "waited": self.waited.tolist(), "feet_before": self.feet_before.tolist(),
                "switches": self.switches, "timed_out": self.timed_out}

    def load_state_dict(self, state):
        self.source.load_state_dict(state["source"])
        self.allowed = np.array(state["allowed"], np.int64)
        self.pending = np.array(state["pending"], np.int64)
        self.pending_target = np.array(state["pending_target"], float)
        self.waited = np.array(state["waited"], float)
        self.feet_before = np.array(state["feet_before"], bool)
        self.switches, self.timed_out = int(state["switches"]), int(state["timed_out"])
