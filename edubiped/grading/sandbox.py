"""The sandbox: the process that runs a student's code, and the only one that does.

The grader (the pytest process of runner.py, which decides and records the score) starts it fresh,
``python -m edubiped.grading.sandbox --requests FD --replies FD ...``, and sends it requests over a
pipe, one JSON line each (wire.py: plain data, never a pickle): "import the file of exercise 2.4
from this folder", "call its ``aba`` with these arguments", "read attribute ``ready`` of object 3",
"call method ``episode_ended`` of object 3". It answers each with data: the value returned (arrays
as their bytes; an object that is not data stays here, and the grader gets its number, a handle),
or what went wrong (the exception and its line, out of time, a forbidden call, the watch tampered
with), and always what the code printed so far in the test (a count and the last lines). The
verdicts (comparisons with the reference, gradient checks, call counts against a bound) are
reached in the grader, from these answers; nothing here writes a result.

Before it runs a line of the student's code, the sandbox

* imports what the exercises need (NumPy, the package's modules of the exercises' forbidden
  functions, torch where used) and the installed packages the student's files import from a short
  list (``HEAVY``), so that they are importable after the next step even where the unprivileged
  user cannot read the Python installation; where numba is among them, the rest of numba too, which
  its compiler imports when a compiled function meets new argument types (``preload_numba_compiler``);
* when it runs as root (Gradescope runs the autograder as root), gives up root for good: supplementary
  groups dropped, ``setgid``/``setuid`` to ``--user`` (``nobody``), no new privileges
  (``PR_SET_NO_NEW_PRIVS``). Then the student's code cannot read or write the grader's files (the
  results file, the autograder's folder), signal it or read its memory. As an ordinary user it runs
  as that user (there is no one to drop to).

Each request has a time budget (what is left of the test's time limit): a timer (``SIGALRM``)
raises ``check.OutOfTime`` in the student's code when it runs out, and the answer says so with
what was printed. Code the timer cannot interrupt (a loop in compiled code) is the grader's to
kill: it waits the budget and a grace period, then kills this process and starts another for the
next exercise.

The forbidden-call watch (check.py) runs here, where the student's code runs, around every call
and attribute read, and reports what it saw as data. Exercise files are imported from the folder of
the load request (a copy of the student's folder), which is first on ``sys.path`` while their code
runs.
"""
import argparse
import ast
import contextlib
import importlib
import os
import pathlib
import signal
import sys
import threading
import time

#: The standard library modules students' files use, imported at start (cheap) so that they stay
#: importable after the privileges are dropped.
LIGHT = ("math", "cmath", "random", "itertools", "functools", "collections", "collections.abc", "types",
         "typing", "dataclasses", "copy", "threading", "queue", "concurrent.futures", "statistics", "time",
         "inspect", "operator", "fractions", "decimal", "numbers", "heapq", "bisect", "enum", "abc",
         "warnings", "contextlib", "re", "string", "json", "pathlib", "traceback", "linecache", "numpy",
         "numpy.linalg", "numpy.random",
         "numpy.ma",  # numba's typeof reads np.ma for an argument it types in Python (a read-only array)
         # importable, so that code which starts a process is told it may not (``_no_new_processes``)
         "subprocess", "multiprocessing", "concurrent.futures.process")
#: Installed packages imported at start only when a student's file (or an exercise) imports them
#: (each costs up to seconds): a name of a file's ``import``/``from`` not in this list is imported
#: when the student's code asks for it, as itself.
HEAVY = ("torch", "torch.nn", "torch.nn.functional", "scipy", "scipy.linalg", "numba", "physics", "physics.reference",
         "physics.dynamics", "physics.spatial", "curriculum", "curriculum.lessons", "curriculum.controllers",
         "edubiped.rl.ppo", "edubiped.envs.rewards", "edubiped.biped", "edubiped.grading.plugin", "gymnasium")
MAX_REPLY = 64 * 2**20  # bytes of one answer; a larger return value is refused
MAX_SCANNED = 2**20  # bytes of a student's file read for its imports


class _State:
    armed = False


_MISSING = object()


def _alarm(signum, frame):
    if _State.armed:
        _State.armed = False
        from edubiped.grading.check import OutOfTime

        raise OutOfTime()


