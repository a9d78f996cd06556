"""The skills as data (seed paper §5.5): one ``Skill`` entry per motion skill, the one table of them.

A skill is a name and

- ``reward``: its reward composition, {term: weight} over the terms of ``edubiped.envs.rewards``;
- ``target_velocity``: the env's target speed at an episode's start (m/s along +x, or [low, high]
  to draw one per episode), as in a single-skill run;
- ``turn_rate``: its commanded turn rate (rad/s, or [low, high]; None: it is not asked to turn);
- ``speed_range``: (low, high) m/s, the target speeds a ``ControllerAgent`` may ask of it (the
  heuristic draws v̂ ~ U(low, high); the player's speed axis is clipped into it);
- ``termination_height`` (m) and ``termination_angle`` (degrees): its early-termination rule;
- ``curriculum``: the shipped configuration (``edubiped/configs/<name>.toml``) whose
  ``[curriculum]`` table is this skill's Balance Assistant curriculum in a multi-skill run;
- ``ppo``: {key: value} overrides of the run's ``[ppo]`` table for this skill's policy.

``SKILL_TABLE`` holds stand and walk. Adding a skill is one ``add_skill(Skill(...))`` call (plus, if
it needs one, a reward term in ``rewards.py``): ``examples/walk_backwards.py`` adds walking
backwards. The env's per-skill defaults (``edubiped.envs.config.SKILL_DEFAULTS``) derive from here.
"""
import math
from dataclasses import dataclass, field

from edubiped.envs import rewards

#: The env keys a skill sets (the rest of ``[env]`` is common to every skill of an env).
PER_SKILL_ENV_KEYS = ("target_velocity", "turn_rate", "termination_height", "termination_angle", "reward")


@dataclass(frozen=True)
class Skill:
    """One motion skill (module docstring)."""

    name: str
    reward: dict
    target_velocity: object
    speed_range: tuple
    termination_height: float
    termination_angle: float
    curriculum: str
    ppo: dict = field(default_factory=dict)
    turn_rate: object = None

    def env_defaults(self):
        """The env keys this skill sets: what ``resolve_config`` lays over the common defaults."""
        return {key: getattr(self, key) for key in PER_SKILL_ENV_KEYS}


#: Every skill by name. Extend with ``add_skill``, never by assignment (the env defaults follow it).
SKILL_TABLE = {}
#: The env's defaults per skill, derived from SKILL_TABLE (``edubiped.envs.config`` reads it).
ENV_DEFAULTS = {}


def valid_skills():
    return ", ".join(SKILL_TABLE)


def check_skill(name):
    """``name`` if it is a skill, else ValueError naming it and the valid skills."""
    if name not in SKILL_TABLE:
        raise ValueError(f"unknown skill {name!r}; valid skills: {valid_skills()}")
    return name


def add_skill(skill):
    """Add ``skill`` to the table (and its env defaults); ValueError in one line for a name taken,
    an unknown reward term, a negative weight or a speed range that is not low <= high in [-3, 3]."""
    if not isinstance(skill, Skill):
        raise ValueError(f"add_skill takes a Skill, got {skill!r}")
    if skill.name in SKILL_TABLE:
        raise ValueError(f"skill {skill.name!r} exists already; skills: {valid_skills()}")
    rewards.check_weights(skill.reward)
    low, high = skill.speed_range
    if not (all(isinstance(v, (int, float)) and math.isfinite(v) for v in (low, high)) and -3.0 <= low <= high <= 3.0):
        raise ValueError(f"skill {skill.name!r}: speed_range {skill.speed_range!r} is not valid; "
                         "valid: (low, high) m/s with -3 <= low <= high <= 3")
    SKILL_TABLE[skill.name] = skill
    ENV_DEFAULTS[skill.name] = skill.env_defaults()
    return skill


add_skill(Skill("walk", reward=rewards.WALK, target_velocity=1.0, speed_range=(0.6, 1.4),
                termination_height=0.55, termination_angle=60.0, curriculum="walk"))
add_skill(Skill("stand", reward=rewards.STAND, target_velocity=0.0, speed_range=(0.0, 0.0),
                termination_height=0.6, termination_angle=45.0, curriculum="stand"))
