"""What every grader uses: load a student's file, call its functions safely, compare with a tolerance.

A check that fails raises ``GradeFailure`` with a message a student can act on: the function, the
input that failed, expected against got and the tolerance (the plugin adds the section to reread).

* ``load_student(path, exercise)``: the student's module, imported from its file under a name of its
  own (so a fresh grading run never sees a stale copy). The student's folder is on ``sys.path``
  while their code runs (the import and every call), so that one exercise may import another, at
  the top or inside a function (``from ex2_1_forward_kinematics import forward_kinematics``).
* ``StudentFunctions``: ``student.aba(...)`` calls the student's ``aba`` on *copies* of the input
  arrays (a function that writes into its arguments cannot spoil the next check) while watching for
  calls into the exercise's forbidden functions (exercises.py): ``sys.setprofile`` in the calling
  thread and ``threading.setprofile`` in every thread started during the call, a function
  recognised by what its code does (``code_key``: bytecode, names, constants), not by its name or
  identity, so that a renamed copy (``types.FunctionType(aba.__code__.replace(...))``) is caught
  (``forbidden_codes`` says when).
  ``student.counted(...)`` also counts the calls made (2.4: ABA's work grows linearly with the
  bodies); ``student.unchanged(...)`` passes the grader's own arguments and fails if one changed.
* ``Printed``: what the student's code printed in a test, counted, its tail kept (the plugin shows
  the last lines in the feedback of a failed test).
* ``close(got, expected, ...)``: shape, finiteness, then values within atol + rtol |expected|.
"""
import contextlib
import copy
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
    except GradeFailure:
        raise
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # a SystemExit from a student's file included
        if type(exc).__name__ == "Failed":  # pytest-timeout's "Timeout >Ns" while importing
            raise
        raise GradeFailure(f"could not import {path.name}: {short_exception(exc, path)}") from None
    finally:  # threads the import started run unwatched: StudentFunctions refuses to call the file then
        _IMPORT_THREADS.update(t for t in threading.enumerate() if t not in alive)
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


def _copied(value):
    """A copy of the arrays, tensors and containers in value, for a student's function to spoil.
    Other objects (a Model, a Curriculum) are passed as they are: a model's arrays are read-only, and
    a copy would be writeable, which numba compiles anew (seconds) when it is passed to a kernel. A
    tensor's clone keeps its autograd link, so a gradient still reaches the grader's tensor."""
    if isinstance(value, np.ndarray):
        return value.copy()
    if hasattr(value, "clone") and hasattr(value, "detach"):
        return value.clone()
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        return type(value)._make(_copied(v) for v in value)
    if isinstance(value, (list, tuple)):
        return type(value)(_copied(v) for v in value)
    if isinstance(value, dict):
        return {key: _copied(v) for key, v in value.items()}
    return value


def _snapshot(value):
    """A deep copy of value's arrays, tensors and containers, to tell afterwards whether it changed."""
    if isinstance(value, np.ndarray):
        return value.copy()
    if hasattr(value, "clone") and hasattr(value, "detach"):
        return value.detach().clone()
    if isinstance(value, (list, tuple)):
        return type(value)(_snapshot(v) for v in value) if not hasattr(value, "_fields") else \
            type(value)._make(_snapshot(v) for v in value)
    if isinstance(value, dict):
        return {key: _snapshot(v) for key, v in value.items()}
    return copy.copy(value)


def _same(before, after):
    if isinstance(before, np.ndarray):
        return (isinstance(after, np.ndarray) and before.shape == after.shape and before.dtype == after.dtype
                and np.array_equal(before, after, equal_nan=True))
    if hasattr(before, "clone") and hasattr(before, "detach"):
        import torch

        return (hasattr(after, "detach") and before.shape == after.shape and before.dtype == after.dtype
                and bool(torch.equal(before, after.detach())))
    if isinstance(before, (list, tuple)):
        return type(before) is type(after) and len(before) == len(after) and all(map(_same, before, after))
    if isinstance(before, dict):
        return before.keys() == after.keys() and all(_same(before[k], after[k]) for k in before)
    try:
        return bool(before == after) or (before != before and after != after)  # nan
    except Exception:  # an object that does not compare: not ours to judge
        return True


class _Watch:
    """One call of a student's function being watched: the forbidden code keys, what was seen, and
    (when counting) how many Python and C calls it made, by function name."""

    def __init__(self, forbidden, counting, spy=None):
        self.forbidden = forbidden
        self.seen = []
        self.counting = counting
        self.spy = spy
        self.calls = 0
        self.by_name = {}


_WATCH = [None]  # the watch in force, read by every watched thread; None between the student's calls
_IMPORT_THREADS = set()  # threads a student's file started while it was imported (unwatched)


def _watch(frame, event, arg):
    watch = _WATCH[0]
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


class Calls:
    """What a counted call made: ``total`` Python and C function calls, ``by_name`` {function name: calls}."""

    def __init__(self, watch):
        self.total = watch.calls
        self.by_name = dict(watch.by_name)