@contextlib.contextmanager
def _budget(seconds):
    """The student's code may run ``seconds`` from here; OutOfTime where it is then."""
    from edubiped.grading.check import OutOfTime

    if seconds <= 0:
        raise OutOfTime()
    _State.armed = True
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        _State.armed = False


def student_imports(folder):
    """The top-level names the ``.py`` files of ``folder`` import (read, never run)."""
    names = set()
    for path in sorted(pathlib.Path(folder).rglob("*.py"))[:500]:
        try:
            if path.stat().st_size > MAX_SCANNED:
                continue
            tree = ast.parse(path.read_bytes())
        except (OSError, SyntaxError, ValueError):
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module)
    return names


def preload(extra, folders):
    """Import LIGHT, ``extra`` and the HEAVY modules the students' files import; the names that failed."""
    wanted = set()
    for name in student_imports_all(folders):
        wanted.update(h for h in HEAVY if h == name or h.startswith(name + ".") or name.startswith(h + "."))
    failed = []
    for name in [*LIGHT, *extra, *sorted(wanted)]:
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 - an optional package missing: the student's import says so later
            failed.append(name)
    return failed


#: numba's packages that no compilation for the CPU imports (its tests, developer tools, the GPU
#: target): ``preload_numba_compiler`` imports all the others.
NUMBA_NOT_PRELOADED = ("numba.cuda", "numba.tests", "numba.testing", "numba.pycc", "numba.scripts", "numba.__main__",
                       "numba.runtests")


def preload_numba_compiler():
    """Where numba is imported: the rest of numba (its compiler imports its typing and lowering
    modules on the first compilation, from files the unprivileged user may not read), so that a
    compiled function called with new argument types compiles as ``nobody``. About a second."""
    if "numba" not in sys.modules:
        return
    import pkgutil

    for module in pkgutil.walk_packages(sys.modules["numba"].__path__, "numba."):
        if any(module.name == skip or module.name.startswith(skip + ".") for skip in NUMBA_NOT_PRELOADED):
            continue
        try:
            importlib.import_module(module.name)
        except Exception:  # noqa: BLE001 - an optional backend this installation lacks (gdb, TBB)
            pass


def student_imports_all(folders):
    names = set()
    for folder in folders:
        names |= student_imports(folder)
    return names


def _no_new_privileges():
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(38, 1, 0, 0, 0)  # PR_SET_NO_NEW_PRIVS: no setuid program gives root back
        libc.prctl(4, 0, 0, 0, 0)  # PR_SET_DUMPABLE 0: no core files
    except (OSError, AttributeError):
        pass


def _die_with(parent):
    """PR_SET_PDEATHSIG: killed when the grader ends, however it ends (set after the drop, which clears it)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it ended already
        os._exit(1)


def drop_privileges(user, work):
    """As root: become ``user`` for good (its uid and group, no supplementary groups), owning
    ``work``; else nothing. Returns the uid run as."""
    if os.geteuid() != 0:
        return os.getuid()
    import pwd
    import resource

    try:
        entry = pwd.getpwnam(user)
        uid, gid = entry.pw_uid, entry.pw_gid
    except KeyError:
        uid = gid = 65534
    for folder, dirs, files in os.walk(work):  # what the imports cached there (numba) becomes its own
        for name in [folder, *(os.path.join(folder, n) for n in dirs + files)]:
            with contextlib.suppress(OSError):
                os.lchown(name, uid, gid)
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    os.setgroups([])
    os.setgid(gid)
    os.setuid(uid)
    _no_new_privileges()
    if 0 in (os.getuid(), os.geteuid(), os.getgid(), os.getegid()):
        raise SystemExit("the sandbox could not give up root")
    try:
        os.setuid(0)
    except PermissionError:
        pass
    else:
        raise SystemExit("the sandbox gave up root and got it back")
    return uid


class _SquareLinalg:
    """A probe of counted calls (2.4): the first NumPy/SciPy linear algebra function called on a
    square matrix larger than a body's 6 x 6, as (name, shape), or None."""

    def __init__(self):
        self.result = None

    def __call__(self, frame):
        code = frame.f_code
        if self.result is None and f"{os.sep}linalg{os.sep}" in code.co_filename and code.co_argcount:
            import numpy as np

            first = frame.f_locals.get(code.co_varnames[0])
            if isinstance(first, np.ndarray) and first.ndim == 2 and first.shape[0] == first.shape[1] > 6:
                self.result = [code.co_name, list(first.shape)]


