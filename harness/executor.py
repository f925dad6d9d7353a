"""One seam for the harness's independent work: inline, on a local process pool, or on a
Dask `distributed` cluster.

    ex = make_executor("dask", scheduler="tcp://10.0.0.5:8786")   # or "local", workers=N
    for done in ex.map(tasks, desc="renders"):                    # as they complete
        ...

The work of a report or a grading run is a set of renders, each keyed by its cache entry:
our renders (harness.render_cache), Mitsuba components (harness.reference) and grading
calibrations (harness.calibrate).  `report_tasks` and `grade_tasks` list the ones missing
from the caches as `Task`s of plain picklable data (scene arrays, placed camera, Config,
spp, seed, cache folder; for Mitsuba the exported scene and its cache key, never a live
mi.Scene); a worker renders one and writes it into the cache atomically.  The caller then
runs exactly as it does without an executor, every render a cache hit, so results are the
same whichever executor made them (every random number is seeded, and a render does not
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
from pathlib import Path

from tqdm import tqdm

from renderer.errors import UserError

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
                bar.set_postfix_str(done.task.label[:40])
                if not done.ok:
                    self.failures.append(done)
                    tqdm.write(f"harness.executor: {done.task.label} failed after "
                               f"{done.tries} tries: {done.error}", file=sys.stderr)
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
        if self._pool is not None:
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
        from distributed import as_completed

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
    from distributed import Client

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
    parser.add_argument("--workers", type=int, metavar="N",
                        help="local: processes (default 1, in this process); dask: wait "
                             "for N workers")


def from_args(args) -> Executor:
    return make_executor(args.executor, args.scheduler, args.workers)


# -- what must not depend on the executor -------------------------------------------------

# Fields of report.json / grades.json that record how, where and when a run happened (wall
# clock, cache state, host), not what it found; everything else is the same byte for byte
# whichever executor ran the renders.
VOLATILE_KEYS = frozenset({
    "generated", "command", "environment", "bench", "estimate", "estimate_seconds",
    "seconds", "load_seconds", "mrays_per_s", "time_ratio", "efficiency_ratio",
    "cache", "output_cache", "ours_cache", "phases", "elapsed_before"})


def stable_json(obj, volatile: frozenset[str] = VOLATILE_KEYS) -> str:
    """obj (a parsed report.json or grades.json) as canonical JSON without `volatile` keys:
    the text two runs on different executors must agree on exactly."""
    import json

    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if k not in volatile}
        if isinstance(v, list):
            return [strip(x) for x in v]
        return v

    return json.dumps(strip(obj), indent=1, sort_keys=True, allow_nan=True)


# -- worker side: one cache entry per task -------------------------------------------------

_ACCELS: dict[str, object] = {}  # per worker process, by scene digest: built once


def _accel(scene, digest: str):
    from renderer.accel import build_accel

    if digest not in _ACCELS:
        if len(_ACCELS) >= 4:
            _ACCELS.pop(next(iter(_ACCELS)))
        _ACCELS[digest] = build_accel(scene)
    return _ACCELS[digest]


def render_ours_task(scene, camera, config, shading: str, folder: str) -> str:
    """Our render into the render cache at `folder`; returns its key."""
    from harness.render_cache import RenderCache

    cache = RenderCache(folder)
    cache.render(scene, config, accel=_accel(scene, cache.scene_digest(scene)),
                 camera=camera, shading=shading)
    return cache.key(scene, config, shading, camera)


def reference_task(export, seed: int, key: str, config, cache_dir: str) -> str:
    """One Mitsuba component into the reference cache; returns its key."""
    from harness.reference import render_component

    if _THREADS:
        import drjit

        from harness.mitsuba import import_mitsuba

        import_mitsuba()  # sets up Dr.Jit's LLVM first
        drjit.set_thread_count(_THREADS[0])
    render_component(export, seed, key, config, Path(cache_dir))
    return key


def calibration_task(scene, config, k: int, cache_dir: str) -> str:
    """The grader's K replicate renders into cache_dir/calibration; returns the key."""
    from harness.calibrate import calibrate
    from harness.render_cache import scene_digest

    cal = calibrate(scene, config, k=k, cache_dir=cache_dir,
                    accel=_accel(scene, scene_digest(scene)))
    return cal.key


# -- client side: what is missing ----------------------------------------------------------

@dataclass
class _Planner:
    """Collects tasks, one per cache entry, skipping entries already present."""

    tasks: list[Task] = field(default_factory=list)
    seen: set[str] = field(default_factory=set)

    def add(self, key: str, present: bool, task: Task) -> None:
        if key not in self.seen:
            self.seen.add(key)
            if not present:
                self.tasks.append(task)

    def references(self, label: str, scene, camera, config, cache_dir: Path) -> None:
        from harness.reference import component_exports

        for export, seed, key in component_exports(scene, camera, config):
            self.add(key, (cache_dir / f"{key}.exr").is_file(),
                     Task(f"{label} (Mitsuba {config.spp} spp)", reference_task,
                          (export, seed, key, config, str(cache_dir))))


def report_tasks(works, ctx) -> list[Task]:
    """The renders of a report (harness.report) not yet in its caches: ours and Mitsuba,
    for every item whose finished record is not in the output cache."""
    from harness.pipeline import reference_config

    plan = _Planner()
    for work in works:
        run = work.run
        for item in work.items:
            if ctx.outputs.has(item.key):
                continue
            label = f"{run.name} / {item.name}"
            for cfg, shading in item.ours:
                camera = run.camera(cfg)
                key = ctx.ours.key(run.scene, cfg, shading, camera)
                plan.add(key, ctx.ours.has(key),
                         Task(label, render_ours_task,
                              (run.scene, camera, cfg, shading, str(ctx.ours.folder))))
            for cfg, spp in item.refs:
                rc = reference_config(cfg, spp)
                plan.references(label, run.scene, run.camera(rc), rc, Path(ctx.ref_cache))
    return plan.tasks


def grade_tasks(groups: Iterable[tuple[Path, object]], *, k: int, ref_spp: int | None,
                cache_dir: Path) -> list[Task]:
    """The renders of a grading run (harness.grade) not yet cached: per (scene, config),
    the ground truth and each candidate mistake's reference, and the calibration."""
    from harness.calibrate import calibration_key, replicate_seeds
    from harness.grade import candidates_for, ground_truth_config, reference_spp
    from renderer.camera import place
    from renderer.collada import load

    plan = _Planner()
    cache_dir = Path(cache_dir)
    for scene_path, config in groups:
        scene = load(scene_path)
        camera = place(scene, config.width, config.height)
        label = f"{Path(scene_path).stem} / {config}"
        wanted = [config]
        for cand in candidates_for(scene, config, wanted.append):
            cand.reference()  # records the config this candidate's reference renders
        spp = reference_spp(config, ref_spp)
        for cfg in wanted:
            plan.references(label, scene, camera, ground_truth_config(cfg, spp), cache_dir)
        key = calibration_key(scene, config, replicate_seeds(k))
        plan.add(key, (cache_dir / "calibration" / f"{key}.npz").is_file(),
                 Task(f"{label} (calibration, K={k})", calibration_task,
                      (scene, config, k, str(cache_dir))))
    return plan.tasks


def prefetch(executor: Executor, tasks: list[Task], desc: str) -> list[Done]:
    """Run `tasks` when the executor is parallel (else the caller renders as it goes);
    returns the failures, already reported."""
    if not executor.parallel or not tasks:
        return []
    return [d for d in executor.map(tasks, desc) if not d.ok]
