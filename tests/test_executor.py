"""The executor seam (harness.executor): a report and a batch grade on a real Dask
LocalCluster (2 worker processes, loopback only) give the same results as the local
executor; a killed worker loses no task and repeats none; two processes racing on one
reference cache entry leave it whole; a failing task is retried once and then reported.

Timings and cache states are the only fields allowed to differ between executors
(harness.jsonio.VOLATILE_KEYS); images are compared byte for byte.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from harness import executor as ex
from harness.jsonio import stable_json
from harness.mitsuba.reference import reference_task
from renderer.errors import UserError

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "cornell_spheres.dae"
CONFIGS = ["direct_light"]
GRADE_CONFIG = "-s 4 -l 1 -m 1 -r 48 36"
GRADE_ARGS = ["--k", "4", "--ref-spp", "64", "--truth", "physical"]


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=logging.ERROR) as c:
        yield c


@pytest.fixture
def dask_executor(cluster):
    client = distributed.Client(cluster)
    client.wait_for_workers(2, timeout=60)
    with ex.DaskExecutor(client) as executor:
        yield executor


def _report(tmp: Path, executor=None) -> tuple[dict, dict[str, bytes]]:
    from harness.plan import PRESETS
    from harness.report.generate import generate

    out = tmp / "report"
    # The stability and property sections run in the client whatever the executor (and
    # the stability tables hold timings), so they are left out of this comparison.
    generate([SCENE], PRESETS["tiny"], out, cache=tmp / "cache", bench=False, configs=CONFIGS,
             executor=executor, stability=False, properties=False)
    pngs = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*.png")}
    return json.loads((out / "report.json").read_text()), pngs


@pytest.fixture(scope="module")
def local_report(tmp_path_factory):
    return _report(tmp_path_factory.mktemp("local"))


def test_report_on_dask_equals_local(local_report, dask_executor, tmp_path):
    report, pngs = _report(tmp_path, dask_executor)
    want, want_pngs = local_report
    assert stable_json(report) == stable_json(want)
    assert pngs.keys() == want_pngs.keys() and len(pngs) >= 6
    assert all(pngs[k] == want_pngs[k] for k in pngs)
    # every render was made by a worker: the report process found them all cached
    assert report["summary"]["ours_cache"]["misses"] == 0
    assert all(c["mitsuba"]["cache"] == "hit" for s in report["scenes"] for c in s["configs"])
    assert not dask_executor.failures


def _submissions(tmp: Path) -> list[Path]:
    """A correct render at GRADE_CONFIG and one 10% too dark, as CS184 PNGs."""
    from renderer.collada import load
    from renderer.config import Config
    from renderer.imageio import write_png
    from renderer.render import render

    scene = load(SCENE)
    cfg = Config.parse(GRADE_CONFIG).with_(seed=123)
    image = render(scene, cfg).mean
    paths = [tmp / "good.png", tmp / "dark.png"]
    write_png(paths[0], image)
    write_png(paths[1], image * 0.9)
    return paths


def _grade(tmp: Path, subs: list[Path], extra: list[str]) -> tuple[int, str]:
    from harness.grade.__main__ import main

    out = tmp / "grades"
    code = main(["--scene", str(SCENE), "--config", GRADE_CONFIG, *GRADE_ARGS,
                 "--cache-dir", str(tmp / "cache"), "--out", str(out), *extra,
                 *map(str, subs)])
    return code, (out / "grades.json").read_text()


def test_grade_on_dask_equals_local(cluster, tmp_path):
    subs = _submissions(tmp_path)
    code_local, local = _grade(tmp_path / "local", subs, [])
    code_dask, dask = _grade(tmp_path / "dask", subs,
                             ["--executor", "dask", "--scheduler", cluster.scheduler_address])
    assert code_local == code_dask == 1  # the dark one is biased
    assert stable_json(json.loads(dask)) == stable_json(json.loads(local))
    # only the groups' timings differ: the rest of grades.json is the same text
    no_times = [json.dumps({**json.loads(t), "groups": [
        {k: v for k, v in g.items() if k != "seconds"} for g in json.loads(t)["groups"]]})
        for t in (local, dask)]
    assert no_times[0] == no_times[1]
    assert len(list((tmp_path / "dask" / "cache").glob("*.exr"))) >= 2


def _reference_tasks(cache_dir: Path, n: int) -> list[ex.Task]:
    """n independent Mitsuba reference renders of a small scene (one per seed)."""
    from harness.mitsuba.reference import reference_export
    from renderer.camera import place
    from renderer.collada import load
    from renderer.config import Config

    scene = load(SCENE)
    tasks = []
    for seed in range(n):
        cfg = Config(spp=64, width=32, height=24, max_depth=2, seed=seed)
        export, s, key = reference_export(scene, place(scene, 32, 24), cfg)
        tasks.append(ex.Task(f"seed {seed}", reference_task,
                             (export, s, key, cfg, str(cache_dir))))
    return tasks


def test_killed_worker_loses_no_task(dask_executor, tmp_path):
    client = dask_executor.client
    tasks = _reference_tasks(tmp_path, 6)
    results, killed = [], None
    for done in dask_executor.map(tasks, desc="kill test"):
        results.append(done)
        if killed is None:
            busy = [w for w, keys in client.processing().items() if keys]
            if busy:
                killed = busy[0]
                pid = client.run(os.getpid, workers=[killed])[killed]
                os.kill(pid, signal.SIGKILL)
    assert killed is not None, "no worker was busy after the first task"
    assert all(d.ok for d in results), [d.error for d in results if not d.ok]
    assert sorted(d.value for d in results) == sorted(t.args[2] for t in tasks)  # once each
    entries = sorted(p.stem for p in tmp_path.glob("*.exr"))
    assert entries == sorted(t.args[2] for t in tasks)
    assert not list(tmp_path.glob(".*.tmp*"))


def _race(cache_dir: str, barrier, queue) -> None:
    (task,) = _reference_tasks(Path(cache_dir), 1)
    from harness.mitsuba.reference import render_entry

    barrier.wait()
    queue.put(render_entry(*task.args))


def test_two_processes_racing_on_one_key(tmp_path):
    from harness.mitsuba.reference import read_entry

    ctx = multiprocessing.get_context("spawn")
    barrier, queue = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_race, args=(str(tmp_path), barrier, queue))
             for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=180)
    assert [p.exitcode for p in procs] == [0, 0]
    rendered = [queue.get(timeout=5) for _ in procs]
    assert 1 <= sum(rendered) <= 2
    (task,) = _reference_tasks(tmp_path, 1)
    key = task.args[2]
    entry = read_entry(tmp_path / f"{key}.exr", key)
    assert entry is not None and np.isfinite(entry[0]).all() and entry[0].max() > 0
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# -- the seam itself (no cluster) ----------------------------------------------------------

def _flaky(marker: str) -> str:
    """Fails the first time it is called for `marker`, then succeeds."""
    path = Path(marker)
    if not path.exists():
        path.write_text("tried")
        raise RuntimeError("first try fails")
    return "ok"


def _die_once(marker: str) -> str:
    """Kills its own process the first time (a crashed worker), then succeeds."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os._exit(3)
    return "ok"


