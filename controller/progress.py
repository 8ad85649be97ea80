"""Progress of the long `hoistctl` study commands on stderr: a rich bar with done / total / ETA on a
terminal, plain lines such as ``reproduce: 12/40 runs, 45 s elapsed, ETA 90 s`` otherwise (a log file,
CI, a pipe), at most one line every `min_interval_s` and always the final one.

Offline tools only: the real-time path never imports this module. Not RT-safe.
"""
from __future__ import annotations

import sys
import time
from contextlib import contextmanager


def plain_line(command: str, label: str, done: int, total: int | None, elapsed_s: float) -> str:
    """One progress line: done / total, elapsed and the ETA from the mean time per item so far
    (no ETA while the total is unknown or nothing is done). Not RT-safe."""
    if total is None:
        return f"{command}: {done} {label}, {elapsed_s:.0f} s elapsed"
    line = f"{command}: {done}/{total} {label}, {elapsed_s:.0f} s elapsed"
    if 0 < done < total:
        line += f", ETA {elapsed_s / done * (total - done):.0f} s"
    return line


class _Plain:
    """Rate-limited plain lines for a stream that is not a terminal."""

    def __init__(self, command: str, stream, min_interval_s: float, clock):
        self.command, self.stream, self.min_interval_s, self.clock = command, stream, min_interval_s, clock
        self.tasks: list[dict] = []
        self.last_line_t = None
        self.last_tick_t = clock()

    def add(self, label: str, total: int | None = None, start: float | None = None):
        """A task counted from `start` (default now); returns its advance() callable."""
        task = {"label": label, "total": total, "done": 0, "t0": self.clock() if start is None else start,
                "printed": None}
        self.tasks.append(task)

        def advance(*_):
            now = self.clock()
            task["done"] += 1
            self.last_tick_t = now
            if self.last_line_t is None or now - self.last_line_t >= self.min_interval_s:
                self._print(task, now)
        return advance

    def _print(self, task: dict, now: float) -> None:
        total = task["total"] if task["total"] is None else max(task["total"], task["done"])
        print(plain_line(self.command, task["label"], task["done"], total, now - task["t0"]),
              file=self.stream, flush=True)
        self.last_line_t, task["printed"] = now, task["done"]

    def finish(self) -> None:
        """The final line of every task whose last count was not printed yet."""
        for task in self.tasks:
            if task["done"] and task["printed"] != task["done"]:
                self._print(task, self.last_tick_t)


class _Rich:
    """A rich bar per task on a terminal (the bar disappears when the command ends)."""

    def __init__(self, bar):
        self.bar = bar
        self.last_tick_t = time.monotonic()

    def add(self, label: str, total: int | None = None, start: float | None = None):
        task = self.bar.add_task(label, total=total)

        def advance(*_):
            self.bar.advance(task)
        return advance


@contextmanager
def progress(command: str, stream=None, *, min_interval_s: float = 5.0, clock=time.monotonic):
    """Progress board of `command` on `stream` (default stderr); ``board.add(label, total)`` returns the
    callable to call once per finished item. Not RT-safe."""
    stream = sys.stderr if stream is None else stream
    if getattr(stream, "isatty", lambda: False)():
        from rich.console import Console
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                   TimeRemainingColumn)

        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      TextColumn("ETA"), TimeRemainingColumn(), console=Console(file=stream),
                      transient=True) as bar:
            yield _Rich(bar)
        return
    board = _Plain(command, stream, min_interval_s, clock)
    try:
        yield board
    finally:
        board.finish()
