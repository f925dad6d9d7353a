"""One seam for the harness's independent work: inline, on a local process pool, or on a
Dask `distributed` cluster.

    ex = make_executor("dask", scheduler="tcp://10.0.0.5:8786")   # or "local", workers=N
    for done in ex.map(tasks, desc="renders"):                    # as they complete
        ...

The work of a report or a grading run is a set of renders, each keyed by its cache entry:
our renders (harness.render_cache), Mitsuba components (harness.mitsuba.reference) and
grading calibrations (harness.grade.calibrate).  Each package lists the ones missing from
the caches with a `Planner` (harness.report.items.report_tasks, harness.grade.grade_tasks)
as `Task`s of plain picklable data (scene arrays, placed camera, Config, spp, seed, cache
folder; for Mitsuba the exported scene and its cache key, never a live mi.Scene); a worker
renders one and writes it into the cache atomically.  This module knows nothing of what
the tasks are and imports nothing of the harness.  The caller then runs exactly as it does
without an executor, every render a cache hit, so results are the same whichever executor
made them (every random number is seeded, and a render does not
depend on its thread count).  The caches must therefore be on a path every worker sees.

A task that raises is tried once more (on Dask: by the scheduler, on any worker; a worker
that dies mid-task has its tasks rescheduled); a task that fails twice is reported with its
label (scene / config) on stderr and in `failures`, never dropped.  With one local worker
nothing is pooled: `map` runs the tasks in this process, which is today's behaviour.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import sys
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

from tqdm import tqdm

from renderer import limits
from renderer.cli import stop_requested
from renderer.errors import UserError, printable

KINDS = ("local", "dask")
MAX_TRIES = 2  # a failed task is retried once
ENV_SCHEDULER = "DASK_SCHEDULER_ADDRESS"
CONNECT_TIMEOUT_S = 15


@dataclass(frozen=True)
class Task:
    """One unit of work: label (what a failure names, e.g. "CBbox / direct_light"), fn a
    module-level function (pickled by reference), args plain data."""

    label: str
    fn: Callable
    args: tuple = ()


@dataclass
class Done:
    """A finished task: its value, or after the last try the error ("Type: message")."""

    task: Task
    value: object = None
    error: str | None = None
    tries: int = 1

    @property
    def ok(self) -> bool:
        return self.error is None


def _describe(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


class Executor:
    """Common to every kind: the progress bar and the failure report around `_run`."""

    kind = "local"
    workers = 1

    def __init__(self) -> None:
        self.failures: list[Done] = []

    @property
    def parallel(self) -> bool:
        """Whether work leaves this process (then callers fill the caches first)."""
        return self.kind != "local" or self.workers > 1

    def map(self, tasks: Iterable[Task], desc: str = "tasks") -> Iterator[Done]:
        """Run every task; yield each as it completes, failures included."""
        tasks = list(tasks)
        bar = tqdm(total=len(tasks), desc=desc, unit="task", leave=False, dynamic_ncols=True,
                   disable=not tasks)
        try:
            for done in self._run(tasks):
                bar.update()
                bar.set_postfix_str(printable(done.task.label)[:40])
                if not done.ok:
                    self.failures.append(done)
                    tqdm.write(printable(f"harness.executor: {done.task.label} failed "
                                         f"after {done.tries} tries: {done.error}"),
                               file=sys.stderr)
                yield done
        finally:
            bar.close()

    def run_all(self, tasks: Iterable[Task], desc: str = "tasks") -> list[Done]:
        """map, collected in completion order."""
        return list(self.map(tasks, desc))

    def _run(self, tasks: list[Task]) -> Iterator[Done]:
        for task in tasks:
            for attempt in range(1, MAX_TRIES + 1):
                try:
                    yield Done(task, task.fn(*task.args), tries=attempt)
                    break
                except Exception as err:  # noqa: BLE001 - retried, then reported
                    stop = stop_requested()
                    if stop is not None:
                        raise stop() from err
                    if attempt == MAX_TRIES:
                        yield Done(task, error=_describe(err), tries=attempt)

    def close(self) -> None:
        """Release the pool or the cluster connection."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_THREADS: list[int] = []  # in a pool process: its share of the cores


def _pool_init(threads: int) -> None:
    """Each pool process gets its share of the cores (numba reads the variable on import,
    Mitsuba's pool is sized before its first render), so N processes do not each start one
    thread per core."""
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    _THREADS.append(threads)


