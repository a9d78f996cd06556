"""Training configuration: TOML files with ``[ppo]``, ``[env]`` and ``[run]`` tables.

This module is the one table of every configuration key: its type, default and valid range.
``[ppo]`` keys follow ML-Agents' trainer configuration and Table 1 of the seed paper. ``[env]`` keys
are the biped environment's (``ENV_KEYS``): ``edubiped.envs.resolve_config`` fills in the defaults
(the common ones here, then the skill's own) and checks every key with ``check_value``, the same
check the trainer runs on a TOML file before anything is built. ``[run]`` holds the bookkeeping:
which environment, seed, device, checkpoint interval. ``[curriculum]`` is the Balance Assistant's
lesson table (``curriculum.lessons.CURRICULUM_KEYS``). Every key is checked (type and a range that
makes physical and numerical sense), so a typo or an impossible value is a one-line error naming
the key instead of a silently ignored setting or a simulation that blows up.

Shipped configurations live in ``edubiped/configs/`` and are named without ``.toml`` (``walk``,
``stand``, ``paper``); any other argument is read as a path. ``--set table.key=value`` overrides a key;
the value is parsed as TOML (``1e-4``, ``true``, ``"walk"``) and, failing that, taken as a string.
"""
import copy
import math
from pathlib import Path

from curriculum.lessons import CURRICULUM_KEYS
from edubiped.files import atomic_write_text

try:  # Python ≥ 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

CONFIG_DIR = Path(__file__).with_name("configs")


class ConfigError(ValueError):
    """A configuration problem, explained in one line that names the key."""


# Each key: (type, default, check or None, what is valid). Types: float accepts an int too.
def _positive(x):
    return x > 0


def _non_negative(x):
    return x >= 0


def _unit_open(x):
    return 0 < x <= 1


def _unit_closed(x):
    return 0 <= x <= 1


def _speed_or_range(x):
    if isinstance(x, (list, tuple)):
        return len(x) == 2 and all(_is_number(v) and -3.0 <= v <= 3.0 for v in x) and x[0] <= x[1]
    return _is_number(x) and -3.0 <= x <= 3.0


def _is_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _in(low, high, low_open=False):
    return lambda x: (low < x if low_open else low <= x) and x <= high


PPO_KEYS = {
    "gamma": (float, 0.995, _unit_closed, "a float in [0, 1]"),
    "lambd": (float, 0.95, _unit_closed, "a float in [0, 1]"),
    "buffer_size": (int, 20480, _positive, "an int > 0 (env steps per update, all agents)"),
    "batch_size": (int, 2048, _positive, "an int > 0 (minibatch size)"),
    "num_epoch": (int, 3, _positive, "an int > 0"),
    "learning_rate": (float, 3.0e-4, _positive, "a float > 0"),
    "learning_rate_schedule": (str, "linear", lambda s: s in ("linear", "constant"), '"linear" or "constant"'),
    "learning_rate_warmup": (int, 0, lambda x: x >= 0, "an int ≥ 0 (env steps over which the learning rate "
                             "grows linearly to its schedule's; 0 = none)"),
    "time_horizon": (int, 1000, _positive, "an int > 0 (steps per agent before a segment is cut)"),
    "max_steps": (int, 1_000_000, _positive, "an int > 0 (total env steps)"),
    "beta": (float, 5.0e-3, _non_negative, "a float ≥ 0 (entropy bonus)"),
    "epsilon": (float, 0.2, _unit_open, "a float in (0, 1] (clip range)"),
    "normalize": (bool, True, None, "true or false"),
    "num_layers": (int, 3, _positive, "an int > 0"),
    "hidden_units": (int, 512, _positive, "an int > 0"),
    "activation": (str, "tanh", lambda s: s in ("tanh", "relu", "elu", "silu"), '"tanh", "relu", "elu" or "silu"'),
    "recurrent": (bool, False, lambda b: b is False, "false (recurrent policies are not implemented)"),
    "curiosity": (bool, False, lambda b: b is False, "false (curiosity is not implemented)"),
    "value_loss_coef": (float, 0.5, _non_negative, "a float ≥ 0"),
    "clip_value_loss": (bool, False, None, "true or false"),
    "max_grad_norm": (float, 0.5, _positive, "a float > 0"),
    "adam_eps": (float, 1.0e-5, _positive, "a float > 0"),
    "init_log_std": (float, 0.0, lambda x: -5 <= x <= 2, "a float in [-5, 2]"),
    "log_std_schedule": (str, "learned", lambda s: s in ("learned", "linear"),
                         '"learned" (log σ a trained parameter) or "linear" (log σ from init_log_std to '
                         'final_log_std over max_steps, not trained)'),
    "final_log_std": (float, -2.0, lambda x: -5 <= x <= 2, "a float in [-5, 2] (log σ at max_steps, when "
                      "log_std_schedule = \"linear\")"),
    "obs_clip": (float, 10.0, _positive, "a float > 0"),
    "normalize_advantage": (bool, True, None, "true or false"),
    "normalize_reward": (bool, True, None, "true or false (scale rewards by the std of the return)"),
    "symmetry_weight": (float, 0.0, _non_negative,
                        "a float ≥ 0 (weight w of Yu et al. 2018's mirror-symmetry loss; 0 = off; the biped only)"),
}

