"""Host preparation in worker processes (TCUD shapes, static starts), and progress on stderr."""
from __future__ import annotations

import collections
import concurrent.futures
import itertools
import multiprocessing
import os
import pickle
import shutil
import tempfile
import weakref


def usable_cores() -> int:
    """The cores this process may run on (its affinity, where the OS keeps one; a process pinned
    with taskset has fewer than the machine)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def host_workers(workers: int | None) -> int:
    """The host processes asked for, or one a usable core where none was."""
    return workers or usable_cores()


def forks(workers: int) -> bool:
    """Whether `host_pool` gives a pool of this many workers."""
    return workers > 1 and "fork" in multiprocessing.get_all_start_methods()


def host_pool(workers: int, **kwargs):
    """A pool of `workers` processes for host preparation (TCUD shapes, static starts), or None
    where one worker is asked for or fork is missing. fork: the children run NumPy/SciPy only
    and never touch the parent's CUDA context, and unlike spawn it needs no __main__ guard in
    the user's script."""
    if not forks(workers):
        return None
    return concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"),
                                                  **kwargs)


KEPT_RUNNERS = 4  # the runners a worker keeps loaded (a preparation's solver as its basis changes)

_RUNNERS: collections.OrderedDict = collections.OrderedDict()  # a worker's loaded runners, by file


def _run_job(path: str, job):
    runner = _RUNNERS.pop(path, None)
    if runner is None:
        with open(path, "rb") as f:
            runner = pickle.load(f)
    _RUNNERS[path] = runner
    while len(_RUNNERS) > KEPT_RUNNERS:
        _RUNNERS.popitem(last=False)
    return runner.run(job)


class RunnerPool:
    """A `host_pool` whose jobs each go to one of several runners (objects with `run(job)`: a
    `prepare.LineSolver` for each model and basis of an identification), made before or after the
    pool: each runner is pickled once to a file of the pool's own folder and loaded once a worker.
    One pool's processes serve them all, where a pool each would fork as many again, and
    pickling a runner with every job would send its shapes (1.5 MB at the default mesh) again
    with every chunk."""

    def __init__(self, workers: int):
        self.workers = workers
        self._pool = host_pool(workers)
        self._dir = tempfile.mkdtemp(prefix="oclwarp-runners-")
        self._files = {}  # id(runner) -> (runner, file): the runner kept so that its id stays its own
        self._count = itertools.count()
        self._cleanup = weakref.finalize(self, shutil.rmtree, self._dir, True)

    @staticmethod
    def open(workers: int) -> "RunnerPool | None":
        """A pool of `workers` processes, or None where `host_pool` gives none."""
        return RunnerPool(workers) if forks(workers) else None

    def _file(self, runner) -> str:
        known = self._files.get(id(runner))
        if known is not None and known[0] is runner:
            return known[1]
        path = os.path.join(self._dir, f"{next(self._count)}.pickle")
        with open(path + ".part", "wb") as f:
            pickle.dump(runner, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(path + ".part", path)  # a worker never reads a file half-written
        self._files[id(runner)] = (runner, path)
        return path

    def map(self, runner, jobs, chunksize: int = 1) -> list:
        jobs = list(jobs)
        return list(self._pool.map(_run_job, itertools.repeat(self._file(runner), len(jobs)), jobs,
                                   chunksize=chunksize))

    def submit(self, runner, job) -> concurrent.futures.Future:
        return self._pool.submit(_run_job, self._file(runner), job)

    def close(self, wait: bool = True) -> None:
        self._pool.shutdown(wait=wait, cancel_futures=True)
        self._files.clear()
        self._cleanup()


def map_in_pool(fn, items, workers):
    """fn over independent items, in a `host_pool` where there are enough of them."""
    items = list(items)
    workers = min(host_workers(workers), len(items))
    pool = host_pool(workers) if len(items) >= 4 else None
    if pool is None:
        return [fn(x) for x in items]
    with pool:
        return list(pool.map(fn, items, chunksize=max(1, len(items) // (4 * workers))))


def progress_bar(**kwargs):
    """A tqdm bar on stderr, silent where stderr is no terminal (tqdm's disable=None)."""
    import sys

    from tqdm import tqdm

    return tqdm(file=sys.stderr, disable=None, dynamic_ncols=True, **kwargs)