@pytest.mark.parametrize("workers", [1, 2])
def test_local_retry_once_then_report(tmp_path, workers, capsys):
    tasks = [ex.Task("scene A / flaky", _flaky, (str(tmp_path / "flaky"),)),
             ex.Task("scene B / broken", int, ("not a number",))]
    if workers > 1:
        tasks.append(ex.Task("scene C / crash", _die_once, (str(tmp_path / "die"),)))
    with ex.make_executor("local", workers=workers) as executor:
        done = {d.task.label: d for d in executor.map(tasks)}
    assert done.keys() == {t.label for t in tasks}
    flaky = done["scene A / flaky"]  # in flight during the crash too, with 2 workers
    assert flaky.value == "ok" and (flaky.tries == 2 if workers == 1 else flaky.tries >= 2)
    broken = done["scene B / broken"]
    assert not broken.ok and broken.tries == 2 and "ValueError" in broken.error
    assert [d.task.label for d in executor.failures] == ["scene B / broken"]
    assert "scene B / broken failed after 2 tries" in capsys.readouterr().err
    if workers > 1:
        assert done["scene C / crash"].value == "ok"


def test_make_executor_rejects_bad_arguments(monkeypatch):
    monkeypatch.delenv(ex.ENV_SCHEDULER, raising=False)
    with pytest.raises(UserError, match="--scheduler"):
        ex.make_executor("dask")
    with pytest.raises(UserError, match="only with --executor dask"):
        ex.make_executor("local", scheduler="tcp://127.0.0.1:1")
    with pytest.raises(UserError, match="--workers"):
        ex.make_executor("local", workers=0)
    with pytest.raises(UserError, match="unknown executor"):
        ex.make_executor("ray")
    assert not ex.make_executor().parallel and ex.make_executor(workers=3).parallel


def test_dask_scheduler_from_environment(cluster, monkeypatch):
    monkeypatch.setenv(ex.ENV_SCHEDULER, cluster.scheduler_address)
    with ex.make_executor("dask", workers=2) as executor:
        assert executor.parallel and executor.workers == 2


STOPPED_POOL = """
import sys, time
from harness.executor import PoolExecutor, Task
from renderer.cli import run_cli

def main(argv):
    with PoolExecutor(2) as ex:
        for done in ex.map([Task("sleep", time.sleep, (120,))] * 2):
            pass

sys.exit(run_cli(main))
"""


def test_sigterm_stops_a_pool_without_waiting_for_its_tasks(tmp_path):
    """SIGTERM to a tool whose tasks run on a local pool ends it within seconds, with 143:
    the workers, which a signal to the tool alone does not reach, are stopped rather than
    waited for (a task may take minutes)."""
    proc = subprocess.Popen([sys.executable, "-c", STOPPED_POOL], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(4)   # the two spawned workers start and take a task each
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 143, proc.stderr.read().decode()
    assert time.monotonic() - t0 < 30
