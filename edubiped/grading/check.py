"""What the graders and the sandbox share: failures, comparisons with a tolerance, and the watch.

A check that fails raises ``GradeFailure`` with a message a student can act on: the function, the
input that failed, expected against got and the tolerance (the plugin adds the section to reread).

The grader (the pytest process) uses ``close``, ``check``, ``as_array``, ``describe`` and ``same``
on what the student's functions returned, as data (remote.py, wire.py); it never imports the
student's code. The sandbox (sandbox.py, a process of its own) uses the rest:

* ``load_student(folder, exercise)``: the student's module, imported from its file under a name of
  its own. The student's folder is on ``sys.path`` while their code runs (the import and every call),
  so that one exercise may import another, at the top or inside a function
  (``from ex2_1_forward_kinematics import forward_kinematics``).
* the watch: while a student's function runs, ``sys.setprofile`` in the calling thread and
  ``threading.setprofile`` in every thread started during the call look for calls into the
  exercise's forbidden functions (exercises.py), a function recognised by what its code does
  (``code_key``: bytecode, names, constants), not by its name or identity, so that a renamed copy
  (``types.FunctionType(aba.__code__.replace(...))``) is caught (``forbidden_codes`` says when);
  when counting, it also counts the calls made (2.4: ABA's work grows linearly with the bodies).
* ``Printed``: what the student's code printed in a test, counted, its tail kept (the feedback of a
  failed test shows the last lines).
"""
import contextlib
import importlib
import importlib.util
import inspect
import io
import sys
import threading
import traceback
import types

import numpy as np


class GradeFailure(AssertionError):
    """A check failed; its message is the feedback, shown as it is."""


class ForbiddenCall(GradeFailure):
    pass


class OutOfTime(BaseException):
    """Raised in the student's code when its time is up (the sandbox's timer): a BaseException, so
    that ``except Exception`` in their code does not swallow it."""


def short_exception(exc, path):
    """'SyntaxError at line 12: invalid syntax', 'NameError at line 30 of ex2_4_aba.py: ...'."""
    if isinstance(exc, SyntaxError):
        return f"{type(exc).__name__} at line {exc.lineno}: {exc.msg}"
    line = ""
    for frame in reversed(traceback.extract_tb(exc.__traceback__)):
        if frame.filename == str(path):
            line = f" at line {frame.lineno}"
            break
    return f"{type(exc).__name__}{line}: {exc}"


@contextlib.contextmanager
def on_path(folder):
    """The student's folder first on ``sys.path`` while their code runs (their import, each call of
    their functions), so that one exercise may import another, also inside a function."""
    folder = str(folder)
    sys.path.insert(0, folder)
    try:
        yield
    finally:
        try:
            sys.path.remove(folder)
        except ValueError:  # the student's code took it off itself
            pass


class Printed(io.StringIO):
    """Where the student's code prints during one test (sys.stdout and sys.stderr): it counts the
    lines and characters and keeps only the last ``keep`` characters, so that printing 200,000 lines
    costs little time and memory and the feedback can show the tail. Writing is io.StringIO's (C:
    no Python call per write, so the watch costs nothing there); the watch calls ``fold`` when the
    buffer grows past ``4 keep``, which counts it and keeps its end."""

    encoding = "utf-8"  # io.StringIO's is None: code that reads sys.stdout.encoding gets a str

    def __init__(self, keep=20_000):
        super().__init__()
        self.keep = keep
        self.limit = 4 * keep
        self._lines = 0
        self._chars = 0
        self._tail = ""  # the last ``keep`` characters of what was folded

    def isatty(self):
        return False

    def close(self):  # the student's code may close sys.stdout: the grader still reads it
        pass

    def fold(self):
        text = self.getvalue()
        if text:
            self.seek(0)
            self.truncate(0)
            self._lines += text.count("\n")
            self._chars += len(text)
            self._tail = (self._tail + text)[-self.keep:]

    @property
    def chars(self):
        self.fold()
        return self._chars

    @property
    def line_count(self):
        """Lines printed, a last one without its newline included."""
        self.fold()
        return self._lines + (1 if self._tail and not self._tail.endswith("\n") else 0)

    def a_lot(self):
        """Enough that printing it takes a noticeable time."""
        return self.line_count >= 10_000 or self.chars >= 1_000_000

    def tail(self, lines=20, width=200):
        """The last ``lines`` lines printed, each cut at ``width`` characters."""
        self.fold()
        kept = self._tail.splitlines()
        if self._chars > len(self._tail) and len(kept) > lines:
            kept = kept[1:]  # the first kept line may be the end of a longer one
        return [line if len(line) <= width else line[:width] + " …" for line in kept[-lines:]]


