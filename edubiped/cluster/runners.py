"""Where the slices run: here one after another, here side by side, or as Ray tasks on a cluster.

Every runner has the same four calls: ``submit(task, run_dir, slice_function)`` starts a slice and
returns a handle; ``wait(timeout)`` returns ``[(handle, outcome or Failure)]`` for the slices that
ended; ``land(outcome, run_dir)`` puts a finished slice's files into the launcher's run folder (only
Ray's workers return them); ``stop()`` ends the slices under way (Ctrl-C) and ``close()`` lets go.
``capacity`` says how many slices it keeps going at once; ``threads`` (when set) is each slice's
share of the cores, written into a config whose ``run.threads`` is 0 ("all cores"): two trainings
that each use every core collapse to a fraction of their speed (docs/performance.md, "Two trainings
on one machine").
"""
import multiprocessing
import os
import signal
import time
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_for_connections

from edubiped.cluster.trial import describe_error, land, pack, run_shipped_slice, SHIPPED, train_slice

#: What to install for --ray (setup.cfg's ``cluster`` extra).
RAY_INSTALL = 'pip install -e ".[cluster]" (or pip install "ray[default]")'


class ClusterError(ValueError):
    """A runner that cannot start (Ray missing, a cluster out of reach), in one line."""


@dataclass
class Failure:
    """A slice that raised, or whose worker or node died: ``message`` in one line."""
    message: str


class SerialRunner:
    """Each slice in this process, in the launcher's run folder, one after another (the default)."""

    capacity = 1
    threads = None  # the run's own run.threads: alone on the machine, all cores are its
    where = "this machine, one trial at a time"

    def __init__(self):
        self._queued = []

    def submit(self, task, run_dir, slice_function=train_slice):
        handle = len(self._queued) + 1
        self._queued.append((handle, task, run_dir, slice_function))
        return handle

    def wait(self, timeout=None):
        ended = []
        while self._queued:
            handle, task, run_dir, slice_function = self._queued.pop(0)
            try:
                ended.append((handle, slice_function(task, run_dir)))
            except KeyboardInterrupt:
                raise
            except Exception as error:  # reported and retried by the scheduler; the others go on
                ended.append((handle, Failure(describe_error(error))))
        return ended

    def land(self, outcome, run_dir):
        pass  # it trained in the run folder itself

    def stop(self):
        self._queued.clear()

    def close(self):
        pass


def _worker_main(connection):
    """A ProcessRunner worker: slices one after another, as ``(slice_function, task, run_dir)`` come
    through ``connection``, each outcome (or error) sent back; None ends it. In a process group of its
    own, so that a Ctrl-C reaches the launcher alone, which then stops each busy worker once."""
    os.setpgrp()
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even if the launcher's was ignored (nohup, &)
    while True:
        try:
            message = connection.recv()
        except (EOFError, KeyboardInterrupt):
            return
        if message is None:
            return
        slice_function, task, run_dir = message
        try:
            outcome = slice_function(task, run_dir)
            connection.send(("outcome", outcome))
            if outcome.get("interrupted"):  # stopped by the launcher (stop()): this worker is done
                return
        except KeyboardInterrupt:  # stopped outside train_run's own handling (e.g. while evaluating)
            connection.send(("outcome", {"env_steps": None, "interrupted": "SIGINT", "after": None}))
            return
        except Exception as error:
            connection.send(("failure", describe_error(error)))