class PoolExecutor(Executor):
    """A local pool of `workers` spawned processes (spawn: Mitsuba's and numba's threads do
    not survive a fork), at most `workers` tasks in flight.  A process that dies breaks the
    pool: a new one is started and the tasks that were in flight run again.  A task fails
    after MAX_TRIES exceptions of its own, or after being in flight in MAX_TRIES crashes."""

    def __init__(self, workers: int):
        super().__init__()
        self.workers = workers
        self.threads = max(1, (os.cpu_count() or 1) // workers)
        self._pool: cf.ProcessPoolExecutor | None = None

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = cf.ProcessPoolExecutor(
            self.workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_pool_init, initargs=(self.threads,))
        return self._pool

    def _run(self, tasks: list[Task]) -> Iterator[Done]:
        pool = self._pool or self._new_pool()
        queue = deque(range(len(tasks)))
        tries = dict.fromkeys(range(len(tasks)), 0)
        errors, crashes = dict(tries), dict(tries)
        pending: dict[cf.Future, int] = {}
        while queue or pending:
            while queue and len(pending) < self.workers:
                i = queue.popleft()
                tries[i] += 1
                pending[pool.submit(tasks[i].fn, *tasks[i].args)] = i
            finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            broken = any(isinstance(f.exception(), cf.process.BrokenProcessPool)
                         for f in finished)
            settled = [(f, pending.pop(f)) for f in (set(pending) if broken else finished)]
            for fut, i in settled:
                err = fut.exception() if fut.done() else None
                if fut.done() and err is None:
                    yield Done(tasks[i], fut.result(), tries=tries[i])
                    continue
                crash = err is None or isinstance(err, cf.process.BrokenProcessPool)
                count = crashes if crash else errors
                count[i] += 1
                if count[i] >= MAX_TRIES:
                    why = "a worker process died" if crash else _describe(err)
                    yield Done(tasks[i], error=why, tries=tries[i])
                else:
                    queue.appendleft(i)
            if broken:
                pool = self._new_pool()

    def close(self) -> None:
        """Shut the pool down; after SIGTERM or SIGINT its workers are stopped at once,
        not waited for: a worker does not get a signal sent to this process alone, and
        the task it runs (a trial of a bench, a 4,096-spp reference) may take minutes."""
        if self._pool is not None:
            if stop_requested() is not None:  # (Python 3.14's terminate_workers does this)
                for proc in list((getattr(self._pool, "_processes", None) or {}).values()):
                    proc.terminate()
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """Tasks on a Dask `distributed` cluster.  The scheduler retries a raising task once
    (`retries=1`) and reschedules the tasks of a worker that dies; the workers must see
    the same code and the same cache folders as this process."""

    kind = "dask"

    def __init__(self, client, *, owns_client: bool = True):
        super().__init__()
        self.client = client
        self._owns = owns_client
        self.workers = len(client.nthreads())

    def _run(self, tasks: list[Task]) -> Iterator[Done]:
        from distributed import as_completed  # deferred: dask is only needed for a cluster

        futures = {self.client.submit(t.fn, *t.args, pure=False, retries=MAX_TRIES - 1): t
                   for t in tasks}
        for fut in as_completed(futures):
            task = futures.pop(fut)
            try:
                value = fut.result()
            except Exception as err:  # noqa: BLE001 - after the scheduler's retry: reported
                yield Done(task, error=_describe(err), tries=MAX_TRIES)
            else:
                yield Done(task, value)
            fut.release()

    def close(self) -> None:
        if self._owns:
            self.client.close()


def make_executor(kind: str = "local", scheduler: str | None = None,
                  workers: int | None = None) -> Executor:
    """kind "local": `workers` processes on this machine (default 1: inline, no pool);
    kind "dask": a client of the scheduler at `scheduler` (or $DASK_SCHEDULER_ADDRESS),
    waiting until `workers` workers have joined when given."""
    if kind not in KINDS:
        raise UserError(f"unknown executor {kind!r}; use one of {', '.join(KINDS)}",
                        where="--executor")
    if workers is not None and workers < 1:
        raise UserError(f"must be >= 1, got {workers}", where="--workers")
    if kind == "local":
        if scheduler:
            raise UserError("only with --executor dask", where="--scheduler")
        return Executor() if (workers or 1) == 1 else PoolExecutor(workers)
    address = scheduler or os.environ.get(ENV_SCHEDULER)
    if not address:
        raise UserError(f"--executor dask needs --scheduler tcp://HOST:PORT or "
                        f"${ENV_SCHEDULER}", where="--scheduler")
    from distributed import Client  # deferred: dask is only needed for a cluster

    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as err:
        raise UserError(f"cannot reach the Dask scheduler at {address} ({err})",
                        where="--scheduler") from None
    if workers:
        try:
            client.wait_for_workers(workers, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError:
            client.close()
            raise UserError(f"fewer than {workers} workers joined {address} within "
                            f"{CONNECT_TIMEOUT_S} s", where="--workers") from None
    return DaskExecutor(client)


def add_arguments(parser) -> None:
    """--executor, --scheduler, --workers on a CLI's argparse parser."""
    parser.add_argument("--executor", choices=KINDS, default="local",
                        help="where renders run: local processes (default) or a Dask cluster")
    parser.add_argument("--scheduler", metavar="ADDR",
                        help=f"Dask scheduler, tcp://HOST:PORT (default ${ENV_SCHEDULER})")
    parser.add_argument("--workers", type=limits.flag("--workers"), metavar="N",
                        help="local: processes (default 1, in this process); dask: wait "
                             "for N workers")


def from_args(args) -> Executor:
    return make_executor(args.executor, args.scheduler, args.workers)


# -- what the packages plan with ------------------------------------------------------------

def worker_threads() -> int | None:
    """In a pool process: its share of the cores (to size Mitsuba's pool); else None."""
    return _THREADS[0] if _THREADS else None


@dataclass
class Planner:
    """Collects tasks, one per cache entry, skipping entries already present: what
    harness.report and harness.grade build their task lists with."""

    tasks: list[Task] = field(default_factory=list)
    seen: set[str] = field(default_factory=set)

    def add(self, key: str, present: bool, task: Task) -> None:
        if key not in self.seen:
            self.seen.add(key)
            if not present:
                self.tasks.append(task)


def prefetch(executor: Executor, tasks: list[Task], desc: str) -> list[Done]:
    """Run `tasks` when the executor is parallel (else the caller renders as it goes);
    returns the failures, already reported."""
    if not executor.parallel or not tasks:
        return []
    return [d for d in executor.map(tasks, desc) if not d.ok]