PROBES = {"square_linalg": _SquareLinalg}


class _Loaded:
    def __init__(self, number, module, exercise, folder, forbidden):
        self.number, self.module, self.exercise = number, module, exercise
        self.folder, self.forbidden = folder, forbidden
        self.path = module.__grading_path__


class Server:
    """Answers the grader's requests, one at a time."""

    def __init__(self, replies):
        from edubiped.grading import wire

        self.replies = replies
        self.loaded = {}  # number -> _Loaded
        self.handles = {}  # number -> (object, number of the loaded file it came from)
        self.test = None
        self.printed = None
        self.folder = None
        self.decode = wire.Decoder(lambda number, type_name: self.handles[number][0])

    # -- requests ---------------------------------------------------------------------------------
    def serve(self, requests):
        from edubiped.grading import check, wire

        while True:
            line = requests.readline()
            if not line:
                return
            try:
                request = wire.loads(line)
                reply = self.answer(request)
            except check.OutOfTime:  # the timer rang in our own code, just after the student's
                reply = {"error": {"kind": "timeout"}}
            except Exception as error:  # noqa: BLE001 - a request it could not serve, a value it could not send
                why = f"the sandbox could not answer: {type(error).__name__}: {str(error)[:300]}"
                reply = {"error": {"kind": "failure", "message": why}}
            finally:
                sys.setprofile(None)
                threading.setprofile(None)
                check.WATCH[0] = None
            reply["printed"] = self._printed()
            self.send(reply)

    def send(self, reply):
        from edubiped.grading import wire

        data = wire.dumps(reply)
        if len(data) > MAX_REPLY:
            data = wire.dumps({"error": {"kind": "too_big", "message": f"{len(data) / 2**20:.0f} MB"},
                               "printed": reply.get("printed")})
        view = memoryview(data)
        while view:
            view = view[os.write(self.replies, view):]

    def answer(self, request):
        from edubiped.grading import check

        if request.get("test") != self.test or self.printed is None:
            self.test, self.printed = request.get("test"), check.Printed()
        check.set_printed(self.printed)
        op = request.get("op")
        try:
            with _budget(float(request.get("budget", 0.0))):
                if op == "load":
                    return self.load(request)
                if op == "call":
                    return self.call(request)
                if op == "getattr":
                    return self.getattr(request)
                if op == "batch":  # calls one after another, to the first that fails (7.1's episodes)
                    replies = []
                    for call in request.get("requests", []):
                        replies.append(self.call(call))
                        if "error" in replies[-1]:
                            break
                    return {"batch": replies}
        except check.OutOfTime:
            return {"error": {"kind": "timeout"}}
        return {"error": {"kind": "protocol", "message": f"unknown request {op!r}"}}

    def _printed(self):
        printed = self.printed
        if printed is None:
            return None
        if printed.tell() == 0 and getattr(printed, "_reported", None) is not None:
            return printed._reported  # nothing printed since the last answer
        printed._reported = {"lines": printed.line_count, "chars": printed.chars, "a_lot": printed.a_lot(),
                             "tail": printed.tail()}
        return printed._reported

    # -- loading ----------------------------------------------------------------------------------
    def load(self, request):
        from edubiped.grading import check
        from edubiped.grading.exercises import BY_ID

        exercise = BY_ID[request["exercise"]]
        folder = pathlib.Path(request["folder"])
        if self.folder != folder:  # another student's folder (the test suite's): their modules, their threads
            if self.folder is not None:
                for name, module in list(sys.modules.items()):
                    if str(getattr(module, "__file__", None) or "").startswith(str(self.folder) + os.sep):
                        del sys.modules[name]
            check.IMPORT_THREADS.clear()
            self.folder = folder
        forbidden = check.forbidden_codes(exercise.forbidden)
        try:
            module = check.load_student(folder, exercise)
        except check.GradeFailure as failure:
            return {"error": {"kind": "import", "message": str(failure)}}
        number = len(self.loaded) + 1
        self.loaded[number] = _Loaded(number, module, exercise, folder, forbidden)
        return {"ok": number}

    # -- calls --------------------------------------------------------------------------------------
    def _handle(self, origin):
        def handle(value):
            number = len(self.handles) + 1
            self.handles[number] = (value, origin)
            return number

        return handle

    def _target(self, request):
        """(loaded file, a function that returns the callable to call, its name for messages)."""
        from edubiped.grading.check import GradeFailure

        if "handle" in request:
            obj, origin = self.handles[int(request["handle"])]
            method = request.get("method")
            if method is None:
                return self.loaded[origin], lambda: obj, getattr(obj, "__name__", "it")
            return self.loaded[origin], lambda: getattr(obj, method), method
        loaded, name = self.loaded[int(request["module"])], str(request["name"])

        def find():
            target = getattr(loaded.module, name, None)
            if target is None or not callable(target):
                raise GradeFailure(f"{loaded.path.name} has no function {name!r}: keep the name the exercise gives")
            return target

        return loaded, find, name

    def call(self, request):
        from edubiped.grading import check, wire

        loaded, find, name = self._target(request)
        args = [self.decode(a) for a in request.get("args", [])]
        kwargs = {str(k): self.decode(v) for k, v in request.get("kwargs", {}).items()}
        mode = request.get("mode", "call")
        probe = PROBES[request["probe"]]() if request.get("probe") else None
        leaves = [n for n, a in enumerate(args) if check.is_tensor(a) and a.requires_grad] if request.get("grad") \
            else []
        box = {}

        read = [str(name) for name in request.get("read") or []]

        def run():
            target = find()
            box["target"] = target
            result = target(*args, **kwargs)
            if leaves and check.is_tensor(result) and result.requires_grad and result.numel() == 1:
                import torch

                box["grads"] = torch.autograd.grad(result, [args[n] for n in leaves], allow_unused=True)
            if read:  # the attributes to read after a method call, in the same request (7.1: the agent's state)
                owner = self.handles[int(request["handle"])][0]
                box["read"] = {name: getattr(owner, name, _MISSING) for name in read}
            return result

        outcome = self._watched(loaded, name, run, counting=mode == "counted", spy=probe)
        if "error" in outcome:
            return outcome
        encode = wire.Encoder(self._handle(loaded.number))
        reply = {"ok": encode(outcome["value"])}
        if mode == "counted":
            watch = outcome["watch"]
            reply["calls"] = {"total": watch.calls, "by_name": watch.by_name, "probe": probe.result if probe else None}
        if mode == "unchanged":
            reply["args_after"] = [encode(a) for a in args]
            reply["parameters"] = check.parameter_names(box.get("target"), len(args))
        if read:
            reply["read"] = {name: encode(value) for name, value in box["read"].items() if value is not _MISSING}
        if request.get("grad"):
            grads = [None] * len(args)
            for n, grad in zip(leaves, box.get("grads", [None] * len(leaves))):
                grads[n] = None if grad is None else encode(grad)
            reply["grads"] = grads
        return reply

    def getattr(self, request):
        from edubiped.grading import wire

        obj, origin = self.handles[int(request["handle"])]
        name = str(request["name"])
        loaded = self.loaded[origin]
        outcome = self._watched(loaded, name, lambda: getattr(obj, name), counting=False, attribute=True)
        if "error" in outcome:
            return outcome
        value = outcome["value"]
        if callable(value) and not isinstance(value, type):
            return {"callable": True}
        return {"ok": wire.Encoder(self._handle(origin))(value)}

    def _watched(self, loaded, name, run, counting, spy=None, attribute=False):
        """{"value", "watch"} of run() under the watch, or {"error": ...}."""
        from edubiped.grading import check

        if loaded.forbidden:
            unwatched = [t for t in threading.enumerate() if t in check.IMPORT_THREADS and t.is_alive()]
            if unwatched:
                return {"error": {"kind": "failure", "message": (
                    f"a thread your files started when they were imported ({unwatched[0].name}) is still running "
                    f"when the grader calls {name}: the grader cannot watch what it runs; start threads inside your "
                    "function and let them finish, or use none")}}
        watch = check.Watch(loaded.forbidden, counting, spy)
        error = None
        previous, previous_threads = sys.getprofile(), threading.getprofile()
        check.WATCH[0] = watch
        # a thread started during the call runs the watch from its start (threading.setprofile), for
        # this call and the later ones (a pool's workers live on): it reads the watch in force, if any
        threading.setprofile(check.watch_calls)
        sys.setprofile(check.watch_calls)
        try:
            with check.on_path(loaded.folder), check.printing_captured():
                value = run()
        except check.OutOfTime:
            error = {"kind": "timeout"}
        except check.GradeFailure as failure:
            error = {"kind": "failure", "message": str(failure)}
        except BaseException as exc:  # noqa: BLE001 - SystemExit and KeyboardInterrupt are the student's too
            error = {"kind": "exception", "not_done": isinstance(exc, NotImplementedError),
                     "message": _exception_text(exc, loaded.path),
                     "attribute": attribute and isinstance(exc, AttributeError)}
        finally:
            tampered = sys.getprofile() is not check.watch_calls or threading.getprofile() is not check.watch_calls
            sys.setprofile(previous)
            threading.setprofile(previous_threads)
            check.WATCH[0] = None
        if watch.seen:  # a forbidden call decides, whatever happened after it
            return {"error": {"kind": "forbidden", "name": watch.seen[0], "function": name}}
        if tampered:
            return {"error": {"kind": "tampered", "function": name}}
        if error is not None:
            return {"error": error}
        return {"value": value, "watch": watch}