RUN_KEYS = {
    "env": (str, "biped", lambda s: s in ("biped", "toy"), '"biped" or "toy" (a point-mass test env)'),
    "seed": (int, 0, _non_negative, "an int ≥ 0"),
    "device": (str, "cpu", lambda s: s in ("cpu", "cuda"), '"cpu" or "cuda"'),
    "torch_threads": (int, 2, _positive, "an int > 0 (torch threads for the PPO update)"),
    "rollout_threads": (int, 1, _positive, "an int > 0 (torch threads while collecting a rollout)"),
    "threads": (int, 0, _in(0, 256), "an int in [0, 256]: numba's and torch's threads for this run "
                "(0 = as fast as possible alone: numba on every core, torch as torch_threads and rollout_threads)"),
    "checkpoint_interval": (int, 200_000, _positive, "an int > 0 (env steps between step_<N>.pt)"),
    "keep_checkpoints": (int, 3, _in(0, 10_000), "an int in [0, 10000]: how many step_<N>.pt to keep (the newest)"),
}

# The biped env's keys: (type, default, check, what is valid). A skill may have its own defaults
# (edubiped.envs.config.SKILL_DEFAULTS). ``object`` types are checked by their check alone.
ENV_KEYS = {
    "skill": (str, "walk", None, "a skill name such as \"walk\" or \"stand\""),
    "num_agents": (int, 8, _in(1, 4096), "an int in [1, 4096]"),
    "target_velocity": (object, 1.0, _speed_or_range,
                        "m/s along the commanded heading (+x when nothing turns): a number in [-3, 3], or "
                        "[low, high] to draw one per episode (and at each new command, env.command_interval)"),
    "turn_rate": (object, None, lambda x: x is None or _speed_or_range(x),
                  "rad/s, the commanded heading's turn rate (counter-clockwise seen from above): a number in "
                  "[-3, 3], or [low, high] to draw one as target_velocity; unset: no turning and no turn_rate "
                  "in the observation"),
    "command_interval": (float, 0.0, _in(0.0, 3600.0),
                         "seconds in [0, 3600]: the mean time between new commands drawn within an episode "
                         "(each wait uniform in [0.5, 1.5] times it); 0 = one command per episode"),
    "decision_period": (int, 6, _in(1, 100), "an int in [1, 100] (physics steps per action)"),
    "physics_dt": (float, 0.005, _in(0.0, 0.01, low_open=True),
                   "seconds in (0, 0.01] (the biped is stable up to 8 ms under random targets)"),
    "episode_steps": (int, 1000, _in(1, 1_000_000), "an int in [1, 1000000] (decisions per episode)"),
    "termination_height": (float, 0.55, _in(0.0, 2.0), "metres in [0, 2] (pelvis height)"),
    "termination_angle": (float, 60.0, _in(0.0, 180.0), "degrees in [0, 180] (torso tilt)"),
    "terminate_on_contact": (bool, True, None, "true or false"),
    "height_threshold": (float, 0.9, _in(0.0, 2.0, low_open=True),
                         "metres in (0, 2] (the height term charges a pelvis below it; standing: 0.995 m)"),
    "swing_seconds": (float, 0.4, _in(0.0, 5.0, low_open=True),
                      "seconds in (0, 5] (the air time a step should last: the air_time reward term)"),
    "gait_period": (float, 0.0, _in(0.0, 10.0),
                    "seconds in [0, 10]: 0 = no gait clock; else the stride period of a clock the agent observes "
                    "(the observation's gait_clock) and the gait_contact reward term follows"),
    "gait_cadence_exponent": (float, 0.0, _in(0.0, 2.0),
                              "a float in [0, 2]: α of the gait clock's period P(v̂) = gait_period (1 m/s / v̂)^α at the "
                              "commanded speed v̂ (edubiped.envs.rewards.clock_period); 0 = gait_period at every speed"),
    "gait_cadence_ramp": (int, 0, _in(0, 10**12),
                          "env steps >= 0: in training, α grows linearly from 0 to gait_cadence_exponent over the "
                          "run's first gait_cadence_ramp env steps (edubiped.envs.rewards.ramped_cadence_exponent); "
                          "0 = gait_cadence_exponent from the start. Evaluation and play use gait_cadence_exponent"),
    "gait_clock_pauses": (bool, False, None,
                          "true or false: true = the gait clock stands still while an agent's commanded speed and "
                          "turn rate are both 0 (a stand has no stride to keep time for)"),
    "velocity_window": (int, 10, _in(1, 10_000), "an int in [1, 10000] (physics steps)"),
    "reset_noise": (float, 0.02, _in(0.0, 0.5), "rad and rad/s in [0, 0.5]"),
    "push_force": (float, 0.0, _in(0.0, 5000.0), "newtons in [0, 5000] (0 = no random pushes)"),
    "push_duration": (float, 0.2, _in(0.0, 10.0), "seconds in [0, 10]"),
    "push_interval": (float, 4.0, _in(0.0, 3600.0, low_open=True), "seconds in (0, 3600]"),
    "friction": (float, 1.1, _in(0.0, 10.0), "a Coulomb coefficient in [0, 10]"),
    "reward": (object, None, lambda x: x is None or isinstance(x, (dict, str)),
               "a table {term = weight} (valid terms: edubiped.envs.rewards.TERMS) or the name of a "
               "composition of edubiped.envs.rewards.COMPOSITIONS (\"walk\", \"paper_walk\", \"stand\")"),
}

