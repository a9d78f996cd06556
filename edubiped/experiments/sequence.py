"""A sequence of trainings, each starting from the ones before it: what ships, from its configs, in one command.

A sequence is a TOML file with a ``[sequence]`` table instead of ``[ppo]`` and ``[env]``: its stages in
order, each a shipped configuration (or a path), the stages or files whose policies start it
(``--initialize-from``) and ``--set`` overrides::

    [sequence]
    stages = ["walk", "joystick"]

    [sequence.walk]
    config = "walk"

    [sequence.joystick]
    config = "joystick"
    initialize_from = ["walk"]            # a stage's run; POLICY=STAGE for a multi-skill stage

``edubiped train SEQUENCE --run-id ID`` trains the stages one after another into ``results/ID/<stage>``:
a stage whose run has reached its ``max_steps`` is skipped, one under way is resumed, so the same
command continues a sequence that was stopped. At the end the last stage's policies are checked
against the acceptance of ``edubiped.pretrained`` (``edubiped evaluate --pretrained --policy``).
"""
from dataclasses import dataclass, field
from pathlib import Path

from edubiped.config import ConfigError, load_config, resolve_path, tomllib
from edubiped.rl.metrics import read_metrics
from edubiped.rl.runlock import RunLock
from edubiped.rl.runs import load_run_config, prepare_run_dir
from edubiped.rl.training import train_run

PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # the folder holding edubiped/


@dataclass(frozen=True)
class Stage:
    """One training of a sequence: its name (its run folder), configuration, what starts it, overrides."""

    name: str
    config: str
    initialize_from: tuple = ()
    overrides: tuple = field(default_factory=tuple)


def _read(path):
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML ({error})") from None


def is_sequence(name_or_path):
    """Whether the configuration ``name_or_path`` names is a sequence (has a ``[sequence]`` table)."""
    try:
        return "sequence" in _read(resolve_path(name_or_path))
    except (ConfigError, OSError):
        return False


def load_sequence(name_or_path):
    """The stages of a sequence file, each checked (its configuration loads, what starts it is an
    earlier stage or a file); ConfigError in one line naming the culprit."""
    path = resolve_path(name_or_path)
    table = _read(path).get("sequence") or {}
    names = table.get("stages")
    if not (isinstance(names, list) and names and all(isinstance(n, str) and n for n in names)
            and len(set(names)) == len(names)):
        raise ConfigError(f"{path}: sequence.stages must list the stages' names, each once, e.g. [\"walk\", \"joystick\"]")
    stages = []
    for name in names:
        spec = table.get(name)
        if not isinstance(spec, dict) or not isinstance(spec.get("config"), str):
            raise ConfigError(f"{path}: stage {name!r} needs a table [sequence.{name}] with config = \"NAME\"")
        unknown = set(spec) - {"config", "initialize_from", "set"}
        if unknown:
            raise ConfigError(f"{path}: [sequence.{name}] has unknown keys {sorted(unknown)}; valid: config, "
                              "initialize_from, set")
        starts = tuple(spec.get("initialize_from", ()))
        for source in starts:
            stage = source.partition("=")[2] if "=" in source else source
            if stage not in [s.name for s in stages] and _file(stage) is None:
                raise ConfigError(f"{path}: stage {name!r} starts from {stage!r}, which is neither an earlier stage "
                                  f"({', '.join(s.name for s in stages) or 'none'}) nor a file")
        stage = Stage(name, spec["config"], starts, tuple(spec.get("set", ())))
        load_config(stage.config, stage.overrides)  # a stage that cannot run fails before anything trains
        stages.append(stage)
    return stages


def _file(name):
    """A file a stage starts from: a path as given, else under the package's checkout
    (``edubiped/policies/stand.pt`` from any folder); None if neither is a file."""
    for path in (Path(name), PACKAGE_ROOT / name):
        if path.is_file():
            return path
    return None


def _sources(stage, run_dir, names):
    """The stage's --initialize-from arguments, earlier stages as their run folders."""
    resolved = []
    for source in stage.initialize_from:
        policy, _, target = source.rpartition("=")
        target = str(run_dir / target) if target in names else str(_file(target))
        resolved.append(f"{policy}={target}" if policy else target)
    return resolved


def _finished(stage_dir):
    """Whether the stage's run has reached its max_steps (the last row of its metrics.csv)."""
    if not (stage_dir / "config.toml").is_file() or not (stage_dir / "checkpoints" / "latest.pt").is_file():
        return False
    rows = read_metrics(stage_dir)
    return bool(rows) and int(rows[-1]["env_steps"]) >= int(load_run_config(stage_dir)["ppo"]["max_steps"])


def run_sequence(stages, run_dir, echo=print, progress_factory=None):
    """Train ``stages`` into ``run_dir/<stage>`` (module docstring); returns the last stage's trainer,
    or None when every stage had finished. A stopped stage (Ctrl-C, SIGTERM) stops the sequence with
    its trainer's ``interrupted`` set, to be continued by the same call."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    trainer = None
    for number, stage in enumerate(stages, 1):
        stage_dir = run_dir / stage.name
        if _finished(stage_dir):
            echo(f"stage {number}/{len(stages)} {stage.name}: done ({stage_dir})")
            continue
        resume = (stage_dir / "checkpoints" / "latest.pt").is_file()
        echo(f"stage {number}/{len(stages)} {stage.name}: {'resuming' if resume else 'training'} {stage.config}"
             + (f" from {', '.join(stage.initialize_from)}" if stage.initialize_from and not resume else ""))
        with RunLock(stage_dir, echo=echo):
            prepare_run_dir(run_dir, stage.name, resume=resume, force=not resume)
            config = load_run_config(stage_dir) if resume else load_config(stage.config, stage.overrides)
            progress = progress_factory(stage.name) if progress_factory is not None else None
            try:
                trainer = train_run(config, stage_dir, resume=resume,
                                    initialize_from=[] if resume else _sources(stage, run_dir,
                                                                                [s.name for s in stages]),
                                    echo=progress.write if progress is not None else echo, progress=progress)
            finally:
                if progress is not None:
                    progress.close()
        if trainer.interrupted:
            return trainer
    return trainer


def summary(stages, run_dir):
    """What the sequence took: one line per stage and the total, "name: env steps in s of training",
    the training time each stage's ``wall_seconds`` (metrics.csv: its rounds' rollouts and updates,
    carried over a stop and a resume; checkpoints, plots and compiling not counted)."""
    lines, steps, seconds = [], 0, 0.0
    for stage in stages:
        rows = read_metrics(Path(run_dir) / stage.name)
        stage_steps = int(rows[-1]["env_steps"]) if rows else 0
        stage_seconds = float(rows[-1]["wall_seconds"]) if rows else 0.0
        lines.append(f"  {stage.name}: {stage_steps:,} env steps in {stage_seconds:,.1f} s of training")
        steps, seconds = steps + stage_steps, seconds + stage_seconds
    return lines + [f"  all {len(stages)} stages: {steps:,} env steps in {seconds / 60:.1f} minutes of training"]