class StudentFunctions:
    """The student's functions, called on copies of their inputs and watched for forbidden calls."""

    def __init__(self, module, exercise):
        self.module = module
        self.exercise = exercise
        self.path = module.__grading_path__
        self.folder = getattr(module, "__grading_folder__", self.path.parent)
        self._forbidden = forbidden_codes(exercise.forbidden)

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        target = getattr(self.module, name, None)
        if target is None or not callable(target):
            raise GradeFailure(f"{self.path.name} has no function {name!r}: keep the name the exercise gives")
        return lambda *args, **kwargs: self.call(name, target, *args, **kwargs)

    def call(self, name, target, *args, **kwargs):
        """target(*args, **kwargs) on copies of the arguments, watched."""
        return self._run(name, target, _copied(args), _copied(kwargs), counting=False)[0]

    def counted(self, name, *args, spy=None, **kwargs):
        """(the student's ``name``(*args, **kwargs) on copies, Calls): with the calls it made counted;
        ``spy(frame)``, if given, sees the frame of every Python function called (its arguments in
        ``frame.f_locals``)."""
        target = getattr(self.module, name, None)
        if target is None or not callable(target):
            raise GradeFailure(f"{self.path.name} has no function {name!r}: keep the name the exercise gives")
        return self._run(name, target, _copied(args), _copied(kwargs), counting=True, spy=spy)

    def unchanged(self, name, *args):
        """The student's ``name``(*args) on the grader's own objects (not copies); GradeFailure if it
        changed one of them in place."""
        target = getattr(self.module, name, None)
        if target is None or not callable(target):
            raise GradeFailure(f"{self.path.name} has no function {name!r}: keep the name the exercise gives")
        before = [_snapshot(arg) for arg in args]
        result = self._run(name, target, args, {}, counting=False)[0]
        parameters = _parameter_names(target, len(args))
        for n, (arg, kept) in enumerate(zip(args, before)):
            if not _same(kept, arg):
                raise GradeFailure(f"{name} changed its argument {parameters[n]} in place (it was\n{_fmt(kept)}\n"
                                   f"and is now\n{_fmt(arg)}): the caller still needs it; compute on a copy "
                                   "(np.array(x, dtype=float), x.copy()) and return new arrays")
        return result

    def _run(self, name, target, args, kwargs, counting, spy=None):
        watch = _Watch(self._forbidden, counting, spy)
        unwatched = [t for t in threading.enumerate() if t in _IMPORT_THREADS and t.is_alive()]
        if unwatched and self._forbidden:
            raise GradeFailure(f"a thread your files started when they were imported ({unwatched[0].name}) is still "
                               f"running when the grader calls {name}: the grader cannot watch what it runs; start "
                               "threads inside your function and let them finish, or use none")
        previous, previous_threads = sys.getprofile(), threading.getprofile()
        _WATCH[0] = watch
        # a thread started during the call runs _watch from its start (threading.setprofile), for this
        # call and the later ones (a pool's workers live on): _watch reads the watch in force, if any
        threading.setprofile(_watch)
        sys.setprofile(_watch)
        try:
            with on_path(self.folder), printing_captured():
                result = target(*args, **kwargs)
        finally:
            tampered = sys.getprofile() is not _watch or threading.getprofile() is not _watch
            sys.setprofile(previous)
            threading.setprofile(previous_threads)
            _WATCH[0] = None
        if tampered:
            raise GradeFailure(f"{name} changed sys.setprofile or threading.setprofile, which the grader watches "
                               "your code with: leave them alone")
        if watch.seen:
            raise ForbiddenCall(f"{name} calls {watch.seen[0]}, the package's own answer to this exercise: write it "
                                "yourself (docs/examples/README.md, 'Using the package's own functions')")
        return result, Calls(watch)


def _parameter_names(target, count):
    try:
        names = list(inspect.signature(target).parameters)
    except (TypeError, ValueError):
        names = []
    return [names[n] if n < len(names) else f"number {n + 1}" for n in range(count)]


def describe(value):
    """A short description of a student's return value for a message."""
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    return f"{type(value).__name__} {value!r}"[:200]


def as_array(got, what, shape=None):
    """got as a float array of ``shape``, or GradeFailure saying what was returned instead."""
    if hasattr(got, "detach"):  # a torch tensor
        got = got.detach().cpu().numpy()
    try:
        array = np.asarray(got, dtype=float)
    except (TypeError, ValueError):
        raise GradeFailure(f"{what}: expected numbers, got {describe(got)}") from None
    if shape is not None and array.shape != tuple(shape):
        raise GradeFailure(f"{what}: expected shape {tuple(shape)}, got shape {array.shape}")
    return array


def _fmt(array):
    return np.array2string(np.asarray(array), precision=6, suppress_small=True, max_line_width=100, threshold=40)


def close(got, expected, what, atol=1e-8, rtol=1e-6):
    """Raise GradeFailure unless got has expected's shape, is finite and within atol + rtol |expected|."""
    expected = np.asarray(expected, dtype=float)
    got = as_array(got, what, expected.shape)
    if not np.all(np.isfinite(got)):
        bad = np.argwhere(~np.isfinite(got))
        where = f" at index {tuple(int(i) for i in bad[0])}" if got.ndim else ""
        raise GradeFailure(f"{what}: got a non-finite value{where} (NaN or inf); expected\n{_fmt(expected)}")
    error = np.abs(got - expected)
    allowed = atol + rtol * np.abs(expected)
    if np.all(error <= allowed):
        return
    worst = np.unravel_index(np.argmax(error - allowed), error.shape) if error.ndim else ()
    index = f" (largest difference at index {tuple(int(i) for i in worst)}: expected {expected[worst]:.6g}, " \
            f"got {got[worst]:.6g})" if error.ndim else ""
    raise GradeFailure(f"{what}: differs beyond the tolerance {atol:g} + {rtol:g}·|expected|{index}\n"
                       f"expected\n{_fmt(expected)}\ngot\n{_fmt(got)}")


def check(condition, message):
    """Raise GradeFailure(message) unless condition."""
    if not condition:
        raise GradeFailure(message)
