"""The environment's configuration: defaults, the skills' own values, and the checks.

``resolve_config(skill, config)`` gives the full configuration of a skill; the keys and their
valid ranges are in ``edubiped.config.ENV_KEYS`` (one table for the env and the trainer).
"""
from edubiped.config import ENV_KEYS, ConfigError, check_value
from edubiped.envs import rewards
from edubiped.envs.skills import ENV_DEFAULTS, check_skill

#: Every env key's default (``edubiped.config.ENV_KEYS`` gives its meaning and valid range).
COMMON_DEFAULTS = {key: spec[1] for key, spec in ENV_KEYS.items() if key not in ("skill", "num_agents")}
#: Each skill's own env values, derived from the skill table (``edubiped.envs.skills.SKILL_TABLE``).
SKILL_DEFAULTS = ENV_DEFAULTS
#: The shipped skills (``skills.SKILL_TABLE`` also holds any added later).
SKILLS = tuple(SKILL_DEFAULTS)
VALID_KEYS = ("skill", "num_agents") + tuple(COMMON_DEFAULTS)


def resolve_config(skill, config=None):
    """The full configuration of a skill: defaults, then the skill's, then ``config``'s keys.

    An unknown skill or key, or a value of the wrong type or range, raises ValueError naming it.
    ``skill`` and ``num_agents`` may appear in ``config`` too (a TOML ``[env]`` table).
    """
    config = dict(config or {})
    skill = config.pop("skill", skill)
    config.pop("num_agents", None)
    check_skill(skill)
    resolved = dict(COMMON_DEFAULTS)
    resolved.update(SKILL_DEFAULTS[skill])
    resolved.update(config)
    for key, value in resolved.items():
        try:
            resolved[key] = check_value("env", key, value)
        except ConfigError as error:
            raise ValueError(str(error)) from None
    if 0.0 < resolved["gait_period"] <= resolved["swing_seconds"]:
        raise ValueError(f"env.gait_period = {resolved['gait_period']!r} must be longer than env.swing_seconds = "
                         f"{resolved['swing_seconds']!r} (each foot swings swing_seconds of every gait_period), or 0")
    resolved["skill"] = skill
    reward = resolved["reward"] or SKILL_DEFAULTS[skill]["reward"]
    if isinstance(reward, str):
        if reward not in rewards.COMPOSITIONS:
            raise ValueError(f"env.reward = {reward!r} is not a reward composition; valid: "
                             f"{', '.join(rewards.COMPOSITIONS)} or a table {{term = weight}}")
        reward = rewards.COMPOSITIONS[reward]
    resolved["reward"] = dict(reward)
    rewards.check_weights(resolved["reward"])
    return resolved


def config_table():
    """The env's keys as a Markdown table: default, per-skill values and what is valid
    (docs/environment.md holds a copy; a test checks)."""
    rows = ["| key | default | per skill | valid |", "|---|---|---|---|"]
    for key, default in COMMON_DEFAULTS.items():
        per_skill = ", ".join(f"{skill}: `{SKILL_DEFAULTS[skill][key]!r}`" for skill in SKILLS  # the shipped ones
                              if key in SKILL_DEFAULTS[skill] and key != "reward")
        if key == "reward":
            per_skill = "each skill's weights (the reward table)"
        rows.append(f"| `{key}` | `{default!r}` | {per_skill} | {ENV_KEYS[key][3]} |")
    return "\n".join(rows)
