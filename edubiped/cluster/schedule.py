"""Run every trial's remaining slices on a runner: retries, reports, Ctrl-C.

``run_trials(trials, runner, ...)`` keeps ``runner.capacity`` slices going. Of the trials that are
ready (no slice under way, slices left), it starts the one whose next stop point is lowest, ties
in the order given, so that every trial's curve grows together; with one slice at a time that is
exactly "for each point, for each trial". A slice that fails (it raised, or its worker or node died)
is reported with its error and started again from the trial's last landed slice, up to ``retries``
more times; after that the trial is given up and the others go on. Ctrl-C (KeyboardInterrupt), or
SIGTERM (a scheduler, ``docker stop``), stops the slices under way (a local one saves ``latest.pt``
first), keeps every landed slice and raises KeyboardInterrupt.
"""
import copy
import signal
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from edubiped.cluster.runners import Failure
from edubiped.cluster.trial import train_slice
from edubiped.rl.runs import raise_terminated


@dataclass
class TrialPlan:
    """One trial: ``key`` (its folder under the results, for messages), ``run_dir`` on this machine,
    ``points`` (the env steps at which its remaining slices stop, ascending) and ``make_task(point)``,
    which builds the slice's ``SliceTask`` when it starts (from the run folder's state then)."""
    key: str
    run_dir: Path
    points: list
    make_task: Callable
    attempts: int = 0
    error: str = None
    done: list = field(default_factory=list)


def run_trials(trials, runner, retries=2, on_landed=None, echo=print, slice_function=train_slice):
    """Train every plan's slices (module docstring); returns the trials given up, {key: error}.
    ``on_landed(plan, point, outcome)`` is called after each slice's files are in place."""
    order = {plan.key: i for i, plan in enumerate(trials)}
    running = {}  # handle -> plan
    given_up = {}
    main_thread = threading.current_thread() is threading.main_thread()  # signals reach only the main thread
    previous = signal.signal(signal.SIGTERM, raise_terminated) if main_thread else None
    try:
        while True:
            busy = {plan.key for plan in running.values()}
            ready = [plan for plan in trials if plan.points and plan.key not in busy and plan.key not in given_up]
            while ready and len(running) < runner.capacity:
                plan = min(ready, key=lambda plan: (plan.points[0], order[plan.key]))
                ready.remove(plan)
                task = plan.make_task(plan.points[0])
                task.attempt = plan.attempts + 1
                if runner.threads and not task.config["run"]["threads"]:  # the runner's share of the cores
                    task.config = copy.deepcopy(task.config)
                    task.config["run"]["threads"] = runner.threads
                running[runner.submit(task, Path(plan.run_dir), slice_function)] = plan
            if not running:
                return given_up
            for handle, result in runner.wait(timeout=1.0):
                plan = running.pop(handle)
                if isinstance(result, Failure):
                    plan.attempts += 1
                    plan.error = result.message
                    if plan.attempts <= retries:
                        echo(f"{plan.key}: failed (attempt {plan.attempts} of {retries + 1}): {result.message}; retrying")
                    else:
                        given_up[plan.key] = result.message
                        echo(f"{plan.key}: given up after {plan.attempts} attempts: {result.message}")
                    continue
                if result.get("interrupted"):
                    raise KeyboardInterrupt
                runner.land(result, Path(plan.run_dir))
                plan.attempts, plan.error = 0, None
                plan.done.append(plan.points.pop(0))
                while plan.points and plan.points[0] <= result["env_steps"]:  # a slice that ran past the next point
                    plan.points.pop(0)
                if on_landed is not None:
                    on_landed(plan, plan.done[-1], result)
    except KeyboardInterrupt:
        runner.stop()
        raise
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
