"""The grader's side of the sandbox: the student's functions, called in another process.

The graders' ``student`` fixture (plugin.py) is a ``Student``: ``student.aba(model, q, qd, tau)``
sends the arguments as data (wire.py) to the sandbox (sandbox.py), where the student's file was
imported, and returns what their ``aba`` returned, as data. The grader process never imports or
runs the student's code, so nothing the student writes can reach the code that compares, decides
and records the score (the plugin's recorder, the results file, the runner).

* ``student.name(*args)``: a call, watched there for forbidden calls, on the sandbox's own copies of
  the arguments (a function that writes into its inputs cannot spoil the grader's).
* ``student.counted(name, *args, probe=None)``: (value, ``check.Calls``), the calls it made counted
  there; ``probe`` names a probe of sandbox.PROBES that looks at each Python call (2.4).
* ``student.unchanged(name, *args)``: the value; GradeFailure if the function changed one of its
  arguments in place (the sandbox sends the arguments back after the call; they are compared here).
* ``student.differentiated(name, *args)``: (value, gradients): tensors with ``requires_grad`` are
  leaves there, and for a scalar tensor result the sandbox sends d value / d leaf for each
  (None where it does not reach), which the grader compares with autograd of the formula (5.2).
* An object the student's code returns that is not data (an instance of their class) stays in the
  sandbox: the grader gets a ``RemoteObject``, whose attributes are read and methods called there.

Each grading test has a ``TestContext``: its time limit counts the student's code only (the time
the sandbox's answers take), and what their code printed in the test comes back with each answer
(``Printout``). A test whose code runs out of time fails with "did not finish within N s"; code
that cannot be interrupted is killed after a grace period (``Stopped``), and so is a sandbox that
exits or crashes; the next request starts a new one.
"""
import os
import pathlib
import select
import shutil
import stat
import subprocess
import sys
import tempfile
import time

from edubiped.grading import wire
from edubiped.grading.check import GradeFailure, ForbiddenCall, fmt, same

STARTUP_SECONDS = 300.0  # the sandbox importing NumPy, torch and the package on a busy machine, at most
MAX_MESSAGE = 96 * 2**20  # bytes of one answer read; the sandbox refuses larger ones first
MAX_COPY_BYTES = 64 * 2**20  # of a student's folder copied for the sandbox
MAX_COPY_FILES = 2000
MAX_COPY_DEPTH = 4  # folders below the student's
#: The environment variables the sandbox inherits (no others: the grader's secrets stay here).
KEPT_ENVIRONMENT = ("PATH", "LANG", "LC_ALL", "LC_CTYPE", "PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "CONDA_PREFIX",
                    "NUMBA_DISABLE_JIT", "NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "SYSTEMROOT",
                    "HOME", "TMPDIR", "XDG_CACHE_HOME", "NUMBA_CACHE_DIR")


class SandboxError(RuntimeError):
    """The sandbox could not start (not the student's fault): one line and its log's tail."""


class Stopped(GradeFailure):
    """The sandbox had to be killed, or ended, during a test: that test fails, and the rest of its
    exercise is not run."""


class TimeLimit(GradeFailure):
    """The student's code used up the test's time limit."""


class Printout:
    """What the student's code printed in a test, as the sandbox reported it: the same questions as
    check.Printed (``chars``, ``line_count``, ``a_lot()``, ``tail()``), answered from data."""

    def __init__(self, data):
        data = data if isinstance(data, dict) else {}
        self.chars = _count(data.get("chars"))
        self.line_count = _count(data.get("lines"))
        self._a_lot = data.get("a_lot") is True
        tail = data.get("tail") if isinstance(data.get("tail"), list) else []
        self._tail = [str(line)[:210] for line in tail[-20:]]

    def a_lot(self):
        return self._a_lot

    def tail(self):
        return list(self._tail)


def _count(value):
    return value if type(value) is int and value >= 0 else 0


class TestContext:
    """One grading test: its serial number, its time limit and the student's time used so far, and
    the last ``Printout``."""

    def __init__(self, serial, timeout):
        self.serial = serial
        self.timeout = float(timeout)
        self.used = 0.0
        self.printout = None

    @property
    def left(self):
        return self.timeout - self.used