def _names(x):
    return isinstance(x, (list, tuple)) and all(isinstance(v, str) and v for v in x) and len(set(x)) == len(x)


# A multi-skill run (seed paper §5.5; edubiped/rl/multiskill.py, docs/multiskill.md). Skill names are
# checked against the skill table (edubiped.envs.skills) when the run is built.
MULTISKILL_KEYS = {
    "skills": (object, ["stand", "walk"], lambda x: _names(x) and len(x) >= 1,
               "a list of distinct skill names (edubiped.envs.skills.SKILL_TABLE)"),
    "policy": (str, "per_skill", lambda s: s in ("per_skill", "shared"),
               '"per_skill" (one PPO policy per skill) or "shared" (the baseline: one policy, the reward switched)'),
    "setup": (str, "together", lambda s: s in ("together", "staged", "one_at_a_time"),
              '"together" (all skills from the start), "staged" (staged_skills alone for stage_steps, then all) '
              'or "one_at_a_time" (each skill alone for stage_steps, in the order of skills)'),
    "staged_skills": (object, ["walk"], lambda x: _names(x) and len(x) >= 1,
                      "a list of skill names among skills (trained alone first under setup = \"staged\")"),
    "stage_steps": (int, 500_000, _positive, "an int > 0 (env steps of a stage)"),
    "input_scope": (str, "per_agent", lambda s: s in ("per_agent", "global"),
                    '"per_agent" (one heuristic decision per agent) or "global" (one for all: they switch together)'),
    "switch_probability": (float, 0.01, _unit_closed, "a float in [0, 1] (per decision, per agent or for all)"),
    "switch_at": (str, "none", None, 'a foot event of edubiped.envs.controller.FOOT_EVENTS ("none": at once)'),
    "switch_timeout": (float, 1.0, _in(0.0, 60.0), "seconds in [0, 60] (a timed switch happens by then)"),
    # ML-Agents gives each behaviour its own hyperparameters; here a policy's differ from [ppo] where
    # this says so (checked against [ppo]'s keys when the run is built, edubiped.rl.multiskill.check_multiskill)
    "skill_env": (object, {}, lambda x: isinstance(x, dict) and all(isinstance(v, dict) for v in x.values()),
                  "a table of tables, {SKILL = {ENV_KEY = value, ...}}: a skill's [env] keys that differ from [env] "
                  "(target_velocity, turn_rate, termination_height, termination_angle, reward), e.g. "
                  "{stand = {reward = \"upright_stand\"}}"),
    "policy_ppo": (object, {}, lambda x: isinstance(x, dict) and all(isinstance(v, dict) for v in x.values()),
                   "a table of tables, {POLICY = {PPO_KEY = value, ...}}: a policy's [ppo] keys that differ "
                   "from [ppo], e.g. {stand = {num_layers = 3, hidden_units = 512}}"),
}

