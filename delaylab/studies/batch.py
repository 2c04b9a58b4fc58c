"""Many independent runs in parallel: jobs in, results out, in job order.

Runs go to a local process pool, or to an existing Dask distributed cluster when a scheduler
address is given (its workers need delaylab installed and the scenarios' files at the same paths).
The local pool forks on Linux after ``lockstep.warm_up``, so its workers start with the compiled
loop loaded.  With a log, every finished result is appended to a JSONL file at once, one line
``{"key": <job key>, **result}`` per job, and a later batch with the same log runs only the jobs
it does not hold: an interrupted batch resumes without redoing finished work.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from delaylab.core.extras import require
from delaylab.runners import lockstep


@dataclass(frozen=True)
class Job:
    """One call ``fn(*args)`` of a batch; ``key`` names it (a str when the batch is logged)."""

    key: Hashable
    args: tuple


@dataclass(frozen=True)
class Engine:
    """Where a batch runs: ``jobs`` local worker processes (0 = one per core), or a Dask ``scheduler``."""

    jobs: int = 0
    scheduler: str | None = None


class Progress(Protocol):
    def start(self, total: int, done: int) -> None: ...

    def advance(self) -> None: ...

    def close(self) -> None: ...


class Bar:
    """A tqdm progress bar of runs."""

    def __init__(self, desc: str):
        self.desc, self.bar = desc, None

    def start(self, total: int, done: int) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=done, unit="run", desc=self.desc)

    def advance(self) -> None:
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


class Counter:
    """A line ``label: i/n runs`` on stderr every ``every`` runs and at the last."""

    def __init__(self, label: str, every: int = 20):
        self.label, self.every = label, every
        self.done = self.total = 0

    def start(self, total: int, done: int) -> None:
        self.total, self.done = total, done

    def advance(self) -> None:
        self.done += 1
        if self.done % self.every == 0 or self.done == self.total:
            print(f"{self.label}: {self.done}/{self.total} runs", file=sys.stderr, flush=True)

    def close(self) -> None:
        pass


def fork_context():
    """Linux's fork start method, named (Python 3.14 defaults to forkserver): workers then start with what the
    parent loaded, the compiled lockstep loop among it (lockstep.warm_up).  Elsewhere the platform's default."""
    import multiprocessing

    return multiprocessing.get_context("fork") if sys.platform == "linux" else None


def read_log(path: Path) -> dict[str, dict]:
    """The logged lines by key; a later line for a key replaces an earlier one."""
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut by an interruption; that job is redone
            done[row["key"]] = row
    return done


def _close_cut_line(path: Path) -> None:
    """End the line an interruption cut short, so that new lines start clean."""
    if path.exists() and path.stat().st_size and not path.read_bytes().endswith(b"\n"):
        with path.open("a") as f:
            f.write("\n")


def _ignore_sigint() -> None:
    """A local worker leaves Ctrl-C to the parent, which stops it: no traceback from every worker."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextmanager
def _sigint_held():
    """Hold Ctrl-C while the pool's workers fork: they inherit the hold and end it once they ignore Ctrl-C;
    one pressed meanwhile is raised in the parent when its hold ends."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


@contextmanager
def _sigpipe_ignored():
    """Python's default, in the main thread: a write to a closed pipe fails instead of ending the process
    (the ``delaylab`` command sets SIGPIPE's default so that ``delaylab run | head`` ends quietly)."""
    if not hasattr(signal, "SIGPIPE") or threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGPIPE, before)


def _end_now(pool: ProcessPoolExecutor) -> None:
    """End the pool's workers mid-run and drop its queued jobs (the workers' jobs are redone on resume)."""
    workers = list((pool._processes or {}).values())  # Python < 3.14 has no public way to end them
    # The pool's threads may still write to the ended workers' pipe: it ignores the EPIPE, unless SIGPIPE kills.
    with _sigpipe_ignored():
        for w in workers:
            w.terminate()
        pool.shutdown(wait=True, cancel_futures=True)  # waits for those threads


def _submitter(engine: Engine, n_jobs: int):
    """(close, stop, submit, as_completed) of a Dask client or of a local process pool.

    ``close`` waits for the running jobs; ``stop`` ends them now (Ctrl-C).
    """
    if engine.scheduler:
        require("dask", f"a sweep on a Dask cluster (--scheduler {engine.scheduler})", "distributed")
        from distributed import Client
        from distributed import as_completed as dask_completed

        client = Client(engine.scheduler)
        return client.close, client.close, client.submit, dask_completed  # closing releases its futures
    workers = min(engine.jobs or os.cpu_count() or 1, n_jobs)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=fork_context(), initializer=_ignore_sigint)
    return (lambda: pool.shutdown(cancel_futures=True)), (lambda: _end_now(pool)), pool.submit, as_completed


def _append_line(f, line: str) -> None:
    """One unbuffered write per line: Ctrl-C falls before or after it, so a line is whole or absent."""
    data = (line + "\n").encode()
    while data:
        data = data[f.write(data):]


def run(fn: Callable, jobs: Sequence[Job], engine: Engine = Engine(), *, warm_up=None,
        progress: Progress | None = None, log: Path | None = None) -> list[Any]:
    """``[fn(*job.args) for job in jobs]``, computed in parallel.

    ``warm_up``: a scenario whose lockstep loop is compiled before a local pool forks.  ``log``: the JSONL
    file to resume from and append to; ``fn`` must then return a JSON-serialisable dict, and a job found in
    the log gives the logged line without its key.
    """
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("batch: every job needs its own key")
    logged = {}
    if log is not None:
        logged = {k: {f: v for f, v in row.items() if f != "key"} for k, row in read_log(log).items()}
        _close_cut_line(log)
    results = {j.key: logged[j.key] for j in jobs if j.key in logged}
    todo = [j for j in jobs if j.key not in results]
    if todo:
        if not engine.scheduler and warm_up is not None:
            lockstep.warm_up(warm_up)  # the pool's workers fork from here with the compiled loop loaded
        close, stop, submit, completed = _submitter(engine, len(todo))
        started = interrupted = False
        try:
            with _sigint_held():  # a local pool forks its workers at the first submit
                futures = {submit(fn, *j.args): j for j in todo}
            if progress is not None:
                progress.start(len(jobs), len(jobs) - len(todo))
                started = True
            with log.open("ab", buffering=0) if log is not None else nullcontext() as f:
                for fut in completed(list(futures)):
                    job = futures[fut]
                    results[job.key] = fut.result()
                    if f is not None:
                        _append_line(f, json.dumps({"key": job.key, **results[job.key]}))
                    if progress is not None:
                        progress.advance()
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            if started:
                progress.close()  # before anything else is printed, on a line of its own
            (stop if interrupted else close)()
    return [results[k] for k in keys]
