"""Executors: a sweep is a map over independent runs.

    ex = make_executor(workers=2)                  # local process pool (default)
    ex = make_executor(dask="tcp://host:8786")     # a Dask distributed cluster
    for task, result in ex.map(run, tasks, label="sweep"):  # results as they finish
        ...

Every executor yields (task, result) pairs as runs complete and draws a
progress bar on stderr. The function must be importable by name (the
workers import atom_previz), and tasks / results are plain picklable data.
"""
from __future__ import annotations

import os
import sys
import time


class Progress:
    """A one-line progress bar on stderr: label [#####.....] done/total elapsed."""

    def __init__(self, total: int, label: str = "", stream=None, enabled: bool = True):
        self.total = max(0, int(total))
        self.label = label
        self.done = 0
        self.t0 = time.perf_counter()
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self._last = 0.0
        self._draw(force=True)

    def update(self, n: int = 1) -> None:
        self.done += n
        self._draw(force=self.done >= self.total)

    def _draw(self, force=False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        frac = self.done / self.total if self.total else 1.0
        end = "\n" if self.done >= self.total else ""
        tty = getattr(self.stream, "isatty", lambda: False)()
        if tty:
            if not force and now - self._last < 0.2:
                return
            prefix = "\r"
        else:  # a log file: one line per tenth, no carriage returns
            tenth = int(frac * 10)
            if not end and (tenth == getattr(self, "_tenth", -1) or self.done == 0):
                return
            self._tenth = tenth
            prefix, end = "", "\n"
        self._last = now
        width = 30
        bar = "#" * int(frac * width) + "." * (width - int(frac * width))
        self.stream.write(f"{prefix}{self.label:24s} [{bar}] {self.done}/{self.total} {now - self.t0:6.1f} s{end}")
        self.stream.flush()


class SerialExecutor:
    """Runs tasks one after another in this process (tests, debugging)."""

    name = "serial"

    def __init__(self, progress: bool = True):
        self.progress = progress

    def map(self, fn, tasks, label=""):
        tasks = list(tasks)
        bar = Progress(len(tasks), label, enabled=self.progress)
        for t in tasks:
            r = fn(t)
            bar.update()
            yield t, r

    def close(self):
        pass


class ProcessExecutor:
    """A local process pool (concurrent.futures), by default one worker per core."""

    name = "processes"

    def __init__(self, workers: int | None = None, progress: bool = True):
        import concurrent.futures as cf
        import multiprocessing as mp

        self.workers = workers or os.cpu_count() or 1
        ctx = mp.get_context("fork") if sys.platform.startswith("linux") else None
        self._pool = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
        self.progress = progress

    def map(self, fn, tasks, label=""):
        import concurrent.futures as cf

        tasks = list(tasks)
        bar = Progress(len(tasks), label, enabled=self.progress)
        futs = {self._pool.submit(fn, t): t for t in tasks}
        for f in cf.as_completed(futs):
            bar.update()
            yield futs[f], f.result()

    def close(self):
        self._pool.shutdown()


class DaskExecutor:
    """A Dask distributed cluster given by scheduler address (or an existing Client).

    The workers need atom_previz importable (the same package installed on
    each machine). Tasks are submitted all at once; Dask spreads them.
    """

    name = "dask"

    def __init__(self, address=None, client=None, progress: bool = True):
        from distributed import Client

        self._own = client is None
        self.client = client if client is not None else Client(address, timeout="30s")
        self.progress = progress

    def map(self, fn, tasks, label=""):
        from distributed import as_completed

        tasks = list(tasks)
        bar = Progress(len(tasks), label, enabled=self.progress)
        futs = self.client.map(fn, tasks, pure=False)
        index = {f.key: t for f, t in zip(futs, tasks)}
        for f in as_completed(futs):
            r = f.result()
            bar.update()
            yield index[f.key], r

    def close(self):
        if self._own:
            self.client.close()


def make_executor(workers: int | None = None, dask: str | None = None, serial: bool = False,
                  progress: bool = True):
    """Dask when a scheduler address is given, else a process pool (serial if asked or 1 worker)."""
    if dask:
        return DaskExecutor(dask, progress=progress)
    if serial or workers == 1:
        return SerialExecutor(progress=progress)
    return ProcessExecutor(workers, progress=progress)
