"""Many trainings at once: on this machine, or as Ray tasks on a cluster (docs/cluster.md).

A *trial* is one full ``edubiped train`` run (any train config: walk, stand, multi-skill, the toy)
with its own run folder on the machine that launched it. It is trained in *slices*: each slice is
one task that continues the run up to a number of env steps (an experiment's evaluation point, a
sweep's ``--slice-steps``) and, optionally, evaluates it. After every slice the run folder on the
launching machine holds the run's state, so a trial that fails, a worker or node that dies, or a
Ctrl-C costs at most the slice under way.

- ``trial``: the slice task (``SliceTask``, ``train_slice``) and how a run folder travels as bytes
  to a worker that shares no disk with the launcher and back (``pack``, ``land``);
- ``runners``: where slices run: ``SerialRunner`` (in this process, one after another),
  ``ProcessRunner`` (``--parallel P``: P processes side by side, the cores split between them) and
  ``RayRunner`` (``--ray [ADDRESS]``: Ray tasks; Ray is imported only there);
- ``schedule``: ``run_trials``, which keeps the runner busy, retries a failed slice up to a set
  number of times, reports every failure and lets the other trials go on.

``edubiped.experiments.experiment`` (``edubiped experiment``) and ``edubiped.experiments.sweep`` (``edubiped sweep``)
build their trials and hand them to ``run_trials``.
"""
