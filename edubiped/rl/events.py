"""TensorBoard event files beside ``metrics.csv``: every number of each row, as a scalar.

``metrics.csv`` is the source of truth; the events are a copy for ``tensorboard --logdir results``
(each run folder is one run there, an experiment's ``arm/seed_N`` folders too). The tag of a
scalar is its CSV column (``mean_return``, ``reward/reach``, ``approx_kl``, ``lesson``, ...) and its
step is the row's ``env_steps``, the x axis of the run's PNG plots. TensorBoard stores a scalar as
float32, so a value reads back as ``float32(csv value)``.

The writer is torch's ``torch.utils.tensorboard.SummaryWriter``, which needs the ``tensorboard``
package: ``pip install -e ".[tensorboard]"``. Without it training runs as before and says once how
to get it.

Resuming: rows after the checkpoint are dropped from the CSV (they were never checkpointed), and
the new writer's ``purge_step`` hides their events too: TensorBoard discards the events of an
earlier file whose step is at or after it (``SessionLog.START`` at that step).
"""
import importlib.util
import numbers

import numpy as np

INSTALL_HINT = ('note: TensorBoard events not written (the tensorboard package is not installed); '
                'pip install -e ".[tensorboard]" to watch runs with `tensorboard --logdir results`')
_hinted = False  # the hint is said once per process, not once per run or experiment slice


def scalars(row):
    """The (tag, value) pairs of a metrics row that TensorBoard can hold: numbers and booleans."""
    for key, value in row.items():
        if isinstance(value, (numbers.Real, np.bool_)):  # Python and NumPy numbers and booleans
            yield key, float(value)


class EventMirror:
    """Writes each metrics row to TensorBoard events in ``run_dir``; a no-op without tensorboard.

    ``after_step``: the env steps of the checkpoint a run resumes from; events beyond it from an
    earlier writer are purged (module docstring).
    """

    def __init__(self, run_dir, after_step=None, echo=print):
        global _hinted
        self.writer = None
        if importlib.util.find_spec("tensorboard") is None:
            if not _hinted:
                echo(INSTALL_HINT)
                _hinted = True
            return
        try:
            from torch.utils.tensorboard import SummaryWriter
        except Exception as error:  # installed but broken: say so, but do not lose a training for it
            echo(f"warning: TensorBoard events not written ({type(error).__name__}: {str(error)[:120]})")
            return
        purge_step = None if after_step is None else int(after_step) + 1
        self.writer = SummaryWriter(log_dir=str(run_dir), purge_step=purge_step)

    @property
    def enabled(self):
        return self.writer is not None

    def add(self, row):
        if self.writer is None:
            return
        step = int(row["env_steps"])
        for tag, value in scalars(row):
            self.writer.add_scalar(tag, value, global_step=step)
        self.writer.flush()  # one small write per update, so a live TensorBoard sees every update

    def close(self):
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def read_events(run_dir):
    """{tag: [(step, value), ...]} of every scalar in ``run_dir``'s event files, as TensorBoard
    shows them (purged steps hidden). Needs the tensorboard package."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})  # 0: keep every point
    accumulator.Reload()
    return {tag: [(event.step, event.value) for event in accumulator.Scalars(tag)]
            for tag in accumulator.Tags()["scalars"]}

