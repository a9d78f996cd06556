"""The lesson table of a skill: how much the Balance Assistant helps in each lesson, and the
milestone rule that takes the help away (seed paper §5.4; Yu, Turk, Liu 2018).

A lesson l has an assistance *scale* s_l in [0, 1] that multiplies every gain of the assistant; the
scales decrease and the last lesson's is 0, so the policy that comes out acts alone. Within a
lesson, each *milestone* an agent reaches takes 1/k of the way to the next lesson's scale:

    scale(l, c) = s_l + (c / k) (s_{l+1} - s_l),      c = milestones reached in lesson l, 0 <= c <= k

An episode reaches a milestone when its progress τ reaches T seconds, τ ≥ T (one milestone per episode at
most), where τ mixes the time alive t (s) and the distance d (m) walked along the path at the
target speed v̂ (m/s):

    τ = (1 - w) t + w max(d, 0) / v̂   (w = ``progress_mix``; τ = t for a target speed v̂ ≤ 0: standing)

An agent is *ready* for the next lesson once it has all k milestones and an episode with
τ >= z T and return R >= L eR, where eR (the "expert reward") is the return of the episode that
last advanced the lesson (no reward condition before the first advance). With
``episodes_averaged`` n > 1 the two criteria apply to the means of τ and R over the agent's last n
episodes instead of one, so that one lucky episode does not take the help away. ``controllers.py`` applies
the rule; this module holds the numbers and checks them.

With ``unassisted_share`` u > 0, each episode of an agent is, with probability u, run without any
help (drawn per agent and episode, ``controllers.unassisted_episode``); such an episode is practice
at the final task and counts toward no milestone or lesson. With ``unassisted_help_seconds`` H > 0
the help of such an episode goes away at a time drawn uniformly in [0, H] s instead of at its start:
the policy also practises going on alone from the gait the help gave it. A policy cannot lean on help that may
not be there: whatever it learned to do *against* the help fails in those episodes.

``CURRICULUM_KEYS`` is the one table of the ``[curriculum]`` keys (type, default, check, what is
valid), in the shape of ``edubiped.config``'s other tables, which includes it.
"""
import math


def _number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _lessons(x):
    return (isinstance(x, (list, tuple)) and len(x) >= 1 and all(_number(s) and 0.0 <= s <= 1.0 for s in x)
            and all(a >= b for a, b in zip(x, x[1:])) and x[-1] == 0.0)


def _in(low, high, low_open=False):
    return lambda x: (low < x if low_open else low <= x) and x <= high