def timeout_message(context):
    printout = context.printout
    if printout is not None and printout.a_lot():
        return (f"did not finish within {context.timeout:g} s while printing {printout.line_count:,} lines: the time "
                "spent printing counts too; print less (or nothing) in the functions the grader calls")
    return f"did not finish within {context.timeout:g} s (an infinite loop, or a wait for input?)"


def _running_as_root():
    return hasattr(os, "geteuid") and os.geteuid() == 0


class Workspace:
    """The folder of one grading run's sandboxes: copies of the students' folders, readable by the
    unprivileged user the sandbox runs as, and each sandbox's own working folder."""

    def __init__(self, user="nobody"):
        self.root = pathlib.Path(tempfile.mkdtemp(prefix="edubiped-sandbox-"))
        os.chmod(self.root, 0o755)
        self.copies = {}
        self.user = user
        self._works = 0

    def copy(self, folder):
        """A copy of the student's folder: regular files only (a link could point at the grader's
        files), without caches or hidden files, readable by all and writable by none."""
        folder = pathlib.Path(folder).resolve()
        if folder in self.copies:
            return self.copies[folder]
        target = self.root / f"student-{len(self.copies) + 1}"
        target.mkdir(mode=0o755)
        files = size = 0
        for here, dirs, names in os.walk(folder, followlinks=False):  # top-down: the top-level files first
            relative = pathlib.Path(here).relative_to(folder)
            full = files > MAX_COPY_FILES or size > MAX_COPY_BYTES or len(relative.parts) >= MAX_COPY_DEPTH
            dirs[:] = [] if full else sorted(d for d in dirs if not d.startswith(".") and d != "__pycache__"
                                             and not os.path.islink(os.path.join(here, d)))
            (target / relative).mkdir(mode=0o755, exist_ok=True)
            for name in sorted(names):
                source = pathlib.Path(here) / name
                info = os.lstat(source)
                if name.startswith(".") or not stat.S_ISREG(info.st_mode) or info.st_size > MAX_COPY_BYTES:
                    continue
                if (files > MAX_COPY_FILES or size + info.st_size > MAX_COPY_BYTES) and relative.parts:
                    continue  # a huge folder (a home folder given by mistake): its top-level files still come
                files, size = files + 1, size + info.st_size
                shutil.copyfile(source, target / relative / name, follow_symlinks=False)
                os.chmod(target / relative / name, 0o644)
        self.copies[folder] = target
        return target

    def work(self):
        self._works += 1
        path = self.root / f"work-{self._works}"
        path.mkdir(mode=0o700)
        return path

    def close(self):
        shutil.rmtree(self.root, ignore_errors=True)