class ProcessRunner:
    """``parallel`` slices side by side, each in a worker process of this machine (started fresh, then
    kept for the next slice: importing torch and compiling the physics cost seconds; a worker that
    dies takes only its slice and is replaced), training in the launcher's run folder, with
    ``threads = cores // parallel``."""

    def __init__(self, parallel, cores=None):
        cores = cores or os.cpu_count() or 1
        self.capacity = parallel
        self.threads = max(1, cores // parallel)
        self.where = f"this machine, {parallel} trials side by side with {self.threads} thread(s) each"
        self._context = multiprocessing.get_context("spawn")  # no fork of a process holding torch's threads
        self._idle = []  # (process, connection) waiting for a slice
        self._running = {}  # handle -> (process, connection)
        self._next = 0

    def _worker(self):
        if self._idle:
            return self._idle.pop()
        connection, child = self._context.Pipe()
        process = self._context.Process(target=_worker_main, args=(child,), daemon=True)
        process.start()
        child.close()
        return process, connection

    def submit(self, task, run_dir, slice_function=train_slice):
        process, connection = worker = self._worker()
        connection.send((slice_function, task, run_dir))
        self._next += 1
        self._running[self._next] = worker
        return self._next

    def wait(self, timeout=1.0):
        if not self._running:
            return []
        watched = [item for process, connection in self._running.values() for item in (connection, process.sentinel)]
        wait_for_connections(watched, timeout)
        ended = []
        for handle, (process, connection) in list(self._running.items()):
            message = None
            if connection.poll():
                try:
                    message = connection.recv()
                except EOFError:
                    message = None
            elif process.is_alive():
                continue
            del self._running[handle]
            if message is None:
                process.join(timeout=30)
                ended.append((handle, Failure(f"the worker process died (exit code {process.exitcode})")))
                continue
            if process.is_alive() and not (message[0] == "outcome" and message[1].get("interrupted")):
                self._idle.append((process, connection))
            ended.append((handle, Failure(message[1]) if message[0] == "failure" else message[1]))
        return ended

    def land(self, outcome, run_dir):
        pass  # the worker trained in the run folder itself

    def stop(self):
        """Ctrl-C: each busy worker saves ``latest.pt`` and stops (train_run's own SIGINT handling)."""
        for process, _ in self._running.values():
            if process.is_alive():
                try:
                    os.kill(process.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 60
        for process, _ in self._running.values():
            process.join(timeout=max(0.0, deadline - time.monotonic()))  # it ends after its slice stopped
            if process.is_alive():
                process.terminate()
        self._running.clear()

    def close(self):
        self.stop()
        for process, connection in self._idle:
            try:
                connection.send(None)
            except OSError:
                pass
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
        self._idle.clear()


def _check_reachable(address, timeout=5.0):
    """A TCP connection to ``HOST:PORT`` (or ``ray://HOST:PORT``) within ``timeout`` s, else ClusterError."""
    import socket

    host, _, port = address.split("://", 1)[-1].rpartition(":")
    if not host or not port.isdigit():
        raise ClusterError(f"--ray {address!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as error:
        raise ClusterError(f"cannot reach a Ray cluster at {address!r} ({error.strerror or error}); start one with "
                           "`ray start --head` (docs/cluster.md) or check --ray ADDRESS") from None


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ClusterError(f"--ray needs Ray, which is not installed: {RAY_INSTALL}") from None
    return ray


class RayRunner:
    """Each slice as a Ray task declaring ``num_cpus = cpus_per_trial``, with numba's and torch's
    threads set to that share; the run folder travels as bytes both ways (``edubiped.cluster.trial``).

    ``address``: None or "" for Ray's default (``ray.init()``: the cluster started on this machine by
    ``ray start`` if there is one, else a private one for this command), ``"auto"`` for the cluster
    this machine belongs to, ``"HOST:PORT"`` of a head node, or ``"ray://HOST:10001"`` (Ray Client).
    Ray retries nothing itself (``max_retries=0``): the scheduler retries and reports every failure.
    """

    def __init__(self, address=None, cpus_per_trial=1):
        ray = self.ray = _import_ray()
        self.cpus_per_trial = cpus_per_trial
        self.threads = cpus_per_trial
        self.capacity = 1_000_000  # everything that is ready: Ray queues what the cluster cannot run yet
        started_here = not address
        if address and address != "auto":
            _check_reachable(address)  # ray.init retries an unreachable address for minutes
        if started_here:  # a private cluster on this machine: its usage statistics stay off unless asked for
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        try:
            ray.init(address=address or None, log_to_driver=False, ignore_reinit_error=True,
                     **({"include_dashboard": False} if started_here else {}))
            cpus = ray.cluster_resources().get("CPU", 0)
        except Exception as error:  # ConnectionError, a refused token, a timeout: one line, nothing trained
            reason = str(error).strip().splitlines()[0][:200] if str(error).strip() else type(error).__name__
            raise ClusterError(f"cannot reach a Ray cluster at {address or '(a local one)'!r}: {reason}; start one "
                               "with `ray start --head` (docs/cluster.md) or check --ray ADDRESS") from None
        if cpus < cpus_per_trial:
            ray.shutdown()
            raise ClusterError(f"the Ray cluster at {address or 'this machine'!r} has {cpus:g} CPUs, fewer than "
                               f"--cpus-per-trial {cpus_per_trial}")
        self.where = (f"Ray ({address or 'local'}: {cpus:g} CPUs, {len(ray.nodes())} node(s)), "
                      f"{cpus_per_trial} CPU(s) per trial")
        self._remote = ray.remote(num_cpus=cpus_per_trial, max_retries=0)(run_shipped_slice)
        self._running = {}

    def submit(self, task, run_dir, slice_function=train_slice):
        resuming = (run_dir / "checkpoints" / "latest.pt").exists()
        files = pack(run_dir, SHIPPED) if resuming else {}  # the checkpoint travels to the worker
        reference = self._remote.remote(task, files, slice_function)
        self._running[reference] = True
        return reference

    def wait(self, timeout=1.0):
        if not self._running:
            return []
        ray = self.ray
        ready, _ = ray.wait(list(self._running), num_returns=1, timeout=timeout)
        ended = []
        for reference in ready:
            del self._running[reference]
            try:
                ended.append((reference, ray.get(reference)))
            except ray.exceptions.RayTaskError as error:  # the task raised: its own exception, in one line
                cause = getattr(error, "cause", None)
                ended.append((reference, Failure(describe_error(cause) if cause is not None else
                                                 str(error).strip().splitlines()[0])))
            except ray.exceptions.RayError as error:  # the worker or its node died, the task was lost
                first = str(error).strip().splitlines()
                ended.append((reference, Failure(f"{type(error).__name__}: {first[0] if first else ''}")))
        return ended

    def land(self, outcome, run_dir):
        land(outcome.pop("files"), run_dir)

    def stop(self):
        for reference in self._running:
            self.ray.cancel(reference, force=True)
        self._running.clear()

    def close(self):
        self.stop()
        self.ray.shutdown()


def make_runner(ray_address=None, parallel=1, cpus_per_trial=1):
    """``ray_address`` None: on this machine (``parallel`` side by side, or one after another);
    otherwise a RayRunner ("" = Ray's default). Ray is imported only for the latter."""
    if ray_address is not None:
        return RayRunner(ray_address, cpus_per_trial=cpus_per_trial)
    return ProcessRunner(parallel) if parallel > 1 else SerialRunner()