#: The ``[curriculum]`` keys: (type, default, check, what is valid). Gains are at scale 1 (the first
#: lesson): strong enough that the first lesson holds the untrained biped up (800 N m/rad capped at
#: 300 N m did not: docs/results.md, examples/does_the_help_hold_it_up.py). The paper gives no T, k,
#: z or L; the defaults are milestones of T = 3 s of progress, half time alive and half distance
#: (w = 0.5), and walk.toml sets its own (milestones of distance), with the measurements behind them.
CURRICULUM_KEYS = {
    "enabled": (bool, False, None, "true or false (the shipped walk, stand and paper configs turn it on)"),
    "lessons": (object, [1.0, 0.6, 0.35, 0.2, 0.1, 0.0], _lessons,
                "a list of assistance scales in [0, 1], non-increasing, the last 0 (no help)"),
    "milestone_time": (float, 3.0, _in(0.0, 3600.0, low_open=True), "seconds in (0, 3600] (T)"),
    "milestone_count": (int, 3, _in(1, 1000), "an int in [1, 1000] (k)"),
    "advance_factor": (float, 2.0, _in(1.0, 100.0), "a float in [1, 100] (z: an episode of z T advances)"),
    "reward_ratio": (float, 0.8, _in(0.0, 1.0, low_open=True), "a float in (0, 1] (L: R >= L eR)"),
    "progress_mix": (float, 0.5, _in(0.0, 1.0), "a float in [0, 1] (w: 0 time alive, 1 distance)"),
    "episodes_averaged": (int, 1, _in(1, 100), "an int in [1, 100] (n: the advance criteria on the mean of an "
                          "agent's last n episodes; 1 = the paper's single episode)"),
    "global_rule": (str, "majority", lambda s: s in RULES, '"independent", "first", "majority" or "mean"'),
    "unassisted_share": (float, 0.0, _in(0.0, 1.0), "a float in [0, 1] (the share of an agent's episodes run "
                         "without help, drawn per episode; 0 = the paper's: every episode helped)"),
    "unassisted_help_seconds": (float, 0.0, _in(0.0, 3600.0), "seconds in [0, 3600] (an unassisted episode is "
                                "still helped for a time drawn in [0, this] first: 0 = no help at all)"),
    "help_windows": (float, 0.0, _in(0.0, 60.0), "seconds in [0, 60] (intermittent help: in windows this long, "
                     "the whole help with probability s, else none; 0 = the paper's: s times the gains)"),
    "transition_seconds": (float, 0.0, _in(0.0, 60.0), "seconds in [0, 60] (after a skill switch, extra help "
                           "for this long: 0 = none)"),
    "transition_boost": (float, 2.0, _in(1.0, 100.0), "a float in [1, 100] (the help in a transition, as a "
                         "multiple of the lesson's scale, at most 1: withdrawn with the lessons)"),
    "help_cost": (float, 0.0, _in(0.0, 100.0), "a float in [0, 100] (each decision's reward loses this times the help "
                  "needed, BalanceAssistant.help_used: 0 = the paper's, help is free)"),
    "balance_stiffness": (float, 2000.0, _in(0.0, 1e5), "N m/rad in [0, 1e5] (pelvis roll and pitch)"),
    "balance_damping": (float, 200.0, _in(0.0, 1e4), "N m s/rad in [0, 1e4]"),
    "balance_dead_zone": (float, 0.0, _in(0.0, 90.0), "degrees in [0, 90] (a safety net: no balancing torque "
                          "while the pelvis tilts less than this, toward this tilt beyond it; 0 = the paper's: "
                          "toward upright from any tilt)"),
    "pitch_share": (float, 1.0, _in(0.0, 1.0), "a float in [0, 1] (the balancing gains about pitch, as a share "
                    "of those about roll; 0: the policy keeps its own sagittal balance)"),
    "heading_stiffness": (float, 200.0, _in(0.0, 1e5), "N m/rad in [0, 1e5] (pelvis yaw toward +x; 0 = off)"),
    "heading_damping": (float, 20.0, _in(0.0, 1e4), "N m s/rad in [0, 1e4]"),
    "lateral_stiffness": (float, 400.0, _in(0.0, 1e5), "N/m in [0, 1e5] (toward the path y = 0)"),
    "lateral_damping": (float, 80.0, _in(0.0, 1e4), "N s/m in [0, 1e4]"),
    "propel_damping": (float, 150.0, _in(0.0, 1e4), "N s/m in [0, 1e4] (forward, when slower than the target)"),
    "brake_damping": (float, 150.0, _in(0.0, 1e4), "N s/m in [0, 1e4] (backward, when faster than the target)"),
    "weight_support": (float, 0.0, _in(0.0, 0.95), "a float in [0, 0.95] (the share of the biped's weight "
                       "the help lifts at the pelvis at scale 1, a constant upward force: 0 = none)"),
    "max_torque": (float, 1000.0, _in(0.0, 1e4), "N m in [0, 1e4] (bound on the balancing torque)"),
    "max_force": (float, 300.0, _in(0.0, 1e4), "N in [0, 1e4] (bound on the whole force: lateral, forward and "
                  "weight support)"),
}

#: How the global controller keeps the agents' lessons in step (controllers.py).
RULES = ("independent", "first", "majority", "mean")

#: The gains of the assistant, in the order ``BalanceAssistant`` reads them.
GAIN_KEYS = ("balance_stiffness", "balance_damping", "heading_stiffness", "heading_damping",
             "lateral_stiffness", "lateral_damping", "propel_damping", "brake_damping", "weight_support")