#: Audit events (``sys.addaudithook``) of starting another program or process.
PROCESS_EVENTS = frozenset({"os.exec", "os.fork", "os.forkpty", "os.posix_spawn", "os.spawn", "os.system",
                            "subprocess.Popen", "pty.spawn"})


#: The modules multiprocessing imports just before it starts a process.
PROCESS_MODULES = ("multiprocessing.popen_", "multiprocessing.forkserver")


def _no_new_processes(event, args):
    """The sandbox starts no other process: one the student's code started would run unwatched (the
    forbidden-call watch is this process's) and outlive its time limit. An audit hook, once added,
    cannot be removed from Python, so the code it refuses cannot switch it off."""
    if event in PROCESS_EVENTS or (event == "import" and str(args[0]).startswith(PROCESS_MODULES)):
        raise PermissionError(f"{event}: the grader runs your code in one process and starts no other (a process "
                              "would run where the grader cannot watch it); compute the answer in your function")


def watch_compiled():
    """The package's compiled functions in the modules the exercises forbid functions of, made
    visible to the watch (``check.watch_dispatchers``)."""
    from edubiped.grading import check
    from edubiped.grading.exercises import EXERCISES

    modules = {name.rpartition(".")[0] for exercise in EXERCISES for name in exercise.forbidden}
    return check.watch_dispatchers(sorted(name for name in modules if name in sys.modules))


