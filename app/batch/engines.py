"""Where a batch's jobs run, chosen by name (``ENGINES``): ``local`` or ``ray``.

Both run the same :func:`~app.batch.jobs.run_job` on each job, so a recording's outputs do not depend on
the engine. ``run(jobs, on_done)`` blocks until every job has a result, calling ``on_done`` as each
arrives; on Ctrl-C it stops what runs and re-raises.

- ``local``: a pool of ``workers`` processes (started with ``spawn``: each imports the project once and
  runs one job at a time). A worker that dies (a segfault in a library, the OOM killer) fails the job it
  was running, with that said; the other jobs go on in a new pool.
- ``ray``: one Ray task a job (one CPU each, no retries). No address: a local Ray instance with
  ``workers`` CPUs; ``auto`` or ``ray://HOST:10001``: an existing cluster, whose every node must see the
  recordings, the output folder and the model weights at the same paths (a shared filesystem) and have
  the project installed in the same environment.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import shutil
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, as_completed, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from app.batch.jobs import Job, JobResult, run_job
from pipelines.common.errors import MissingDependencyError

log = logging.getLogger(__name__)

OnDone = Callable[[JobResult], None]


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class LocalEngine:
    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or default_workers()
        self.running = 0

    def run(self, jobs: Sequence[Job], on_done: OnDone) -> None:
        todo = list(jobs)
        while todo:
            todo = self._run_pool(todo, on_done)

    def _run_pool(self, jobs: list[Job], on_done: OnDone) -> list[Job]:
        """Run ``jobs`` in one pool; the jobs still to run when a worker died (none otherwise)."""
        pool = _pool(min(self.workers, len(jobs)))
        futures: dict[Future[JobResult], Job] = {pool.submit(run_job, j): j for j in jobs}
        reported: set[Future[JobResult]] = set()
        try:
            pending = set(futures)
            while pending:
                self.running = min(self.workers, len(pending))
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    try:
                        result = f.result()
                    except BrokenProcessPool:
                        return self._after_broken(futures, reported, on_done)
                    reported.add(f)
                    on_done(result)
            self.running = 0
            return []
        except KeyboardInterrupt:
            _stop(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def _after_broken(
        self, futures: dict[Future[JobResult], Job], reported: set[Future[JobResult]], on_done: OnDone
    ) -> list[Job]:
        """A worker died: the jobs that had started in the pool (their temporary folder exists) fail with
        that said; the others run again in a fresh pool."""
        again: list[Job] = []
        for f, job in futures.items():
            if f in reported:
                continue
            if f.done() and not f.cancelled() and f.exception() is None:
                reported.add(f)
                on_done(f.result())
                continue
            started = [p for p in job.out_root.glob(f".{job.stem}.partial-*") if p.is_dir()]
            if started:
                for p in started:
                    shutil.rmtree(p, ignore_errors=True)
                on_done(
                    JobResult(
                        job.stem,
                        str(job.recording),
                        "failed",
                        error="the worker process running it died (a crash in a library, or out of memory)",
                    )
                )
            else:
                again.append(job)
        return again

    def map(
        self, fn: Callable[[Any], Any], items: Sequence[Any], on_each: Callable[[int], None] | None = None
    ) -> list[Any]:
        """``[fn(x) for x in items]`` over the workers, in ``items``' order (``fn`` and the items picklable,
        ``fn`` importable by name); ``on_each(i)`` as item ``i`` finishes. A failure raises."""
        if self.workers == 1 or len(items) <= 1:
            out = []
            for i, x in enumerate(items):
                out.append(fn(x))
                if on_each is not None:
                    on_each(i)
            return out
        results: list[Any] = [None] * len(items)
        pool = _pool(min(self.workers, len(items)))
        try:
            futures = {pool.submit(fn, x): i for i, x in enumerate(items)}
            for f in as_completed(futures):
                results[futures[f]] = f.result()
                if on_each is not None:
                    on_each(futures[f])
        except KeyboardInterrupt:
            _stop(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return results


THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def one_thread_each() -> None:
    """A worker's initializer when several share the cores: the numeric libraries (OpenCV, OpenMP, BLAS,
    numba, torch) run one thread each, as Ray's one-CPU tasks do, rather than each spreading over every
    core. Results do not change (the suite compares them with serial runs); contention does."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    import cv2

    cv2.setNumThreads(1)


def _pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=one_thread_each if workers > 1 else None,
    )


def _stop(pool: ProcessPoolExecutor) -> None:
    """Ctrl-C: cancel what has not started and end the workers now."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()


class RayEngine:
    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        self.workers = workers or default_workers()
        self.address = address
        self.running = 0

    def run(self, jobs: Sequence[Job], on_done: OnDone) -> None:
        ray = _import_ray()
        started_here = not ray.is_initialized()
        if started_here:
            _init_ray(ray, self.workers, self.address)
        task = ray.remote(num_cpus=1, max_retries=0)(run_job)
        refs: dict[Any, Job] = {task.remote(j): j for j in jobs}
        cpus = int(ray.cluster_resources().get("CPU", self.workers))
        try:
            while refs:
                self.running = min(cpus, len(refs))
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    job = refs.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayError as e:  # the task's worker died, or Ray failed it
                        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                        result = JobResult(job.stem, str(job.recording), "failed", error=f"ray: {first}")
                    on_done(result)
            self.running = 0
        except KeyboardInterrupt:
            for ref in refs:
                ray.cancel(ref, force=True)
            raise
        finally:
            if started_here:
                ray.shutdown()

    def map(
        self, fn: Callable[[Any], Any], items: Sequence[Any], on_each: Callable[[int], None] | None = None
    ) -> list[Any]:
        """As :meth:`LocalEngine.map`, one Ray task an item."""
        ray = _import_ray()
        started_here = not ray.is_initialized()
        if started_here:
            _init_ray(ray, self.workers, self.address)
        try:
            task = ray.remote(num_cpus=1, max_retries=0)(_call)
            refs = {task.remote(fn, x): i for i, x in enumerate(items)}
            results: list[Any] = [None] * len(items)
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    results[refs[ref]] = ray.get(ref)
                    if on_each is not None:
                        on_each(refs[ref])
            return results
        finally:
            if started_here:
                ray.shutdown()


def _call(fn: Callable[[Any], Any], x: Any) -> Any:
    return fn(x)


def project_env() -> dict[str, str]:
    """The ``HANDOVER_STUDIO_*`` settings of this process (models folder, image limit, strict mode)."""
    return {k: v for k, v in os.environ.items() if k.startswith("HANDOVER_STUDIO_")}


def _init_ray(ray: Any, workers: int, address: str | None) -> None:
    kw: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "logging_level": logging.WARNING,
        # a cluster's workers were started elsewhere: the project's settings travel with the tasks
        "runtime_env": {"env_vars": project_env()},
    }
    if address:
        ray.init(address=address, **kw)
    else:
        ray.init(num_cpus=workers, **kw)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as e:
        raise MissingDependencyError(
            f"the ray engine needs Ray ({e}): pip install 'handover-studio[cluster]', or use --engine local"
        ) from None
    return ray


ENGINES = ("local", "ray")


def make_engine(name: str, workers: int | None, address: str | None) -> LocalEngine | RayEngine:
    if name == "local":
        if address:
            from app.batch.jobs import BatchError

            raise BatchError("--address is for --engine ray")
        return LocalEngine(workers)
    if name == "ray":
        return RayEngine(workers, address)
    from pipelines.common.errors import UnknownBackendError

    raise UnknownBackendError(f"unknown engine {name!r}; valid: {', '.join(ENGINES)}")