def key_table():
    """The ``[curriculum]`` keys as a Markdown table (docs/curriculum.md holds a copy; a test checks)."""
    rows = ["| key | default | valid |", "|---|---|---|"]
    rows += [f"| `{key}` | `{spec[1]!r}` | {spec[3]} |" for key, spec in CURRICULUM_KEYS.items()]
    return "\n".join(rows)


class CurriculumError(ValueError):
    """A bad ``[curriculum]`` table: one line naming the key and what is valid."""


def check_table(table):
    """The ``[curriculum]`` table with defaults filled in and every value checked; raises
    CurriculumError naming the first bad key."""
    if not isinstance(table, dict):
        raise CurriculumError("[curriculum] must be a table")
    resolved = {key: spec[1] for key, spec in CURRICULUM_KEYS.items()}
    for key, value in table.items():
        if key not in CURRICULUM_KEYS:
            raise CurriculumError(f"unknown key curriculum.{key}; valid [curriculum] keys: {', '.join(CURRICULUM_KEYS)}")
        kind, _, check, valid = CURRICULUM_KEYS[key]
        if kind is float and _number(value):
            value = float(value)
        if kind is int and isinstance(value, float) and value.is_integer():
            value = int(value)
        if kind is not object and (not isinstance(value, kind) or (kind in (int, float) and isinstance(value, bool))):
            raise CurriculumError(f"curriculum.{key} = {value!r} has the wrong type; valid: {valid}")
        if check is not None and not check(value):
            raise CurriculumError(f"curriculum.{key} = {value!r} is out of range; valid: {valid}")
        resolved[key] = list(value) if key == "lessons" else value
    if resolved["balance_dead_zone"] > 0.0 and resolved["heading_stiffness"] > 0.0:
        raise CurriculumError(f"curriculum.balance_dead_zone = {resolved['balance_dead_zone']!r} needs "
                              "curriculum.heading_stiffness = 0 (the safety net catches tilts, it holds no heading)")
    return resolved


class Curriculum:
    """The lesson table of one skill, read from a ``[curriculum]`` table (``check_table``).

    >>> c = Curriculum({"enabled": True, "lessons": [1.0, 0.5, 0.0], "milestone_count": 2})
    >>> c.scale(0, 0), c.scale(0, 1), c.scale(0, 2), c.scale(2, 0)
    (1.0, 0.75, 0.5, 0.0)
    """

    def __init__(self, table=None):
        table = check_table(table or {})
        self.table = table
        self.enabled = table["enabled"]
        self.lessons = tuple(float(s) for s in table["lessons"])
        self.T = table["milestone_time"]
        self.k = table["milestone_count"]
        self.z = table["advance_factor"]
        self.L = table["reward_ratio"]
        self.w = table["progress_mix"]
        self.rule = table["global_rule"]
        self.n = table["episodes_averaged"]
        self.unassisted_share = table["unassisted_share"]
        self.unassisted_help_seconds = table["unassisted_help_seconds"]
        self.help_cost = table["help_cost"]
        self.gains = {key: table[key] for key in GAIN_KEYS}
        self.max_torque, self.max_force = table["max_torque"], table["max_force"]

    @property
    def last_lesson(self):
        return len(self.lessons) - 1

    def scale(self, lesson, milestones):
        """The assistance scale in force in ``lesson`` after ``milestones`` milestones (module docstring)."""
        if lesson >= self.last_lesson:
            return self.lessons[-1]
        here, there = self.lessons[lesson], self.lessons[lesson + 1]
        return here + min(milestones, self.k) / self.k * (there - here)

    def progress(self, time_alive, distance, target_speed):
        """τ = (1 - w) t + w max(d, 0) / v̂ (s); τ = t when the target speed v̂ ≤ 0."""
        if target_speed <= 0.0:
            return time_alive
        return (1.0 - self.w) * time_alive + self.w * max(distance, 0.0) / target_speed
