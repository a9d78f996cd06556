"""A first run in seconds: the env as Python while a background process compiles it.

On a machine whose numba cache does not yet hold the env's kernels, the first ``BipedEnv`` (what
``gymnasium.make("EduBiped-Walk-v0")`` builds) and the first ``edubiped play`` would wait about a
minute for numba before the biped moves (``jit_cold_s``, docs/performance.md). Instead,
``start_if_cold`` starts ``python -m edubiped.envs.warmup``, which compiles the single-agent env's
kernels into the on-disk cache, and runs this process's kernels as Python until it is done
(``physics.compile.run_as_python_until``): the first step comes within a second, the biped runs
slower than real time for that minute, then at full speed from the cache. The arithmetic is the same
both ways, bit for bit (tests/test_compile_cache.py).

A file named after the CPU in the keyed cache folder (``edubiped.NUMBA_CACHE_DIR``) marks a cache that
holds them; a changed source gets a new folder, so an edit warms up again. Trainings and the tests
compile in the foreground as before (many agents, a parallel stepper): only the single-agent env and
``play`` call ``start_if_cold``. ``EDUBIPED_COMPILE=foreground`` turns it off.
"""
import hashlib
import os
import subprocess
import sys
import tempfile

import numba

import physics.compile

_started = None  # this process's compiler (a Popen), once started


def stamp_path():
    """The file that marks the keyed cache folder as holding the env's kernels for this CPU, or None
    where numba has no keyed folder (it then caches beside the sources)."""
    import edubiped
    from llvmlite import binding

    if edubiped.NUMBA_CACHE_DIR is None:
        return None
    cpu = f"{binding.get_host_cpu_name()} {binding.get_host_cpu_features().flatten()}"
    return os.path.join(edubiped.NUMBA_CACHE_DIR, f"env-compiled-{hashlib.sha1(cpu.encode()).hexdigest()[:12]}")


def start_if_cold():
    """Where the cache is cold, start compiling the env in the background and run as Python until it
    is done (module docstring); else, or under ``EDUBIPED_COMPILE=foreground`` or
    ``NUMBA_DISABLE_JIT=1``, nothing. Says so in one line on stderr."""
    global _started
    if _started is not None or numba.config.DISABLE_JIT or os.environ.get("EDUBIPED_COMPILE") == "foreground":
        return
    stamp = stamp_path()
    if stamp is None or os.path.exists(stamp):
        return
    _started = subprocess.Popen([sys.executable, "-m", "edubiped.envs.warmup", stamp],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env=dict(os.environ, EDUBIPED_COMPILE="foreground"))
    print("edubiped: first run of this version on this machine: compiling the simulator in the background "
          "(about a minute); until then it runs as Python, slower than real time", file=sys.stderr)
    physics.compile.run_as_python_until(lambda: _started.poll() is not None)


def compile_env():
    """Compile what the single-agent env runs into the on-disk cache: the walk and the stand as
    ``gymnasium.make`` builds them (one agent, no autoreset). ``edubiped play``'s biped (both skills
    in one env) runs the same kernels: after this its first steps compile under a second more."""
    import numpy as np

    from edubiped.envs.vector import BipedVecEnv

    for skill in ("walk", "stand"):
        env = BipedVecEnv(1, skill=skill, autoreset=False)
        env.reset(seed=0)
        for _ in range(2):
            env.step(np.zeros((1,) + env.single_action_space.shape))


def main(stamp):
    compile_env()
    folder = os.path.dirname(stamp)
    with tempfile.NamedTemporaryFile("w", dir=folder, delete=False) as out:  # atomic: whole or absent
        out.write("the env's kernels are in this cache folder for this CPU (edubiped.envs.warmup)\n")
    os.replace(out.name, stamp)


if __name__ == "__main__":
    main(sys.argv[1])