# The [curriculum] keys are the curriculum package's own table (curriculum/lessons.py), included here.
TABLES = {"ppo": PPO_KEYS, "env": ENV_KEYS, "run": RUN_KEYS, "curriculum": CURRICULUM_KEYS,
          "multiskill": MULTISKILL_KEYS}
TABLE_NAMES = ", ".join(TABLES)
#: Tables only in a configuration that has them (filled with their defaults there).
OPTIONAL_TABLES = ("multiskill",)


def defaults():
    """The built-in configuration (Table 1 for ``[ppo]``). Of ``[env]`` only ``skill`` and
    ``num_agents``: the env fills in the rest, with the skill's own defaults. No optional table."""
    tables = {table: {k: spec[1] for k, spec in keys.items()} for table, keys in TABLES.items()
              if table not in OPTIONAL_TABLES}
    tables["env"] = {key: tables["env"][key] for key in ("skill", "num_agents")}
    return tables


def check_value(table, key, value):
    """Return ``value`` converted to the key's type, or raise ConfigError naming the key and what
    would be valid. ``table`` is "ppo", "env" or "run"."""
    keys = TABLES[table]
    if key not in keys:
        valid = ", ".join(keys)
        raise ConfigError(f"unknown key {table}.{key}; valid [{table}] keys: {valid}")
    kind, _, check, valid = keys[key]
    if kind is object:
        if not check(value):
            raise ConfigError(f"{table}.{key} = {value!r} is not valid; valid: {valid}")
        return value
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)  # 1 is a fine learning rate spelling... of 1.0
    if kind is int and isinstance(value, float) and value.is_integer():
        value = int(value)  # 1e6 in TOML is a float; max_steps = 1e6 should still work
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ConfigError(f"{table}.{key} = {value!r} has the wrong type; valid: {valid}")
    if kind is float and not math.isfinite(value):
        raise ConfigError(f"{table}.{key} = {value!r} is not finite; valid: {valid}")
    if check is not None and not check(value):
        raise ConfigError(f"{table}.{key} = {value!r} is out of range; valid: {valid}")
    return value