_PRINTED = [None]  # the Printed of the test under way (the plugin sets it), or None: print as usual


def set_printed(printed):
    """Make ``printed`` (a Printed, or None) where the student's code prints from now on."""
    _PRINTED[0] = printed


@contextlib.contextmanager
def printing_captured():
    """sys.stdout and sys.stderr into the test's Printed while the student's code runs."""
    printed = _PRINTED[0]
    if printed is None:
        yield
        return
    out, err = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = printed
    try:
        yield
    finally:
        sys.stdout, sys.stderr = out, err


def load_student(folder, exercise):
    """Import ``folder/<stem>.py``; raise GradeFailure naming the file and the error if it cannot be."""
    path = folder / f"{exercise.stem}.py"
    if not path.is_file():
        raise GradeFailure(f"no file {path.name} in {folder}: copy docs/examples/{path.name} there and fill it in")
    name = f"student_{exercise.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    alive = set(threading.enumerate())
    try:
        with on_path(folder), printing_captured():
            spec.loader.exec_module(module)
    except (GradeFailure, OutOfTime, KeyboardInterrupt):
        raise
    except BaseException as exc:  # a SystemExit from a student's file included
        if type(exc).__name__ == "Failed":  # pytest-timeout's "Timeout >Ns" while importing
            raise
        raise GradeFailure(f"could not import {path.name}: {short_exception(exc, path)}") from None
    finally:  # threads the import started run unwatched: the sandbox refuses to call the file then
        IMPORT_THREADS.update(t for t in threading.enumerate() if t not in alive)
    module.__grading_path__ = path
    module.__grading_folder__ = folder
    return module


def _resolve(dotted):
    """The object a dotted name such as 'physics.reference.aba' or 'curriculum.lessons.Curriculum.scale' names."""
    parts = dotted.split(".")
    for split in range(len(parts), 0, -1):
        try:
            target = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for attribute in parts[split:]:
            target = getattr(target, attribute)
        return target
    raise ImportError(dotted)


def _const_key(value):
    if isinstance(value, types.CodeType):
        return code_key(value)
    if isinstance(value, (tuple, frozenset)):
        return (type(value).__name__, tuple(_const_key(v) for v in value))
    return (type(value).__name__, repr(value))


def code_key(code):
    """What a function's code does, whatever it is called: its bytecode, the names it reads and its
    constants (nested functions' codes by their keys), without its name, file, line numbers or
    docstring (the first constant of a function's code, in CPython ≤ 3.13). A copy made with
    ``types.FunctionType(f.__code__.replace(co_name=...))``, or compiled again from the same source,
    has the key of the original."""
    return (code.co_code, code.co_names, tuple(_const_key(c) for c in code.co_consts[1:]))


_KEY_NUMBERS = {}  # code key -> a small number, so that a lookup per call hashes an int, not a tuple
_KEYS = {}  # id(code) -> (code, the number of its key): each code object's key computed once


def _key_number(code):
    entry = _KEYS.get(id(code))
    if entry is None or entry[0] is not code:
        entry = _KEYS[id(code)] = (code, _KEY_NUMBERS.setdefault(code_key(code), len(_KEY_NUMBERS)))
    return entry[1]


