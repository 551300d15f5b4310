"""Study points run in a process pool (spawned workers, so a point's
numba and matplotlib state never leaks into another), with a progress bar
on a terminal.  A point whose worker process dies becomes a row with its
error; the other points still run."""
from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable

from tqdm import tqdm


def make_pool(jobs: int) -> ProcessPoolExecutor:
    """A pool of `jobs` spawned workers, for several run_points calls."""
    return ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"))


def run_points(fn: Callable[..., dict], args: list[tuple], jobs: int = 2, progress: bool = False,
               desc: str = "points", failed: Callable[[int, BaseException], dict] | None = None,
               pool: ProcessPoolExecutor | None = None) -> list[dict]:
    """[fn(*a) for a in args], `jobs` at a time, in the order of args.
    fn must return a row and never raise; failed(i, e) makes the row of a
    point whose worker died (default: {"error": ...}).  pool: workers
    (make_pool) to use instead of a pool of this call's own."""
    rows: list[dict | None] = [None] * len(args)
    bar = None
    if progress:
        bar = tqdm(total=len(args), desc=desc, unit="point")
    try:
        if jobs == 1 or len(args) <= 1:
            for i, a in enumerate(args):
                rows[i] = fn(*a)
                if bar is not None:
                    bar.update(1)
        else:
            own = pool is None
            ex = make_pool(min(jobs, len(args))) if own else pool
            try:
                futs = {ex.submit(fn, *a): i for i, a in enumerate(args)}
                for fu in as_completed(futs):
                    i = futs[fu]
                    try:
                        rows[i] = fu.result()
                    except BaseException as e:   # the worker process itself died
                        rows[i] = (failed(i, e) if failed is not None
                                   else {"error": f"{type(e).__name__}: {e}"})
                    if bar is not None:
                        bar.update(1)
            finally:
                if own:
                    ex.shutdown()
    finally:
        if bar is not None:
            bar.close()
    return rows
