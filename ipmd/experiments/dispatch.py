"""Dispatch of a sweep's jobs: in this process, on loky's process pool (joblib's) or on a Dask
cluster, with each result stored as it arrives (:func:`run_all`). An exception or interrupt in
the caller (Ctrl-C, SIGTERM under the CLI) stops every worker before it propagates; a worker
ignores Ctrl-C (the sweep's process handles it), and a dead worker is one line
(:class:`WorkerDied`)."""

from __future__ import annotations

import itertools
import os
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from .jobs import execute
from .store import store_run

__all__: list[str] = []


def run_all(jobs_to_run: list[dict], out: Path, workers: int, scheduler: str | None, desc: str,
             disable: bool | None) -> None:
    """Dispatch the jobs and store each result as it arrives, with a progress bar (tqdm's
    ``disable``: None, only on a terminal); print the first note about each f* entry a worker did not use."""
    bar = tqdm(total=len(jobs_to_run), desc=desc, disable=disable, unit="run")
    noted: set[str] = set()

    def store(result: dict) -> None:
        note = result.get("note")
        if note is not None and note[0] not in noted:  # (file, reason): the first of each file's
            noted.add(note[0])
            bar.write(f"{desc}: {note[0]} {note[1]}; f* is recomputed", file=sys.stderr)
        store_run(out, result)
        bar.update()

    try:
        _dispatch(jobs_to_run, out, workers, scheduler, store)
    finally:
        bar.close()


class WorkerDied(Exception):
    """A worker process of the pool died (killed, out of memory): the pool is stopped."""


def _cores() -> int:
    """The cores this process may use (affinity and cgroup quotas, as loky counts them)."""
    from joblib.externals.loky import cpu_count

    return max(int(cpu_count()), 1)


def n_workers(jobs: int, runs: int) -> int:
    """The worker processes to start: min(jobs, runs, cores), every core for jobs = −1."""
    cores = _cores()
    return max(1, min(cores if jobs == -1 else jobs, runs, cores))


def _dispatch(jobs_to_run: list[dict], out: Path, workers: int, scheduler: str | None,
              store: Callable[[dict], None]) -> None:
    """Run the jobs, passing each result to ``store`` (in this process) as it arrives."""
    if scheduler is not None:
        return _dispatch_dask(jobs_to_run, out, workers, scheduler, store)
    if workers == 1:
        for job in jobs_to_run:
            store(execute(job, str(out)))
        return None
    return _dispatch_loky(jobs_to_run, out, workers, store)


def _worker_start() -> None:
    """In each loky worker: Ctrl-C at a terminal signals the whole process group; the sweep's
    process handles it (and stops the workers), so a worker ignores it instead of dying with
    a traceback part way through a run."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _dispatch_loky(jobs_to_run: list[dict], out: Path, workers: int, store: Callable[[dict], None]) -> None:
    """On loky's reusable process pool (joblib's), with at most two runs a worker in flight (so a
    large sweep holds no million futures, and an interrupt finds few to drop)."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from joblib.externals.loky import get_reusable_executor
    from joblib.externals.loky.process_executor import BrokenProcessPool

    executor = get_reusable_executor(max_workers=workers, timeout=300, initializer=_worker_start)
    try:
        queue, pending = iter(jobs_to_run), set()
        for job in itertools.islice(queue, 2 * workers):
            pending.add(executor.submit(execute, job, str(out)))
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                store(future.result())
                for job in itertools.islice(queue, 1):
                    pending.add(executor.submit(execute, job, str(out)))
    except BrokenProcessPool as error:  # loky's TerminatedWorkerError among them, from a result or a submit
        _stop_loky(executor)
        raise WorkerDied(_died(error)) from None
    except BaseException:
        _stop_loky(executor)
        raise


@contextmanager
def quiet_trackers() -> Iterator[None]:
    """Within: processes started inherit ``PYTHONWARNINGS`` that silence the resource trackers'
    "leaked semaphore" warnings, which they print at exit after the pool's workers were killed
    (the trackers then free those semaphores themselves)."""
    previous = os.environ.get("PYTHONWARNINGS")
    quiet = "ignore:resource_tracker:UserWarning"
    os.environ["PYTHONWARNINGS"] = quiet if not previous else f"{previous},{quiet}"
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("PYTHONWARNINGS", None)
        else:
            os.environ["PYTHONWARNINGS"] = previous


def _died(error: BaseException) -> str:
    """One line for a dead worker: loky's several lines end with the workers' exit codes."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    codes = next((line for line in reversed(lines) if "exit code" in line), "")
    detail = f"; {codes[0].lower()}{codes[1:]}" if codes else ""
    return f"a worker process died (killed, or out of memory{detail})"


def _stop_loky(executor: Any) -> None:  # a loky executor (no annotations)
    """Kill the workers and wait until they are gone; the runs not started fail with them.
    (Cancelling the futures first would crash loky's manager thread, which then never kills
    the workers, and the interpreter's exit would wait on them for ever.)"""
    import threading
    import warnings

    hook = threading.excepthook

    # loky's manager thread may trip over the runs it is told to drop
    def quiet(arguments: threading.ExceptHookArgs) -> None:
        if arguments.thread is None or arguments.thread.name != "ExecutorManagerThread":
            hook(arguments)

    threading.excepthook = quiet
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            executor.shutdown(wait=True, kill_workers=True)
    finally:
        threading.excepthook = hook


def _dispatch_dask(jobs_to_run: list[dict], out: Path, workers: int, scheduler: str,
                   store: Callable[[dict], None]) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as error:
        raise ModuleNotFoundError(f"scheduler {scheduler!r} needs dask.distributed, which is not installed "
                                  f"({error}): pip install ipmd[dask]", name="dask") from None
    import logging

    cluster = client = None
    futures = []
    try:
        if scheduler == "local":
            with _interrupts_blocked():  # its processes ignore Ctrl-C: this process stops them
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        else:
            client = Client(scheduler)
        futures = [client.submit(_dask_execute, job, str(out), pure=False) for job in jobs_to_run]
        for future in as_completed(futures):
            try:
                result = future.result()
            except Exception as error:
                if type(error).__name__ == "KilledWorker":
                    raise WorkerDied(f"a Dask worker died running a run ({' '.join(str(error).split())})") from None
                raise
            store(result)
    finally:
        _stop_dask(client, cluster, futures)


@contextmanager
def _interrupts_blocked() -> Iterator[None]:
    """Within: SIGINT ignored, so that the processes started meanwhile ignore it for good (a
    terminal's Ctrl-C signals the whole process group, and a Dask worker would die of it with
    a page of traceback; this process stops them), and blocked, so that a Ctrl-C meanwhile
    stays pending (Linux keeps a blocked signal even when ignored) and is raised on leaving."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _stop_dask(client: Any, cluster: Any, futures: Any) -> None:  # distributed's objects (no annotations)
    """Cancel the futures, close the client and the local cluster (its processes), with
    distributed's loggers silenced meanwhile (closing a cluster mid-run logs dozens of lines)."""
    import logging

    loggers = [logging.getLogger(name) for name in ("distributed", "tornado", "asyncio")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        if client is not None:
            if futures:
                try:
                    client.cancel(futures, force=True)
                except Exception:  # a client whose connection is gone has nothing to cancel
                    pass
            client.close()
        if cluster is not None:
            cluster.close()
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


def _dask_execute(job: dict, out: str) -> dict:
    from dask.distributed import get_worker

    return execute({**job, "worker": get_worker().address}, out)