def validate(config):
    """Check every table and key; return a new dict filled with defaults for missing keys."""
    if not isinstance(config, dict):
        raise ConfigError("a configuration must be a TOML table")
    unknown = sorted(set(config) - set(TABLES))
    if unknown:
        raise ConfigError(f"unknown table(s) {unknown}; valid tables: {TABLE_NAMES}")
    resolved = defaults()
    for table, values in config.items():
        if not isinstance(values, dict):
            raise ConfigError(f"[{table}] must be a table, got {values!r}")
        if table in OPTIONAL_TABLES:
            resolved[table] = {k: copy.deepcopy(spec[1]) for k, spec in TABLES[table].items()}
        for key, value in values.items():
            if table == "env" and config.get("run", {}).get("env", "biped") != "biped":
                resolved[table][key] = value  # another env (the toy) checks its own keys
            else:
                resolved[table][key] = check_value(table, key, value)
    ppo = resolved["ppo"]
    if ppo["batch_size"] > ppo["buffer_size"]:
        raise ConfigError(
            f"ppo.batch_size = {ppo['batch_size']} is larger than ppo.buffer_size = "
            f"{ppo['buffer_size']}; valid: batch_size ≤ buffer_size"
        )
    if resolved["env"]["num_agents"] > ppo["buffer_size"]:
        raise ConfigError(
            f"env.num_agents = {resolved['env']['num_agents']} is larger than ppo.buffer_size; "
            "valid: num_agents ≤ buffer_size"
        )
    return resolved


def resolve_path(name_or_path):
    """A shipped config name (``walk``) or a path to a TOML file."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        path = CONFIG_DIR / f"{name_or_path}.toml"
        if not path.exists():
            shipped = ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.toml")))
            raise ConfigError(f"no config named {name_or_path!r}; shipped configs: {shipped}, or a .toml path")
    if not path.exists():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    return path


def parse_override(text):
    """``"ppo.learning_rate=1e-4"`` → ``("ppo", "learning_rate", 0.0001)``."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected TABLE.KEY=VALUE, e.g. ppo.learning_rate=1e-4")
    dotted, raw = text.split("=", 1)
    parts = dotted.strip().split(".")
    if len(parts) != 2 or not all(parts):
        raise ConfigError(f"--set {text!r}: expected TABLE.KEY=VALUE with TABLE one of {TABLE_NAMES}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word such as walk: take it as a string
    return parts[0], parts[1], value


def apply_overrides(config, overrides):
    """Apply ``--set`` strings to a (raw) config dict; returns a new dict."""
    config = copy.deepcopy(config)
    for text in overrides:
        table, key, value = parse_override(text)
        if table not in TABLES:
            raise ConfigError(f"--set {text!r}: unknown table {table!r}; valid tables: {TABLE_NAMES}")
        config.setdefault(table, {})[key] = value
    return config


def load_config(name_or_path, overrides=()):
    """Read, override and validate a configuration; returns the resolved dict."""
    path = resolve_path(name_or_path)
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML ({error})") from None
    return validate(apply_overrides(raw, overrides))


# -- a tiny TOML writer (enough for our tables of scalars, lists and inline tables) ------------------------------------
def toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # repr round-trips exactly and always has a '.' or 'e'
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):  # an inline table, such as [env] reward = {velocity = 1.0, ...}
        return "{" + ", ".join(f"{toml_value(str(k))} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise ConfigError(f"cannot write {value!r} ({type(value).__name__}) to TOML")


def dumps_toml(config):
    """Write ``{table: {key: scalar}}`` as TOML text."""
    lines = []
    for table, values in config.items():
        lines.append(f"[{table}]")
        for key, value in values.items():
            lines.append(f"{key} = {toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def write_toml(config, path):
    """Write the config atomically (temp file in the same folder, then os.replace)."""
    return atomic_write_text(path, dumps_toml(config))