LARGE_CODE = 300  # bytes of bytecode (CPython 3.11's, caches included) from which a copy is not a coincidence


def forbidden_codes(dotted_names):
    """{number of a code key: (dotted name, the function's module globals, large)} of the Python
    functions (or numba dispatchers' Python functions) the names give. A call runs one of them when
    its code has the same key and either it runs in the package's module (a renamed or rebuilt copy
    of the function: ``types.FunctionType(f.__code__.replace(...), f.__globals__)``) or the function
    is large (``LARGE_CODE``: a copy of its source compiled in the student's file). A small function
    (``crf(v) = -crm(v).T``) compiled in the student's file is the student's own: an honest answer
    can be the same code."""
    codes = {}
    for dotted in dotted_names:
        target = _resolve(dotted)
        target = getattr(target, "py_func", target)
        code = getattr(target, "__code__", None)
        if code is not None:
            codes[_key_number(code)] = (dotted, target.__globals__, len(code.co_code) >= LARGE_CODE)
    return codes


def same(before, after):
    """Whether a value is as it was: arrays, tensors and containers element by element."""
    if isinstance(before, np.ndarray):
        return (isinstance(after, np.ndarray) and before.shape == after.shape and before.dtype == after.dtype
                and np.array_equal(before, after, equal_nan=True))
    if is_tensor(before):
        import torch

        return (is_tensor(after) and before.shape == after.shape and before.dtype == after.dtype
                and bool(torch.equal(before, after.detach())))
    if isinstance(before, (list, tuple)):
        return type(before) is type(after) and len(before) == len(after) and all(map(same, before, after))
    if isinstance(before, dict):
        return before.keys() == after.keys() and all(same(before[k], after[k]) for k in before)
    try:
        return bool(before == after) or (before != before and after != after)  # nan
    except Exception:  # an object that does not compare: not ours to judge
        return True


class Watch:
    """One call of a student's function being watched: the forbidden code keys, what was seen, and
    (when counting) how many Python and C calls it made, by function name; ``spy(frame)``, if given,
    sees the frame of every Python function called while counting."""

    def __init__(self, forbidden, counting, spy=None):
        self.forbidden = forbidden
        self.seen = []
        self.counting = counting
        self.spy = spy
        self.calls = 0
        self.by_name = {}


WATCH = [None]  # the watch in force, read by every watched thread; None between the student's calls
IMPORT_THREADS = set()  # threads a student's file started while it was imported (unwatched)


def watch_calls(frame, event, arg):
    """The profile function (``sys.setprofile``, ``threading.setprofile``) of the watch in ``WATCH``."""
    watch = WATCH[0]
    if watch is None:
        return
    if event == "call":
        hit = watch.forbidden.get(_key_number(frame.f_code))
        if hit is not None and (hit[2] or frame.f_globals is hit[1]) and not watch.seen:
            watch.seen.append(hit[0])
        if watch.counting:
            watch.calls += 1
            name = frame.f_code.co_name
            watch.by_name[name] = watch.by_name.get(name, 0) + 1
            if watch.spy is not None:
                watch.spy(frame)
    elif event == "c_call":
        printed = _PRINTED[0]
        if printed is not None and printed.tell() > printed.limit:  # print, write: C calls
            printed.fold()
        if watch.counting:
            watch.calls += 1


def _dispatcher_called(dispatcher):
    """A compiled function of the package called from Python (``watch_dispatchers``): the watch in
    force sees it as it sees a Python call of the function it compiles (forbidden, counted by the
    function's name)."""
    watch = WATCH[0]
    if watch is None:
        return
    function = dispatcher.py_func
    hit = watch.forbidden.get(_key_number(function.__code__))
    if hit is not None and function.__globals__ is hit[1] and not watch.seen:
        watch.seen.append(hit[0])
    if watch.counting:
        watch.calls += 1
        watch.by_name[function.__name__] = watch.by_name.get(function.__name__, 0) + 1