def _exception_text(exc, path):
    from edubiped.grading.check import short_exception

    try:
        return short_exception(exc, path)[:2000]
    except BaseException:  # noqa: BLE001 - a __str__ of the student's that fails
        return type(exc).__name__


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m edubiped.grading.sandbox", description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, required=True, help="file descriptor the requests come on")
    parser.add_argument("--replies", type=int, required=True, help="file descriptor the answers go to")
    parser.add_argument("--work", required=True, help="this process's own folder (its home and temporary folder)")
    parser.add_argument("--user", default="nobody", help="who to run as when started as root")
    parser.add_argument("--preload", default="", help="modules to import before dropping privileges, comma-separated")
    parser.add_argument("--scan", action="append", default=[],
                        help="a folder of student files whose imports to preload")
    args = parser.parse_args(argv)
    os.chdir(args.work)
    sys.path[:] = [p for p in sys.path if p not in ("", os.getcwd())]  # the students' folders come per load
    started = time.monotonic()
    from edubiped.grading import check, wire  # noqa: F401 - imported before the privileges go

    failed = preload([name for name in args.preload.split(",") if name], args.scan)
    preload_numba_compiler()
    for name in ("edubiped.grading.exercises", "edubiped.grading.wire"):
        importlib.import_module(name)
    watch_compiled()
    parent = os.getppid()
    uid = drop_privileges(args.user, args.work)
    _die_with(parent)
    sys.addaudithook(_no_new_processes)
    signal.signal(signal.SIGALRM, _alarm)
    server = Server(args.replies)
    server.send({"ready": True, "uid": uid, "pid": os.getpid(), "not_imported": failed,
                 "seconds": round(time.monotonic() - started, 3)})
    with open(args.requests, "rb", buffering=2**16) as requests:
        try:
            server.serve(requests)
        except BrokenPipeError:
            pass
    sys.stdout.flush()
    os._exit(0)  # threads the student's code left running are not waited for


if __name__ == "__main__":
    main()
