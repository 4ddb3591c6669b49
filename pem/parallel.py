"""joblib backends for chunked work (PEM frequency chunks, Monte Carlo batches, sweep speeds).

``loky`` (default) runs tasks in local worker processes. ``dask`` runs them on a
dask.distributed cluster through joblib's dask backend; :func:`dask_client` connects to
``address`` or starts a local cluster when none is given.

:func:`run_tasks` is the one way the package runs a list of tasks: in this process when
``n_jobs <= 1`` on loky, else through joblib, yielding results in task order as they finish (the
workers go on with the next tasks while the caller consumes a result, so a caller can reduce or
write what has finished while the rest computes).

joblib, tqdm and dask are imported where they are used: the command line reads
:func:`available_cores` from this module to build its parser, before any command runs.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Callable, Iterable, Iterator

from .case import ParameterError

__all__ = ["available_cores", "dask_client", "run_tasks", "runs_here"]


def available_cores() -> int:
    """The cores this process may run on: its CPU affinity where the system reports one, else
    the machine's count."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on this platform
        return os.cpu_count() or 1


def runs_here(n_jobs: int, backend: str = "loky") -> bool:
    """True when :func:`run_tasks` runs the tasks in this process, one after the other (a task
    may then show its own progress bar)."""
    return n_jobs <= 1 and backend == "loky"


def run_tasks(tasks: Iterable[tuple[Callable, tuple]], n_jobs: int = 1, backend: str = "loky",
              progress: bool = False, desc: str = "tasks", unit: str = "task",
              here_first: bool = False) -> Iterator:
    """Results of ``fn(*args)`` for each ``(fn, args)`` of ``tasks``, in task order.

    Parameters
    ----------
    tasks : iterable of (callable, tuple)
    n_jobs : int
        joblib workers; ``n_jobs <= 1`` with loky runs the tasks here, one after the other.
    backend : {"loky", "dask"}
        joblib backend ("dask" needs a running dask.distributed Client).
    progress : bool
        tqdm bar over the tasks (after 2 s).
    here_first : bool
        With loky and ``n_jobs >= 2``: run the first task in this process while the others run
        on ``n_jobs - 1`` worker processes (for a caller that would only wait: one worker fewer
        to start, one result fewer to send back). The results are the same.
    """
    tasks = list(tasks)

    def results():
        if runs_here(n_jobs, backend):
            yield from (fn(*args) for fn, args in tasks)
            return
        if here_first and backend == "loky" and len(tasks) > 1:
            yield from _here_and_on_workers(tasks, n_jobs - 1)
            return
        # a slow import, kept off the command line's start-up and error path
        from joblib import Parallel, delayed, parallel_config

        # parallel_config registers joblib's external "dask" backend on first use
        with parallel_config(backend=backend, n_jobs=n_jobs):
            yield from Parallel(return_as="generator")(delayed(fn)(*args) for fn, args in tasks)

    out = results()
    if progress:
        # a slow import, kept off the command line's start-up and error path
        from tqdm.auto import tqdm

        out = tqdm(out, total=len(tasks), desc=desc, unit=unit, delay=2.0)
    yield from out


def _here_and_on_workers(tasks, n_workers: int) -> Iterator:
    """The first task here, the others on a pool of ``n_workers`` loky processes of its own (not
    joblib's shared one, whose size and settings joblib manages; one BLAS thread each, as joblib
    sets for its workers), results in task order; a result is let go here once it is taken."""
    # a slow import, kept off the command line's start-up and error path
    from joblib.externals.loky import ProcessPoolExecutor

    threads = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    executor = ProcessPoolExecutor(max_workers=n_workers, env=threads)
    futures = [executor.submit(fn, *args) for fn, args in tasks[1:]]
    try:
        fn, args = tasks[0]
        yield fn(*args)
        for k in range(len(futures)):
            f, futures[k] = futures[k], None
            yield f.result()
    finally:
        for f in futures:
            if f is not None:
                f.cancel()
        executor.shutdown(wait=False)


@contextmanager
def dask_client(address: str | None = None, n_workers: int = 2):
    """A dask.distributed Client: of the cluster at ``address``, else of the one that dask's
    configuration names (``scheduler-address``, e.g. the environment's
    ``DASK_SCHEDULER_ADDRESS``), else of a local cluster of ``n_workers`` single-threaded
    workers."""
    try:  # an optional dependency, imported where it is used
        import dask
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ParameterError([("backend", "dask")], "needs dask.distributed (pip install 'pemvbi[dask]')") from None
    address = address or dask.config.get("scheduler-address", None)
    if address:
        client = Client(address)
        cluster = None
    else:
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