def watch_dispatchers(module_names):
    """Make the numba-compiled functions of these modules visible to the watch: a call of a compiled
    function runs machine code that the profiler (``watch_calls``) never sees, so a student could call
    ``physics.dynamics.rnea_kernel`` where ``physics.dynamics.rnea`` is forbidden or counted. Each
    dispatcher gets a subclass whose ``__call__`` tells the watch, then runs the compiled code (calls
    from compiled code to compiled code stay machine code: only the outermost call is seen, as a
    Python function's). For the sandbox's process only; returns how many were watched."""
    from numba.core.dispatcher import Dispatcher

    watched = 0
    for name in module_names:
        module = importlib.import_module(name)
        for value in vars(module).values():
            if isinstance(value, Dispatcher) and not getattr(type(value), "_watched", False):
                base = type(value)
                value.__class__ = type(base.__name__, (base,), {"_watched": True, "__call__": _watched_call})
                watched += 1
    return watched


def _watched_call(self, *args, **kwargs):
    _dispatcher_called(self)
    return super(type(self), self).__call__(*args, **kwargs)


class Calls:
    """What a counted call made: ``total`` Python and C function calls, ``by_name`` {function name:
    calls}, and what the probe asked for saw (``probe``, data)."""

    def __init__(self, total, by_name, probe=None):
        self.total = int(total)
        self.by_name = {str(name): int(count) for name, count in dict(by_name).items()}
        self.probe = probe


def parameter_names(target, count):
    try:
        names = list(inspect.signature(target).parameters)
    except (TypeError, ValueError):
        names = []
    return [names[n] if n < len(names) else f"number {n + 1}" for n in range(count)]


def is_tensor(value):
    return type(value).__module__.startswith("torch") and hasattr(value, "detach")


def describe(value):
    """A short description of a student's return value for a message."""
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    if type(value).__name__ in ("Opaque", "RemoteObject"):  # what the sandbox could not send as data
        return repr(value)[:200]
    return f"{type(value).__name__} {value!r}"[:200]


def as_array(got, what, shape=None):
    """got as a float array of ``shape``, or GradeFailure saying what was returned instead."""
    if is_tensor(got):
        got = got.detach().cpu().numpy()
    try:
        array = np.asarray(got, dtype=float)
    except (TypeError, ValueError):
        raise GradeFailure(f"{what}: expected numbers, got {describe(got)}") from None
    if shape is not None and array.shape != tuple(shape):
        raise GradeFailure(f"{what}: expected shape {tuple(shape)}, got shape {array.shape}")
    return array


def fmt(array):
    return np.array2string(np.asarray(array), precision=6, suppress_small=True, max_line_width=100, threshold=40)


def close(got, expected, what, atol=1e-8, rtol=1e-6):
    """Raise GradeFailure unless got has expected's shape, is finite and within atol + rtol |expected|."""
    expected = np.asarray(expected, dtype=float)
    got = as_array(got, what, expected.shape)
    if not np.all(np.isfinite(got)):
        bad = np.argwhere(~np.isfinite(got))
        where = f" at index {tuple(int(i) for i in bad[0])}" if got.ndim else ""
        raise GradeFailure(f"{what}: got a non-finite value{where} (NaN or inf); expected\n{fmt(expected)}")
    error = np.abs(got - expected)
    allowed = atol + rtol * np.abs(expected)
    if np.all(error <= allowed):
        return
    worst = np.unravel_index(np.argmax(error - allowed), error.shape) if error.ndim else ()
    index = f" (largest difference at index {tuple(int(i) for i in worst)}: expected {expected[worst]:.6g}, " \
            f"got {got[worst]:.6g})" if error.ndim else ""
    raise GradeFailure(f"{what}: differs beyond the tolerance {atol:g} + {rtol:g}·|expected|{index}\n"
                       f"expected\n{fmt(expected)}\ngot\n{fmt(got)}")


def check(condition, message):
    """Raise GradeFailure(message) unless condition."""
    if not condition:
        raise GradeFailure(message)
