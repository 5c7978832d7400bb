"""One executor for every study's cases: in-process, local processes or a Dask cluster.

A study is a list of independent cases (scenario x controller, Monte Carlo seeds) and a
module-level function that turns one case into one result. :func:`run_cases` runs them

- in the calling process (``jobs=1``: no pool, for debugging, profiling and tests);
- in local worker processes (default, ``concurrent.futures.ProcessPoolExecutor`` with
  ``jobs`` workers, default ``os.cpu_count()``);
- on a Dask distributed cluster (``scheduler="tcp://host:port"``; needs the ``cluster``
  extra, ``pip install -e '.[cluster]'``, and the package installed on the workers).

and returns the results in the order of the cases, whichever finished first: with a
deterministic ``fn`` the list is the same from all three. A case whose ``fn`` raises gives
a :class:`CaseFailure` in its place and the other cases go on. A local worker process that
dies (segfault in a native solver, out of memory) breaks the pool: the cases it was running
are run again one at a time in a fresh pool, so the one that kills its worker becomes a
:class:`CaseFailure` and the others their own result (not a failure that depends on which
cases happened to share the pool at that moment); the remaining cases go on in a new pool.
On Dask, the scheduler re-runs a task whose worker died and gives up after
``distributed.scheduler.allowed-failures`` attempts (``KilledWorker``, a CaseFailure too).

Progress (:class:`wievle_ocp.progress.Progress`) is reported as cases complete.
"""

from __future__ import annotations

import os
import pickle
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from wievle_ocp.progress import Progress

CLUSTER_HINT = "install the cluster extra: pip install -e '.[cluster]'"


@dataclass(frozen=True)
class CaseFailure:
    """The result of a case that did not produce one.

    Attributes
    ----------
    case_index : int
        Position of the case in the ``cases`` given to :func:`run_cases`.
    error : str
        ``"TypeName: message"`` of the exception (``BrokenProcessPool: ...`` when the case
        killed its worker process).
    """

    case_index: int
    error: str


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def run_cases(fn: Callable[[Any], Any], cases: Sequence[Any], *, jobs: int | None = None,
              scheduler: str | None = None, label: str = "cases",
              describe: Callable[[Any], str] = str) -> list[Any]:
    """Apply ``fn`` to every case; results in the order of ``cases``.

    Parameters
    ----------
    fn : callable
        ``fn(case) -> result``; a module-level (picklable) function unless ``jobs=1``.
        Results must be picklable too.
    cases : sequence
        The cases, each passed to ``fn`` as its only argument.
    jobs : int, optional
        Local worker processes (default ``os.cpu_count()``, at most one per case);
        ``1`` runs every case in this process, one after the other. Not with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``"tcp://host:port"``, anything
        ``dask.distributed.Client`` accepts): the cases run on that cluster.
    label : str
        Name of the batch in the progress output.
    describe : callable
        ``describe(case) -> str``, the progress output's name of a finished case.

    Returns
    -------
    list
        ``fn(cases[i])`` at position i, or :class:`CaseFailure` for a case that raised
        or whose worker died.

    Raises
    ------
    ValueError
        ``jobs`` < 1, or both ``jobs`` and ``scheduler`` given.
    TypeError
        ``fn`` cannot be pickled for the workers.
    ImportError
        ``scheduler`` given without Dask installed (the message says what to install).
    """
    cases = list(cases)
    if jobs is not None and jobs < 1:
        raise ValueError(f"jobs: must be >= 1, got {jobs}")
    if jobs is not None and scheduler is not None:
        raise ValueError("jobs and scheduler: give one (the cluster decides its workers)")
    jobs = min(jobs or os.cpu_count() or 1, max(1, len(cases)))
    results: list[Any] = [None] * len(cases)
    with Progress(len(cases), label) as progress:
        def finish(index: int, result: Any) -> None:
            results[index] = result
            failed = " (failed)" if isinstance(result, CaseFailure) else ""
            progress.advance(describe(cases[index]) + failed)

        if scheduler is not None:
            _run_dask(fn, cases, scheduler, finish)
        elif jobs == 1:
            for index, case in enumerate(cases):
                try:
                    result = fn(case)
                except Exception as exc:  # a failing case is a result, the others go on
                    result = CaseFailure(index, _error_text(exc))
                finish(index, result)
        else:
            _check_picklable(fn)
            _run_local(fn, cases, jobs, finish)
    return results


def _check_picklable(fn: Callable[[Any], Any]) -> None:
    try:
        pickle.dumps(fn)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        raise TypeError(f"fn: {fn!r} cannot be sent to worker processes (use a module-level "
                        f"function, or jobs=1): {exc}") from exc


def _run_local(fn: Callable[[Any], Any], cases: list[Any], jobs: int,
               finish: Callable[[int, Any], None]) -> None:
    """Run every case in process pools, re-creating the pool after a worker died."""
    queue = deque(range(len(cases)))
    while queue:
        for index in _pool_pass(fn, cases, queue, jobs, finish):
            # One of these killed the pool; alone, each either gives its result or dies.
            if _pool_pass(fn, cases, deque([index]), 1, finish):
                finish(index, CaseFailure(index, "BrokenProcessPool: the worker process "
                                                 "died running this case"))


def _pool_pass(fn: Callable[[Any], Any], cases: list[Any], queue: deque[int], jobs: int,
               finish: Callable[[int, Any], None]) -> list[int]:
    """Run cases from ``queue`` in one pool until it is empty or the pool breaks.

    At most ``jobs`` cases are in flight, so a break loses only those that were running.

    Returns
    -------
    list of int
        Indices of the cases lost when a worker died (empty if none did).
    """
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        running: dict[Future[Any], int] = {}
        while queue or running:
            while queue and len(running) < jobs:
                index = queue.popleft()
                running[pool.submit(fn, cases[index])] = index
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            lost = []
            for future in done:
                index = running.pop(future)
                try:
                    result = future.result()
                except BrokenProcessPool:
                    lost.append(index)
                    continue
                except Exception as exc:  # raised by fn (or its result did not pickle)
                    result = CaseFailure(index, _error_text(exc))
                finish(index, result)
            if lost:
                return sorted(lost + list(running.values()))
    return []


def _run_dask(fn: Callable[[Any], Any], cases: list[Any], scheduler: str,
              finish: Callable[[int, Any], None]) -> None:
    """Submit every case to the Dask scheduler at ``scheduler``; finish them as they come."""
    # deferred: dask is optional (the cluster extra) and takes ~1 s to import, which only a
    # run on a cluster should pay
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise ImportError(CLUSTER_HINT) from exc
    with Client(scheduler) as client:
        # pure=False: equal cases are still separate tasks, one per position.
        futures = client.map(fn, cases, pure=False)
        index = {future.key: i for i, future in enumerate(futures)}
        for future in as_completed(futures):
            i = index[future.key]
            try:
                result = future.result()
            except Exception as exc:  # re-raised from the worker: a failing case
                result = CaseFailure(i, _error_text(exc))
            finish(i, result)
