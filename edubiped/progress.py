"""How far a long command is and how long is left: a tqdm bar on a terminal, plain lines otherwise.

``Progress`` is what ``edubiped train`` and ``edubiped evaluate`` use, and what any other long loop can
use (an experiment's slices, a sweep's runs)::

    progress = Progress(unit="steps", desc="train")
    progress.start(total=3_000_000, done=env_steps_already_done)   # a resumed run starts part-way
    for ...:
        progress.update(env_steps, "update 12 ...")                # the message: printed, with the ETA
    progress.close(["done: results/x", "best return 12.3"])       # the summary, after the bar

On a terminal (the stream is a TTY and ``CI`` is not set) it draws a tqdm bar and writes each message
above it; to a file, a pipe or CI it writes plain lines, each message followed by
``| 42% 1:02:03 elapsed, ~1:25:00 left``, and without a message a status line at most every
``plain_every`` seconds.

The estimate of what is left::

    rate = (n − n₁) / (t − t₁)     n: units done, t: now, (t₁, n₁): the first update of this call
    left = (total − n) / rate

The first update is the reference, not the start, because it carries one-off costs (Numba compiling
the physics, torch's first allocations) that the following ones do not; until a second update exists
the rate is that of the first, (n₁ − n₀) / (t₁ − t₀). Only this call's units count: a resumed run's
earlier steps do not make it look faster.
"""
import os
import sys
import time

from tqdm import tqdm


def format_seconds(seconds):
    """``h:mm:ss`` (or ``m:ss``), as tqdm writes it; "?" when unknown."""
    return "?" if seconds is None else tqdm.format_interval(max(seconds, 0.0))


def is_terminal(stream):
    """A terminal that can redraw a bar: a TTY, not CI, not TERM=dumb."""
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty()) and not os.environ.get("CI") and os.environ.get("TERM") != "dumb"


class Progress:
    """Progress of one loop (module docstring). ``interactive=None`` decides from ``stream``;
    ``message_stream`` receives the messages and summary (default: stdout), ``stream`` the bar or the
    status lines (default: stderr)."""

    def __init__(self, unit="steps", desc=None, stream=None, message_stream=None, interactive=None,
                 plain_every=30.0, unit_scale=True, clock=time.monotonic):
        self.unit, self.desc = unit, desc
        self.stream = stream if stream is not None else sys.stderr
        self.message_stream = message_stream if message_stream is not None else sys.stdout
        self.interactive = is_terminal(self.stream) if interactive is None else interactive
        self.plain_every, self.unit_scale, self.clock = plain_every, unit_scale, clock
        self.total = None
        self.done = self.start_done = 0
        self.start_time = self.first_time = self.last_plain = self.end_time = None
        self.first_done = None
        self.bar = None

    # -- the loop's side ---------------------------------------------------------------------
    def start(self, total, done=0):
        """Begin (or begin again) at ``done`` of ``total`` units."""
        self.total, self.done, self.start_done = total, done, done
        self.start_time = self.last_plain = self.clock()
        self.first_time = self.first_done = self.end_time = None
        if self.interactive:
            if self.bar is not None:
                self.bar.close()
            self.bar = tqdm(total=total, initial=done, unit=self.unit, desc=self.desc, file=self.stream,
                            unit_scale=self.unit_scale, dynamic_ncols=True, leave=True)
        return self

    def update(self, done, message=None):
        """``done`` units so far (absolute); ``message``: a line to print with the ETA."""
        if self.start_time is None:
            self.start(total=None)
        now = self.clock()
        if self.first_time is None and done > self.start_done:
            self.first_time, self.first_done = now, done
        self.done = done
        if self.bar is not None:
            self.bar.update(done - self.bar.n)
            if message is not None:
                self.write(message)
            return
        if message is not None:
            self._print(f"{message}  | {self.status()}", self.message_stream)
            self.last_plain = now
        elif self.plain_every is not None and now - self.last_plain >= self.plain_every:
            self._print(f"{self.desc + ': ' if self.desc else ''}{self.status()}", self.stream)
            self.last_plain = now

    def write(self, message):
        """Print a line (a warning, a note) without breaking the bar."""
        if self.bar is not None:
            self.bar.write(message, file=self.message_stream)
        else:
            self._print(message, self.message_stream)

    def close(self, summary=()):
        """Finish the bar, then print the summary lines."""
        self._finish()
        for line in summary:
            self._print(line, self.message_stream)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._finish()
        return False

    def _finish(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        if self.end_time is None and self.start_time is not None:
            self.end_time = self.clock()

    # -- the estimates -----------------------------------------------------------------------
    def elapsed(self):
        """Seconds since start(), up to the end once closed."""
        if self.start_time is None:
            return 0.0
        return (self.end_time if self.end_time is not None else self.clock()) - self.start_time

    def rate(self):
        """Units per second (module docstring); None before the first update."""
        if self.first_time is None:
            return None
        now = self.clock()
        if self.done > self.first_done and now > self.first_time:
            return (self.done - self.first_done) / (now - self.first_time)
        span = self.first_time - self.start_time
        return (self.first_done - self.start_done) / span if span > 0 else None

    def eta(self):
        """Seconds left, or None when not yet known (or no total)."""
        rate = self.rate()
        if self.total is None or not rate:
            return None
        return max(self.total - self.done, 0) / rate

    def status(self):
        """``42% 0:12 elapsed, ~0:17 left`` (or ``1,024 steps, 0:12 elapsed`` without a total)."""
        elapsed = format_seconds(self.elapsed())
        if not self.total:
            return f"{self.done:,} {self.unit}, {elapsed} elapsed"
        percent = 100.0 * self.done / self.total
        return f"{percent:.0f}% {elapsed} elapsed, ~{format_seconds(self.eta())} left"

    @staticmethod
    def _print(line, stream):
        stream.write(line + "\n")
        stream.flush()


def finish(lines, progress=None, echo=print):
    """End long work with its summary ``lines``: through ``progress`` (its bar closed first) where
    there is one, else one ``echo`` a line."""
    if progress is not None:
        progress.close(lines)
    else:
        for line in lines:
            echo(line)
