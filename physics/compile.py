"""How the hot kernels are compiled.

Numba counts references to every array a jitted function receives, member by member for a
namedtuple: a call that takes a ``tree`` and a ``data`` (some 60 arrays) pays about a
microsecond in reference counting alone (numba issue #2350: counting in branching code is not
optimised away), more than RNEA itself. The kernels below allocate nothing and keep no array
after they return (their scratch space is ``Data.work3`` / ``Data.work6``), so counting is
pointless for them, and ``no_refcount_jit`` switches it off with numba's ``_nrt=False`` option
(a private flag, stable since 2017). Functions that allocate (``make_data``, ``step_parallel_kernel``) use
plain ``njit``; they may call these kernels, never the reverse.
"""
import hashlib
import os
import time
from pathlib import Path

import numba
from numba import njit
from numba.core.dispatcher import Dispatcher


def key_numba_cache(name, folders):
    """Keep numba's on-disk cache in a folder named after a hash of every ``.py`` file in ``folders``,
    so that editing any of them recompiles what depends on it.

    Numba's own cache checks only the file of each cached function: a kernel that inlines or calls
    a function of another file (a reward term, ``spatial.velocity_at_point``, a student's exercise)
    would run stale machine code after that file changed. Call before the functions are decorated:
    each takes its cache folder when decorated. The folder is ``$NUMBA_CACHE_DIR/<name>-<hash>`` or,
    without that variable, ``~/.cache/edubiped-numba/<name>-<hash>`` (``$XDG_CACHE_HOME`` if set);
    where neither can be written, numba keeps its default (``__pycache__`` beside the sources).
    """
    digest = hashlib.sha1()
    for folder in folders:
        for path in sorted(Path(folder).rglob("*.py")):
            digest.update(str(path.relative_to(Path(folder).parent)).encode())
            digest.update(path.read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "edubiped-numba")
    target = os.path.join(base, f"{name}-{digest.hexdigest()[:16]}")
    try:
        os.makedirs(target, exist_ok=True)
    except OSError:
        return None
    if not os.access(target, os.W_OK):
        return None
    numba.config.CACHE_DIR = target
    return target


#: physics' kernels depend on physics' files only.
CACHE_DIR = key_numba_cache("physics", [Path(__file__).resolve().parent])

no_refcount_jit = njit(cache=True, _nrt=False)

#: The same for small helpers with namedtuple arguments, inlined into their callers: compiling
#: a function that takes the tree, the data and the scene costs about a second for their
#: argument types alone, more than most helpers' own code.
no_refcount_inline_jit = njit(cache=True, _nrt=False, inline="always")


def entry_point(kernel, args):
    """The machine code numba runs for ``kernel(*args)``, compiling it (or loading it from the
    on-disk cache) if needed, to be called again without numba's type dispatch.

    Before every call numba works out the types of the arguments; for a model's tree and a scene
    (tuples of some 60 arrays) that takes longer than a physics sub-step. Reuse the function only
    with arguments of exactly these types (the same arrays, or arrays of the same dtype, number of
    dimensions, layout and writability): it does not check them. Returns ``kernel`` itself under
    NUMBA_DISABLE_JIT=1, or if numba's dispatch table does not list these types; while kernels run
    as Python (``run_as_python_until``), a function that calls the Python until the switch and then
    finds the machine code.
    """
    overloads = getattr(kernel, "overloads", None)
    if overloads is None:
        return kernel
    if running_as_python():  # the machine code is still being compiled elsewhere
        return _EntryPointLater(kernel)
    types = tuple(kernel.typeof_pyval(value) for value in args)
    kernel.compile(types)
    return overloads[types].entry_point if types in overloads else kernel


# ---- Running as Python while the machine code is compiled elsewhere ----------------------------
#
# Compiling the kernels of a program the first time takes numba about a minute; the same kernels
# run as the Python they are written in from the first call, bit for bit the same arithmetic (numba
# compiles what the Python does, without fast-math), some 200 times slower (docs/performance.md). So a first run
# can start at once as Python while another process fills the on-disk cache, and switch to the
# machine code when the cache is full. Numba's dispatcher, called from Python with argument types it
# has not compiled, asks its ``_compile_for_args`` for a function to call; while a switch is pending
# that answer is the Python function itself, so every kernel, and every kernel it calls, runs as
# Python and nothing is compiled in this process. Afterwards the same call loads the machine code
# from the cache.

_as_python_until = None   # the ready() of run_as_python_until while it has not returned True
_next_check, _check_every = 0.0, 0.5  # when to ask it next, and how often (s)
_compile_for_args = getattr(Dispatcher, "_compile_for_args", None)  # a private method (numba 0.68)
#: Whether this numba lets kernels run as Python on demand (``run_as_python_until``).
CAN_RUN_AS_PYTHON = _compile_for_args is not None and not numba.config.DISABLE_JIT


def run_as_python_until(ready, check_every=0.5):
    """Run every numba kernel of this process as Python until ``ready()`` returns True, then as
    machine code (loaded from numba's on-disk cache if another process put it there, else compiled
    here as usual). ``ready`` is asked at most every ``check_every`` seconds, at a kernel's call.

    Meant for a first run, while another process compiles the same kernels into the cache
    (``edubiped.envs.warmup``); results are the same either way. Does nothing where
    ``CAN_RUN_AS_PYTHON`` is False: under ``NUMBA_DISABLE_JIT=1``, where every kernel is Python
    anyway, or with a numba whose dispatcher has no ``_compile_for_args``.

    >>> run_as_python_until(lambda: compiler.poll() is not None)   # doctest: +SKIP
    """
    global _as_python_until, _next_check, _check_every
    if not CAN_RUN_AS_PYTHON:
        return
    _as_python_until, _next_check, _check_every = ready, 0.0, check_every
    Dispatcher._compile_for_args = _python_while_pending


def running_as_python():
    """True while ``run_as_python_until``'s ``ready()`` has not yet returned True."""
    global _as_python_until, _next_check
    if _as_python_until is None:
        return False
    now = time.monotonic()
    if now >= _next_check:
        _next_check = now + _check_every
        if _as_python_until():
            _as_python_until = None
            Dispatcher._compile_for_args = _compile_for_args
            return False
    return True


def _python_while_pending(dispatcher, *args, **kws):
    if running_as_python():
        return dispatcher.py_func  # numba's dispatcher calls what this returns with the arguments
    return _compile_for_args(dispatcher, *args, **kws)


class _EntryPointLater:
    """What ``entry_point`` gives while kernels run as Python: ``kernel``'s Python function until the
    switch, then the machine code's entry point for the arguments of the first call after it."""

    def __init__(self, kernel):
        self.kernel, self.function = kernel, None

    def __call__(self, *args):
        if self.function is None:
            if running_as_python():
                return self.kernel.py_func(*args)
            self.function = entry_point(self.kernel, args)
        return self.function(*args)
