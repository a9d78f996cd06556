"""A first run in seconds: the env as Python while a background process compiles it.

On a machine whose numba cache does not yet hold the env's kernels, a first ``BipedEnv`` (what
``gymnasium.make("EduBiped-Walk-v0")`` builds) or ``edubiped play`` would wait about a minute for
numba before the biped moves (``jit_cold_s``, docs/performance.md). Instead,
``start_if_cold`` starts ``python -m edubiped.envs.warmup``, which compiles the env's kernels into
the on-disk cache, first for one agent, then for a training's many, and runs this process's kernels
as Python until the single agent's are there (``physics.compile.run_as_python_until``): the first
step comes within a second, the biped runs slower than real time for that minute, then at full
speed from the cache. The arithmetic is the same both ways (tests/test_compile_cache.py). The
process goes on to compile a training's kernels, so that a first ``edubiped train`` after a first
``play`` starts from a warm cache.

A training itself compiles in the foreground: its 16 agents as Python beside the background's
compile, walk.toml's first round ended after 4 min 11 s, against 2 min 13 s compiled in the
foreground (the same returns; both beside another training, docs/performance.md).

A file per phase, named after the CPU, Python and numba, in the keyed cache folder
(``edubiped.NUMBA_CACHE_DIR``) marks a cache that holds that phase's kernels; a changed source gets
a new folder, so an edit warms up again. ``BipedEnv`` and ``edubiped play`` call
``start_if_cold``; trainings, the suite and everything else compile in the foreground, as does
``EDUBIPED_COMPILE=foreground``.
"""
import hashlib
import os
import subprocess
import sys
import tempfile

import numba

import physics.compile

_started = None  # this process's compiler (a Popen), once started

#: What the background compiles, in this order, each marked done by its own stamp: the single-agent
#: env (``gymnasium.make``, ``edubiped play``), then a training's many agents (the parallel stepper).
PHASES = ("env", "training")


def stamp_path(phase="env"):
    """The file that marks the keyed cache folder as holding ``phase``'s kernels for this CPU, Python
    and numba (numba's cache keys its files by all three), or None where numba has no keyed folder
    (it then caches beside the sources)."""
    import edubiped
    from llvmlite import binding

    if edubiped.NUMBA_CACHE_DIR is None:
        return None
    cpu = (f"{binding.get_host_cpu_name()} {binding.get_host_cpu_features().flatten()} "
           f"{sys.version_info[:2]} {numba.__version__}")
    return os.path.join(edubiped.NUMBA_CACHE_DIR, f"{phase}-compiled-{hashlib.sha1(cpu.encode()).hexdigest()[:12]}")


def start_if_cold(phase="env"):
    """Where the cache lacks ``phase``'s kernels, start compiling them in the background and run as
    Python until they are there (module docstring); else, or under ``EDUBIPED_COMPILE=foreground``,
    ``NUMBA_DISABLE_JIT=1`` or a numba that cannot (``physics.compile.CAN_RUN_AS_PYTHON``), nothing.
    Says so in one line on stderr."""
    global _started
    if (_started is not None or not physics.compile.CAN_RUN_AS_PYTHON
            or os.environ.get("EDUBIPED_COMPILE") == "foreground"):
        return
    stamp = stamp_path(phase)
    if stamp is None or os.path.exists(stamp):
        return
    try:
        _started = subprocess.Popen([sys.executable, "-m", "edubiped.envs.warmup", os.path.dirname(stamp)],
                                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    env=dict(os.environ, EDUBIPED_COMPILE="foreground"))
    except OSError:  # no interpreter to start (an embedded Python): compile here, as before
        return
    print("edubiped: first run of this version on this machine: compiling the simulator in the background "
          "(about a minute); until then it runs as Python, slower than real time", file=sys.stderr)
    physics.compile.run_as_python_until(lambda: os.path.exists(stamp) or _started.poll() is not None)


def compile_phase(phase):
    """Compile ``phase``'s kernels into the on-disk cache by running them: for "env" the walk and the
    stand as ``gymnasium.make`` builds them (one agent, no autoreset; ``edubiped play``'s biped, both
    skills in one env, runs the same kernels and compiles under a second more), for "training" 16
    agents with autoreset on numba's threads, as ``edubiped train`` steps them (walk.toml and
    joystick_stand.toml then compile about a second more)."""
    import numpy as np

    from edubiped.envs.vector import BipedVecEnv

    runs = [(1, "walk", False), (1, "stand", False)] if phase == "env" else [(16, "walk", True)]
    for agents, skill, autoreset in runs:
        env = BipedVecEnv(agents, skill=skill, autoreset=autoreset)
        env.reset(seed=0)
        for _ in range(2):
            env.step(np.zeros((agents,) + env.single_action_space.shape))


def main(folder):
    for phase in PHASES:
        compile_phase(phase)
        stamp = stamp_path(phase)
        with tempfile.NamedTemporaryFile("w", dir=folder, delete=False) as out:  # atomic: whole or absent
            out.write(f"this cache folder holds the {phase} kernels for this CPU (edubiped.envs.warmup)\n")
        os.replace(out.name, stamp)


if __name__ == "__main__":
    main(sys.argv[1])
