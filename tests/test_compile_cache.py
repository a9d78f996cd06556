"""numba's on-disk cache is keyed by the sources: an edited file gets a new cache folder, so a kernel
that inlines a function of another file (a reward term into the env's step) is recompiled, not run
stale (numba alone checks only each cached function's own file). A first single-agent env on a cold
cache runs as Python while a background process compiles (edubiped/envs/warmup.py)."""
import inspect
import os
import subprocess
import sys

import numba
import numpy as np

import edubiped
from edubiped.envs.single import BipedEnv
from physics.compile import key_numba_cache


def test_an_edited_source_gets_a_new_cache_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    before = numba.config.CACHE_DIR
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "terms.py").write_text("def velocity(s, k):\n    return 1.0\n")
    try:
        first = key_numba_cache("pkg", [package])
        assert key_numba_cache("pkg", [package]) == first  # unchanged sources: the same folder
        (package / "terms.py").write_text("def velocity(s, k):\n    return 2.0\n")
        second = key_numba_cache("pkg", [package])
        assert second != first and numba.config.CACHE_DIR == second
        assert first.startswith(str(tmp_path / "cache"))
    finally:
        numba.config.CACHE_DIR = before


def test_the_package_uses_a_keyed_cache():
    """(Fails where neither $NUMBA_CACHE_DIR nor ~/.cache can be written: numba then caches beside
    the sources, unkeyed.)"""
    assert edubiped.NUMBA_CACHE_DIR is not None and "edubiped-" in edubiped.NUMBA_CACHE_DIR


# -- a first run as Python while the kernels compile elsewhere (edubiped/envs/warmup.py) ------------

_STEPS_AS_PYTHON = """
import sys, numpy as np
import physics.compile, physics.simulate
physics.compile.run_as_python_until(lambda: False)  # never switch: every kernel runs as Python
from edubiped.envs.single import BipedEnv
env = BipedEnv("walk")
np.save(sys.argv[1], steps(env))
assert not physics.simulate.step_kernel.overloads, "a kernel was compiled"
"""


def _steps(env, decisions=10):
    """Observations and rewards of ``decisions`` random decisions from a seeded reset."""
    rng = np.random.default_rng(7)
    obs, _ = env.reset(seed=3)
    out = [obs]
    for _ in range(decisions):
        obs, reward, *_ = env.step(rng.uniform(-1.0, 1.0, env.action_space.shape))
        out.append(np.append(obs, reward))
    return np.concatenate(out)


def _python(code, cache, *args, unset=()):
    """Run ``code`` (with ``_steps`` as ``steps``) in a fresh process on the numba cache ``cache``."""
    source = "import os\n" + inspect.getsource(_steps).replace("def _steps", "def steps") + code
    environment = {key: value for key, value in os.environ.items() if key not in unset}
    return subprocess.run([sys.executable, "-c", source, *map(str, args)], capture_output=True, text=True,
                          timeout=900, env=dict(environment, NUMBA_CACHE_DIR=str(cache)))


def test_the_env_run_as_python_computes_what_its_machine_code_does(tmp_path):
    done = _python(_STEPS_AS_PYTHON, tmp_path / "empty-cache", tmp_path / "python.npy")
    assert done.returncode == 0, done.stderr[-2000:]
    as_python, compiled = np.load(tmp_path / "python.npy"), _steps(BipedEnv("walk"))
    # the same arithmetic (bit for bit on the development machine, 150 decisions); a bound and a short
    # trajectory, so that another CPU's last bits (a library's exp, a fused multiply-add), grown through
    # a contact, cannot fail it
    np.testing.assert_allclose(as_python, compiled, rtol=1e-6, atol=1e-6)


_FIRST_RUN = """
import sys, time, numpy as np
import gymnasium, edubiped, physics.compile, physics.simulate
from edubiped.envs import warmup
env = gymnasium.make("EduBiped-Walk-v0")
env.reset(seed=0)
env.step(np.zeros(env.action_space.shape))
assert physics.compile.running_as_python(), "the first step did not run as Python"
assert not physics.simulate.step_kernel.overloads
deadline = time.monotonic() + 800
while physics.compile.running_as_python():
    assert time.monotonic() < deadline, "the background compile did not finish"
    env.step(np.zeros(env.action_space.shape))
assert os.path.exists(warmup.stamp_path("env")), "switched without the single agent's kernels"
env.step(np.zeros(env.action_space.shape))
assert physics.simulate.step_kernel.overloads, "no machine code after the switch"
warmup._started.kill()  # it goes on to a training's kernels: not needed here
print("ok")
"""


def test_a_first_env_steps_at_once_as_python_and_switches_when_the_background_compile_is_done(tmp_path):
    """The first step before anything is compiled (numba takes tens of seconds for the env's kernels,
    a first step as Python well under one), then the machine code once the background is done."""
    done = _python(_FIRST_RUN, tmp_path / "cache", unset=("EDUBIPED_COMPILE",))
    assert done.returncode == 0 and "ok" in done.stdout, done.stderr[-2000:]
    assert "compiling the simulator in the background" in done.stderr
