"""What every grader uses: load a student's file, call its functions safely, compare with a tolerance.

A check that fails raises ``GradeFailure`` with a message a student can act on: the function, the
input that failed, expected against got and the tolerance (the plugin adds the section to reread).

* ``load_student(path, exercise)``: the student's module, imported from its file under a name of its
  own (so a fresh grading run never sees a stale copy), the student's folder on ``sys.path`` so that
  one exercise may import another (``from ex2_1_forward_kinematics import forward_kinematics``).
* ``StudentFunctions``: ``student.aba(...)`` calls the student's ``aba`` on *copies* of the input
  arrays (a function that writes into its arguments cannot spoil the next check) while watching, with
  ``sys.setprofile``, for calls into the exercise's forbidden functions (exercises.py).
* ``close(got, expected, ...)``: shape, finiteness, then values within atol + rtol |expected|.
"""
import importlib
import importlib.util
import sys
import traceback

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


def load_student(folder, exercise):
    """Import ``folder/<stem>.py``; raise GradeFailure naming the file and the error if it cannot be."""
    path = folder / f"{exercise.stem}.py"
    if not path.is_file():
        raise GradeFailure(f"no file {path.name} in {folder}: copy docs/examples/{path.name} there and fill it in")
    name = f"student_{exercise.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(folder))
    try:
        spec.loader.exec_module(module)
    except GradeFailure:
        raise
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # a SystemExit from a student's file included
        if type(exc).__name__ == "Failed":  # pytest-timeout's "Timeout >Ns" while importing
            raise
        raise GradeFailure(f"could not import {path.name}: {short_exception(exc, path)}") from None
    finally:
        sys.path.remove(str(folder))
    module.__grading_path__ = path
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


def forbidden_codes(dotted_names):
    """{code object: dotted name} of the Python functions (or numba dispatchers' Python functions)."""
    codes = {}
    for dotted in dotted_names:
        target = _resolve(dotted)
        target = getattr(target, "py_func", target)
        code = getattr(target, "__code__", None)
        if code is not None:
            codes[code] = dotted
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


class StudentFunctions:
    """The student's functions, called on copies of their inputs and watched for forbidden calls."""

    def __init__(self, module, exercise):
        self.module = module
        self.exercise = exercise
        self.path = module.__grading_path__
        self._forbidden = forbidden_codes(exercise.forbidden)

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        target = getattr(self.module, name, None)
        if target is None or not callable(target):
            raise GradeFailure(f"{self.path.name} has no function {name!r}: keep the name the exercise gives")
        return lambda *args, **kwargs: self.call(name, target, *args, **kwargs)

    def call(self, name, target, *args, **kwargs):
        args, kwargs = _copied(args), _copied(kwargs)
        seen = []
        forbidden = self._forbidden

        def watch(frame, event, arg):
            if event == "call" and frame.f_code in forbidden and not seen:
                seen.append(forbidden[frame.f_code])

        previous = sys.getprofile()
        sys.setprofile(watch)
        try:
            result = target(*args, **kwargs)
        finally:
            sys.setprofile(previous)
        if seen:
            raise ForbiddenCall(f"{name} calls {seen[0]}, the package's own answer to this exercise: write it "
                                "yourself (docs/examples/README.md, 'Using the package's own functions')")
        return result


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