class Sandbox:
    """One sandbox process (sandbox.py), started on the first request; ``generation`` counts its
    starts (a loaded file's number is valid in its generation only)."""

    def __init__(self, workspace, grace=5.0, preload=(), scan=()):
        self.workspace = workspace
        self.grace = float(grace)
        self.preload = tuple(preload)
        self.scan = tuple(scan)
        self.process = None
        self.generation = 0
        self.info = None
        self._to = self._from = None
        self._buffer = b""
        self._log = None

    @property
    def alive(self):
        return self.process is not None

    def start(self, wait=True):
        requests_read, requests_write = os.pipe()
        replies_read, replies_write = os.pipe()
        work = self.workspace.work()
        root = _running_as_root()
        environment = {key: os.environ[key] for key in KEPT_ENVIRONMENT if key in os.environ}
        environment.update(PYTHONDONTWRITEBYTECODE="1", PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1",
                           MPLBACKEND="Agg")
        if root:  # its own home, temporary and cache folders, which it will own
            environment.update(HOME=str(work), TMPDIR=str(work), XDG_CACHE_HOME=str(work / "cache"),
                               NUMBA_CACHE_DIR=str(work / "numba"), MPLCONFIGDIR=str(work / "matplotlib"))
        command = [sys.executable, "-m", "edubiped.grading.sandbox", "--requests", str(requests_read),
                   "--replies", str(replies_write), "--work", str(work), "--user", self.workspace.user,
                   "--preload", ",".join(self.preload)]
        for folder in self.scan:
            command += ["--scan", str(folder)]
        self._log = work.parent / f"{work.name}.log"
        with open(self._log, "wb") as log:
            self.process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                            pass_fds=(requests_read, replies_write), cwd=work, env=environment,
                                            start_new_session=True)
        os.close(requests_read)
        os.close(replies_write)
        self._to, self._from, self._buffer = requests_write, replies_read, b""
        self.generation += 1
        self.info = None
        if wait:
            self._started()

    def _started(self):
        """Wait for the sandbox's "ready" (it imports for seconds: the grader collects meanwhile)."""
        if self.info is not None:
            return
        reply = self._receive(time.monotonic() + STARTUP_SECONDS)
        if not isinstance(reply, dict) or reply.get("ready") is not True:
            self.close()
            tail = self._log.read_text(encoding="utf-8", errors="replace")[-3000:] if self._log.exists() else ""
            raise SandboxError(f"the sandbox that runs the student's code did not start ({reply!r:.200}); "
                               f"its log ends:\n{tail}")
        self.info = reply

    def close(self):
        """Kill the sandbox and what it started in its session; its exit code (None if unknown)."""
        if self.process is None:
            return None
        process, self.process = self.process, None
        for fd in (self._to, self._from):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            os.killpg(process.pid, 9)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            return process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            return None

    def _receive(self, deadline):
        """The next message, or None if the sandbox ended; "late" past the deadline; "huge"."""
        while b"\n" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                return "late"
            ready, _, _ = select.select([self._from], [], [], min(left, 1.0))
            if not ready:
                if self.process.poll() is not None and not select.select([self._from], [], [], 0)[0]:
                    return None
                continue
            chunk = os.read(self._from, 2**20)
            if not chunk:
                return None
            self._buffer += chunk
            if len(self._buffer) > MAX_MESSAGE:
                return "huge"
        line, self._buffer = self._buffer.split(b"\n", 1)
        try:
            return wire.loads(line)
        except wire.WireError:
            return "garbled"

    def request(self, message, context):
        """Send ``message`` with the test's budget; the answer (a dict), after the test's time and
        printout are updated. Raises TimeLimit, Stopped (the sandbox killed or ended: it is
        restarted by the next request) or GradeFailure."""
        if self.process is None:
            self.start()
        self._started()
        left = context.left
        if left <= 0:
            raise TimeLimit(timeout_message(context))
        message = dict(message, test=context.serial, budget=left)
        started = time.monotonic()
        try:
            data = wire.dumps(message)
            view = memoryview(data)
            while view:
                view = view[os.write(self._to, view):]
        except BrokenPipeError:
            reply = None
        else:
            reply = self._receive(started + left + self.grace)
        context.used += time.monotonic() - started
        if isinstance(reply, dict):
            if "printed" in reply and reply["printed"] is not None:
                context.printout = Printout(reply["printed"])
            return reply
        code = self.close()
        if reply == "late":
            raise Stopped(f"did not finish within {context.timeout:g} s and could not be interrupted (a loop inside "
                          "compiled code?), so the grader stopped it")
        if reply == "huge":
            raise Stopped(f"sent back more than {MAX_MESSAGE // 2**20} MB, more than the grader reads")
        if reply == "garbled":
            raise Stopped("its process wrote something else than the grader's data on the grader's pipe")
        if code is None:
            why = "ended"
        else:
            why = f"exit code {code}" if code >= 0 else f"killed by signal {-code}"
        raise Stopped(f"stopped the process that runs your code ({why}: os._exit or a crash?)")


