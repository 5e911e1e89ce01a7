"""Host preparation in worker processes (TCUD shapes, static starts), and progress on stderr."""
from __future__ import annotations

import concurrent.futures
import multiprocessing
import os


def host_pool(workers: int, **kwargs):
    """A pool of `workers` processes for host preparation (TCUD shapes, static starts), or None
    where one worker is asked for or fork is missing. fork: the children run NumPy/SciPy only
    and never touch the parent's CUDA context, and unlike spawn it needs no __main__ guard in
    the user's script."""
    if workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return None
    return concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"),
                                                  **kwargs)


def map_in_pool(fn, items, workers):
    """fn over independent items, in a `host_pool` where there are enough of them."""
    items = list(items)
    workers = min(workers or os.cpu_count() or 1, len(items))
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
