"""`edubiped bench physics`: µs per biped step against MuJoCo's mj_step, steps/s for 1, 8 and 64
copies, ABA, compile times, a first step on an empty cache (docs/performance.md)."""
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import physics
from edubiped import biped
from edubiped.bench.tables import format_table


_COMPILE_SNIPPET = (
    "import time; t = time.perf_counter(); import numpy as np, edubiped.envs as e; "
    "v = e.BipedVecEnv({agents}); v.reset(seed=0); v.step(np.zeros(({agents}, 14))); "
    "print(time.perf_counter() - t)"
)


def _compile_seconds(cache_dir, agents):
    """Wall time from import to the first env step in a fresh process, with this numba cache."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", _COMPILE_SNIPPET.format(agents=agents)], env=env,
                         capture_output=True, text=True, timeout=600, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def jit_times(agents=1):
    """(cold, warm) seconds to a first env step: compiling into an empty on-disk cache, then
    loading from it. One agent (``play``) compiles the serial stepper; several (training) also
    compile the parallel one."""
    with tempfile.TemporaryDirectory() as cache_dir:
        cold = _compile_seconds(cache_dir, agents)
        warm = _compile_seconds(cache_dir, agents)
    return cold, warm


_FIRST_STEP_SNIPPET = (
    "import time; t = time.perf_counter(); import numpy as np, gymnasium, edubiped, physics.compile as c; "
    "env = gymnasium.make('EduBiped-Walk-v0'); env.reset(seed=0); a = np.zeros(env.action_space.shape); "
    "env.step(a); first = time.perf_counter() - t\n"
    "while c.running_as_python(): env.step(a)\n"
    "print(first, time.perf_counter() - t)"
)


def first_step_times():
    """(first step, machine code) seconds from the start of a fresh process with an empty numba cache
    to ``gymnasium.make("EduBiped-Walk-v0")``'s first step, and to its switch to the machine code a
    background process compiled meanwhile (edubiped/envs/warmup.py)."""
    with tempfile.TemporaryDirectory() as cache_dir:
        env = {key: value for key, value in os.environ.items() if key != "EDUBIPED_COMPILE"}
        out = subprocess.run([sys.executable, "-c", _FIRST_STEP_SNIPPET], env=dict(env, NUMBA_CACHE_DIR=cache_dir),
                             capture_output=True, text=True, timeout=900, check=True)
    first, compiled = out.stdout.strip().splitlines()[-1].split()
    return float(first), float(compiled)


def _random_targets(model, rng, n):
    low, high = biped.action_ranges(model)
    middle = 0.5 * (low + high)
    return middle + rng.uniform(-0.3, 0.3, size=(n, model.nu)) * (high - low) * 0.5


def time_physics(model, n_copies, seconds=1.0, substeps=6, repeats=3):
    """Aggregate physics steps per second for n_copies standing bipeds under random drive targets
    (a new target every ``substeps`` steps, as the env does), contact active. Only the
    ``physics.step`` calls are timed; drawing targets and resetting fallen copies is not."""
    rng = np.random.default_rng(0)
    stance = _stance(model)
    best = 0.0
    for _ in range(repeats):
        scene = physics.make_scene(model, n_copies)
        scene.q[:] = stance
        physics.step(model, scene, None, substeps)
        calls = 0
        stepping = 0.0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            scene.drive_target[:] = _random_targets(model, rng, n_copies)
            before = time.perf_counter()
            physics.step(model, scene, None, substeps)
            stepping += time.perf_counter() - before
            calls += 1
            fallen = (scene.q[:, 2] < 0.6) | (scene.status != physics.OK)
            for k in np.nonzero(fallen)[0]:
                physics.reset_copy(scene, k, stance)
        best = max(best, calls * substeps * n_copies / stepping)
    return best


def _stance(model):
    return biped.ready_stance(model)


def time_mujoco(model, seconds=1.0, substeps=6, repeats=3):
    """MuJoCo's ``mj_step`` on the same biped exported as MJCF (``edubiped.biped.mjcf``), same dt and
    protocol as ``time_physics`` with one copy: ``mj_step(nstep=substeps)`` calls with new random
    position targets between them, a fallen biped put back in its stance. One thread. None when
    mujoco is not installed (it is not a dependency of edubiped)."""
    try:
        import mujoco
    except ImportError:
        return None
    from edubiped.biped.mjcf import to_mjcf

    mj_model = mujoco.MjModel.from_xml_string(to_mjcf(model))
    data = mujoco.MjData(mj_model)
    stance = _stance(model)
    rng = np.random.default_rng(0)
    best = 0.0
    for _ in range(repeats):
        mujoco.mj_resetData(mj_model, data)
        data.qpos[:] = stance
        mujoco.mj_step(mj_model, data, nstep=substeps)
        calls = 0
        stepping = 0.0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            data.ctrl[:] = _random_targets(model, rng, 1)[0]
            before = time.perf_counter()
            mujoco.mj_step(mj_model, data, nstep=substeps)
            stepping += time.perf_counter() - before
            calls += 1
            if data.qpos[2] < 0.6:
                mujoco.mj_resetData(mj_model, data)
                data.qpos[:] = stance
        best = max(best, calls * substeps / stepping)
    return 1e6 / best


def time_aba(model, calls=20000, repeats=5):
    """Microseconds per ABA call on the biped, with the joint transforms and velocities it needs
    (a jitted loop, so no Python overhead is counted; the same work as Pinocchio's ``aba``)."""
    from numba import njit

    from physics.dynamics import aba_kernel, forward_kinematics_kernel, make_data

    @njit
    def loop(tree, q, qd, tau, n):
        data = make_data(tree)
        qdd = np.zeros(tree.nv)
        for _ in range(n):
            forward_kinematics_kernel(tree, data, q, qd)
            aba_kernel(tree, data, tau, qdd)
        return qdd

    rng = np.random.default_rng(0)
    q = _stance(model)
    qd = rng.normal(size=model.nv)
    tau = rng.normal(size=model.nv)
    loop(model.tree, q, qd, tau, 10)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        loop(model.tree, q, qd, tau, calls)
        best = min(best, (time.perf_counter() - start) / calls * 1e6)
    return best


def bench_physics(copies=(1, 8, 64), with_jit=True):
    """The ``edubiped bench physics`` figures as a dict (see docs/performance.md)."""
    import numba

    model = biped.build()
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    single = time_physics(model, 1)
    aba_us = time_aba(model)
    mujoco_us = time_mujoco(model)
    numba.set_num_threads(threads)
    result = {
        "us_per_step": 1e6 / single,
        "dt": model.dt_default,
        "realtime_factor": single * model.dt_default,
        "aba_us": aba_us,
        "mujoco_us_per_step": mujoco_us,
        "steps_per_second": {str(n): time_physics(model, n) for n in copies},
        "threads": threads,
    }
    if with_jit:
        result["jit_cold_s"], result["jit_warm_s"] = jit_times(agents=1)
        result["jit_cold_parallel_s"], result["jit_warm_parallel_s"] = jit_times(agents=8)
        result["first_step_cold_s"], result["first_step_compiled_s"] = first_step_times()
    return result


def physics_table(result):
    rows = [("us_per_step (1 biped, 1 thread)", f"{result['us_per_step']:.1f} µs"),
            ("dt", f"{result['dt'] * 1000:.1f} ms"),
            ("realtime_factor (1 thread)", f"{result['realtime_factor']:.0f}x"),
            ("aba (biped, nv = 20)", f"{result['aba_us']:.2f} µs")]
    if result.get("mujoco_us_per_step") is not None:
        rows.append(("MuJoCo mj_step, same MJCF, dt and protocol", f"{result['mujoco_us_per_step']:.1f} µs"))
    for n, rate in result["steps_per_second"].items():
        rows.append((f"steps_per_second, {n} copies ({result['threads']} threads)", f"{rate:,.0f}"))
    if "jit_cold_s" in result:
        rows.append(("jit_cold_s (1 agent, empty cache)", f"{result['jit_cold_s']:.1f} s"))
        rows.append(("jit_warm_s (1 agent, on-disk cache)", f"{result['jit_warm_s']:.1f} s"))
        rows.append(("jit_cold_parallel_s (8 agents, empty cache)", f"{result['jit_cold_parallel_s']:.1f} s"))
        rows.append(("jit_warm_parallel_s (8 agents, on-disk cache)", f"{result['jit_warm_parallel_s']:.1f} s"))
    if "first_step_cold_s" in result:
        rows.append(("first_step_cold_s (gymnasium.make, empty cache: as Python)", f"{result['first_step_cold_s']:.1f} s"))
        rows.append(("first_step_compiled_s (its switch to the background's machine code)",
                     f"{result['first_step_compiled_s']:.1f} s"))
    return format_table(rows)