def _failure(error, name, context):
    """The exception (GradeFailure, or AttributeError for a missing attribute) of a sandbox's error answer."""
    if not isinstance(error, dict):
        return GradeFailure(f"{name}: the sandbox's answer could not be read")
    kind, message = error.get("kind"), str(error.get("message", ""))[:4000]
    if kind == "timeout":
        return TimeLimit(timeout_message(context))
    if kind == "forbidden":
        return ForbiddenCall(f"{error.get('function', name)} calls {error.get('name')}, the package's own answer to "
                             "this exercise: write it yourself (docs/examples/README.md, 'Using the package's own "
                             "functions')")
    if kind == "tampered":
        return GradeFailure(f"{error.get('function', name)} changed sys.setprofile or threading.setprofile, which the "
                            "grader watches your code with: leave them alone")
    if kind == "too_big":
        return GradeFailure(f"{name} returned {message} of data, more than the grader reads")
    if kind == "exception" and error.get("attribute") is True:
        return AttributeError(message[:400])
    if kind == "exception" and error.get("not_done") is True:
        return GradeFailure(f"not done yet: {message.split(': ', 1)[-1]}")
    return GradeFailure(message or f"{name}: {kind}")


class RemoteObject:
    """An object of the student's code that stays in the sandbox: reading an attribute or calling a
    method is a request there (watched, timed, as a call)."""

    def __init__(self, student, number, type_name):
        object.__setattr__(self, "_student", student)
        object.__setattr__(self, "_number", number)
        object.__setattr__(self, "_type", type_name)

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        reply = self._student._request({"op": "getattr", "handle": self._number, "name": name}, name)
        if reply.get("callable") is True:
            return RemoteMethod(self._student, self._number, name)
        return self._student._decode(reply.get("ok"), name)

    def __setattr__(self, name, value):
        raise AttributeError(f"the grader does not set attributes of the student's {self._type} ({name})")

    def __call__(self, *args, **kwargs):
        return self._student._call({"handle": self._number}, getattr(self, "_type"), args, kwargs)

    def __repr__(self):
        return f"a {self._type} object"


class RemoteMethod:
    def __init__(self, student, number, name):
        self._student, self._number, self._name = student, number, name

    def __call__(self, *args, **kwargs):
        return self._student._call({"handle": self._number, "method": self._name}, self._name, args, kwargs)

    def __repr__(self):
        return f"the student's method {self._name}"


def call_and_read(obj, method, args, read):
    """(the student's ``obj.method(*args)``, {name: ``obj.name`` just after}) in one request: the
    state of an object the grader checks after each call (7.1's agent); AttributeError for a
    missing attribute."""
    student = obj._student
    reply = student._call({"handle": obj._number, "method": method}, method, args, {}, read=list(read), whole=True)
    values = reply.get("read") if isinstance(reply.get("read"), dict) else {}
    state = {}
    for name in read:
        if name not in values:
            raise AttributeError(f"'{obj._type}' object has no attribute '{name}'")
        state[name] = student._decode(values[name], name)
    return student._decode(reply.get("ok"), method), state


def call_many(obj, steps):
    """The student's ``obj.method(*args)`` for each (method, args, read) of ``steps``, one after
    another in one request, to the first that fails: for each, (value, {name: ``obj.name`` just
    after}) or the exception to raise when the grader's checks reach it (the checks of the steps
    before it come first, as if the calls were made one by one)."""
    student = obj._student
    messages = [dict(op="call", handle=obj._number, method=method, args=[student._encode(a) for a in args], kwargs={},
                     mode="call", read=list(read)) for method, args, read in steps]
    reply = student._request({"op": "batch", "requests": messages}, steps[0][0] if steps else "")
    replies = reply.get("batch") if isinstance(reply.get("batch"), list) else []
    outcomes = []
    for (method, _, read), answer in zip(steps, replies):
        if not isinstance(answer, dict) or "error" in answer:
            outcomes.append(_failure(answer.get("error") if isinstance(answer, dict) else None, method,
                                     student._context))
            return outcomes
        values = answer.get("read") if isinstance(answer.get("read"), dict) else {}
        missing = [name for name in read if name not in values]
        if missing:
            outcomes.append(AttributeError(f"'{obj._type}' object has no attribute '{missing[0]}'"))
            return outcomes
        try:
            outcomes.append((student._decode(answer.get("ok"), method),
                             {name: student._decode(values[name], name) for name in read}))
        except GradeFailure as failure:
            outcomes.append(failure)
            return outcomes
    if len(outcomes) < len(steps):
        outcomes.append(GradeFailure(f"{steps[len(outcomes)][0]}: the sandbox answered only {len(outcomes)} of "
                                     f"{len(steps)} calls"))
    return outcomes


class Student:
    """The student's functions for one exercise and one test (the ``student`` fixture)."""

    def __init__(self, sandbox, module, exercise, context):
        self._sandbox, self._module, self.exercise, self._context = sandbox, module, exercise, context
        self._encode = wire.Encoder(lambda value: value._number if isinstance(value, RemoteObject) else None)

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *args, **kwargs: self._call({"module": self._module, "name": name}, name, args, kwargs)

    # -- what the graders call -----------------------------------------------------------------------
    def counted(self, name, *args, probe=None, **kwargs):
        """(the student's ``name``(*args, **kwargs), check.Calls) with the calls it made counted."""
        from edubiped.grading.check import Calls

        reply = self._call({"module": self._module, "name": name}, name, args, kwargs, mode="counted", probe=probe,
                           whole=True)
        calls = reply.get("calls") if isinstance(reply.get("calls"), dict) else {}
        try:
            counted = Calls(calls.get("total", 0), calls.get("by_name", {}), calls.get("probe"))
        except (TypeError, ValueError, AttributeError):
            raise GradeFailure(f"{name}: the sandbox's count of its calls could not be read") from None
        return self._decode(reply.get("ok"), name), counted

    def unchanged(self, name, *args):
        """The student's ``name``(*args); GradeFailure if it changed one of its arguments in place."""
        reply = self._call({"module": self._module, "name": name}, name, args, {}, mode="unchanged", whole=True)
        after = self._decode(reply.get("args_after"), name)
        parameters = reply.get("parameters") if isinstance(reply.get("parameters"), list) else []
        if not isinstance(after, list) or len(after) != len(args):
            raise GradeFailure(f"{name}: the sandbox did not send its arguments back")
        for n, (kept, now) in enumerate(zip(args, after)):
            if not same(kept, now):
                what = str(parameters[n])[:60] if n < len(parameters) else f"number {n + 1}"
                raise GradeFailure(f"{name} changed its argument {what} in place (it was\n{fmt(kept)}\nand is now\n"
                                   f"{fmt(now)}): the caller still needs it; compute on a copy (np.array(x, "
                                   "dtype=float), x.copy()) and return new arrays")
        return self._decode(reply.get("ok"), name)

    def differentiated(self, name, *args):
        """(value, [d value / d argument, or None, for each argument]) of the student's ``name``."""
        reply = self._call({"module": self._module, "name": name}, name, args, {}, grad=True, whole=True)
        grads = self._decode(reply.get("grads"), name) if reply.get("grads") is not None else [None] * len(args)
        if not isinstance(grads, list) or len(grads) != len(args):
            raise GradeFailure(f"{name}: the sandbox's gradients could not be read")
        return self._decode(reply.get("ok"), name), grads

    # -- the requests ---------------------------------------------------------------------------------
    def _call(self, target, name, args, kwargs, mode="call", probe=None, grad=False, whole=False, read=None):
        message = dict(target, op="call", args=[self._encode(a) for a in args],
                       kwargs={str(k): self._encode(v) for k, v in kwargs.items()}, mode=mode, probe=probe, grad=grad,
                       read=read)
        reply = self._request(message, name)
        return reply if whole else self._decode(reply.get("ok"), name)

    def _request(self, message, name):
        reply = self._sandbox.request(message, self._context)
        if "error" in reply:
            raise _failure(reply["error"], name, self._context)
        return reply

    def _decode(self, data, name):
        try:
            return wire.Decoder(lambda number, type_name: RemoteObject(self, number, type_name))(data)
        except wire.WireError as error:
            raise GradeFailure(f"what {name} returned could not be read back: {error}") from None
