"""Executors: where the samples of ``synth generate`` render (one process, a local pool, Ray).

A work unit is a :class:`WorkUnit` ``(index, seed)``: sample ``index`` is a pure function of the
config and the seed (:func:`synth.dataset.writer.sample_seed`), so the units are idempotent and
independent of the worker count and of the order in which they run. The same dataset comes out,
byte for byte, with 1 or N workers, local or on Ray.

Executors (registry :data:`EXECUTORS`, ``--executor``):

``local`` (default)
    ``--workers 1`` renders in this process (no pool). ``--workers N`` runs a process pool of N
    workers started with ``spawn`` (Dr.Jit/LLVM state must never be forked), one Mitsuba per
    process, each with ``drjit.set_thread_count(max(1, cores // N))`` before its first render
    so N workers do not oversubscribe the machine.
``ray``
    One Ray task per sample (``num_cpus=1``, Dr.Jit with 1 thread). ``--address auto`` (or
    ``ray://host:10001``) joins a running cluster; without ``--address`` a local Ray with
    ``--workers`` CPUs is started and shut down again. Ray is an optional extra
    (``pip install 'ray[default]'``), imported only here.

Output on a cluster
-------------------
Every worker writes its sample into ``DIR/samples/.tmp-NNNNNN-<pid>`` and renames it to
``DIR/samples/NNNNNN`` when complete; the driver rebuilds ``manifest.json`` and the split lists
from the complete folders at the end. So ``--out`` can be any shared POSIX path that every node
mounts at the same place (NFS, Lustre, CephFS, GPFS): a rename within one directory is atomic
there, and two workers never write the same folder. ``synth`` must be installed (same version)
on every node. For object storage (S3, GCS), generate to a node-local or shared disk and sync
the finished folder afterwards (``fsspec``'s ``put(..., recursive=True)``, ``pyarrow.fs``
``copy_files`` or ``aws s3 sync``); objects have no atomic rename, so do not write to a bucket
mount directly.

Failures
--------
A failed sample is retried ``--retries`` times (default 2), in the worker, and then recorded
(a deterministic failure, an exception with ``deterministic = True`` such as
:class:`synth.errors.GroundTruthError`, is recorded after its first attempt: the same config and
seed would render the same sample and fail the same way; its error line says "deterministic: not
retried"):
its traceback goes to ``DIR/errors/NNNNNN.txt``, the run goes on, and the command exits 1 with a
summary naming every failed sample; ``--resume`` renders just the missing ones. A worker that
dies (OOM kill, segfault) counts as a failed attempt of the samples it held. Storage errors
(disk full, read-only or permission denied) stop the run instead: the next sample would fail
the same way.

Test-only hook: ``SYNTH_TEST_FAIL_SAMPLES=1,5`` makes samples 1 and 5 raise
:class:`synth.dataset.writer.InjectedFailure` (see :func:`synth.dataset.writer.injected_failure_hook`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from synth.errors import ConfigError, SynthError
from synth.registry import Registry

ERRORS_DIR = "errors"


@dataclass(frozen=True)
class WorkUnit:
    """One sample to render: its index and seed (``sample_seed(cfg.seed, index)``)."""

    index: int
    seed: int


@dataclass
class SampleOutcome:
    """What became of one work unit."""

    index: int
    ok: bool
    attempts: int
    record: dict[str, Any] | None = None
    error: str | None = None  # one line: "ExceptionType: message"
    traceback: str | None = None
    fatal: bool = False  # a storage error: stop the run
    seconds: float = 0.0


@dataclass(frozen=True)
class ExecutorOptions:
    workers: int = 1
    retries: int = 2
    address: str | None = None

    @property
    def threads_per_worker(self) -> int:
        return max(1, available_cores() // max(1, self.workers))


def available_cores() -> int:
    """CPU cores this process may use (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


# --------------------------------------------------------------------------------------------
# Worker side: the same function runs in-process, in a pool worker and in a Ray task
# --------------------------------------------------------------------------------------------

_THREADS_SET: list[int] = []


def set_render_threads(threads: int) -> None:
    """Dr.Jit's thread pool size for this process (before its first render)."""
    if _THREADS_SET and _THREADS_SET[0] == threads:
        return
    from synth.render.backend import claim_kernel_cache_dir

    claim_kernel_cache_dir()  # before Dr.Jit starts: this worker's own kernel cache
    import drjit

    drjit.set_thread_count(int(threads))
    _THREADS_SET[:] = [threads]


#: ``sample_fn(ctx, index, samples_dir) -> record``: what a work unit runs
#: (:func:`synth.dataset.generate.generate_sample`); a module-level function, so that it pickles.
SampleFn = Callable[[Any, int, Path], dict[str, Any]]


def run_unit(sample_fn: SampleFn, ctx_or_cfg, samples_dir: str | Path, unit: WorkUnit, retries: int) -> SampleOutcome:
    """Run ``sample_fn`` (render, check and write one sample), retrying up to ``retries`` times
    (a deterministic failure, ``exc.deterministic``, not at all); never raises (except
    ``KeyboardInterrupt``/``SystemExit``)."""
    from synth.dataset.writer import SampleWriteError, sample_seed
    from synth.pipeline import GenerationContext, context_for

    t0 = time.perf_counter()
    attempts = 0
    last: BaseException | None = None
    tb = ""
    while attempts <= retries:
        attempts += 1
        try:
            ctx = ctx_or_cfg if isinstance(ctx_or_cfg, GenerationContext) else context_for(ctx_or_cfg)
            if sample_seed(ctx.cfg.seed, unit.index) != unit.seed:
                raise ValueError(f"work unit {unit} does not match the config's seed {ctx.cfg.seed}")
            record = sample_fn(ctx, unit.index, Path(samples_dir))
            return SampleOutcome(unit.index, True, attempts, record=record, seconds=time.perf_counter() - t0)
        except Exception as exc:  # noqa: BLE001 - one bad sample must never end the run
            last = exc
            tb = traceback.format_exc()
            if isinstance(exc, SampleWriteError) and exc.fatal:
                break
            if getattr(exc, "deterministic", False):
                break
    fatal = isinstance(last, SampleWriteError) and last.fatal
    error = _one_line(last)
    if getattr(last, "deterministic", False):
        error += " (deterministic: not retried)"
    return SampleOutcome(unit.index, False, attempts, error=error, traceback=tb, fatal=fatal,
                         seconds=time.perf_counter() - t0)


def _one_line(exc: BaseException | None) -> str:
    if exc is None:
        return "unknown error"
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _die_with_parent() -> None:
    """Linux: a pool worker gets SIGKILL when the driver dies (kill -9 leaves no orphans)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


def terminate_pool(pool) -> None:
    """Stop a ``ProcessPoolExecutor`` now: queued work is dropped and the worker processes are
    terminated (SIGTERM, then SIGKILL after 2 s), without waiting for the samples they are
    rendering. Used on Ctrl-C and on errors, where ``shutdown(wait=True)`` would wait for every
    render in flight (and for the ones already handed to the workers) to finish, tens of
    seconds for a large sample. A half-written sample stays a ``.tmp-*`` folder, which
    ``--resume`` removes."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    # The call queue's feeder thread may be blocked writing a task into the pipe of a worker that
    # never reads it again; joining it at shutdown or at exit would then hang for ever
    # (CPython gh-94777). The tasks are dropped anyway.
    call_queue = getattr(pool, "_call_queue", None)
    if call_queue is not None:
        try:
            call_queue.cancel_join_thread()
        except (AttributeError, OSError, ValueError):
            pass
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    pool.shutdown(wait=False, cancel_futures=True)
    if terminate is not None:
        try:
            terminate()
        except (RuntimeError, ValueError):
            pass
    for proc in procs:
        try:
            proc.terminate()
        except (OSError, ValueError, AttributeError):
            pass
    deadline = time.monotonic() + 2.0
    for proc in procs:
        try:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)
        except (OSError, ValueError, AttributeError, AssertionError):
            pass


def _pool_task(sample_fn: SampleFn, cfg, samples_dir: str, retries: int, unit: WorkUnit) -> SampleOutcome:
    return run_unit(sample_fn, cfg, samples_dir, unit, retries)


def _ray_task(sample_fn: SampleFn, cfg, samples_dir: str, unit: WorkUnit, retries: int, threads: int) -> SampleOutcome:
    set_render_threads(threads)
    return run_unit(sample_fn, cfg, samples_dir, unit, retries)


def _died(unit: WorkUnit, attempts: int, what: str) -> SampleOutcome:
    return SampleOutcome(unit.index, False, attempts, error=what,
                         traceback=f"{what}\n(the worker process died; no Python traceback)\n")


# --------------------------------------------------------------------------------------------
# The process pool: one facility for generation, sweeps and the study
# --------------------------------------------------------------------------------------------

#: ``limit(threads)``: caps one library's thread pool in a pool worker (:func:`pool_imap`'s ``limits``).
THREAD_LIMITS: Registry[Callable[[int], None]] = Registry("thread limit")


@THREAD_LIMITS.register("render")
def _limit_render(threads: int) -> None:
    set_render_threads(threads)


@THREAD_LIMITS.register("torch")
def _limit_torch(threads: int) -> None:
    import torch

    torch.set_num_threads(int(threads))


@THREAD_LIMITS.register("opencv")
def _limit_opencv(threads: int) -> None:
    import cv2

    cv2.setNumThreads(int(threads))


class WorkerDied(SynthError):
    """A pool worker process died (killed, out of memory, a crash in native code) while it ran
    an item; there is no Python traceback."""


def _worker_init(threads: int, limits: tuple[str, ...]) -> None:
    _die_with_parent()
    for name in limits:
        THREAD_LIMITS.get_method(name, key="thread limit")(threads)


def _indexed(fn: Callable[[Any], Any], job: tuple[int, Any]) -> tuple[int, Any]:
    return job[0], fn(job[1])


_END = object()


def pool_imap(fn: Callable[[Any], Any], items: Iterable[Any], workers: int, *, limits: Sequence[str] = (),
              threads_per_worker: int | None = None, crash_retries: int = 0,
              window: int | None = None) -> Iterator[tuple[Any, Any]]:
    """``(item, fn(item))`` for every item, in the order they finish, on ``workers`` processes.

    The pool every parallel part of synth runs on (generation, sweeps, the study):

    * processes are started with ``spawn`` (Dr.Jit/LLVM and torch state must never be forked);
    * a worker gets SIGKILL when this process dies (Linux ``PR_SET_PDEATHSIG``: no orphans
      after ``kill -9``);
    * each worker caps the thread pools named in ``limits`` (:data:`THREAD_LIMITS`: ``render``,
      ``torch``, ``opencv``) at ``threads_per_worker`` (default: cores // workers), so that N
      workers do not oversubscribe the machine;
    * ``items`` is consumed lazily, at most ``window`` (default 2 x workers) at a time, so memory
      does not grow with the number of items;
    * an exception raised by ``fn``, Ctrl-C or closing the iterator stops the workers at once
      (:func:`terminate_pool`) instead of waiting for the items in flight;
    * a worker that dies takes the pool with it: a new pool runs the items that were in flight
      again; an item whose worker died more than ``crash_retries`` times is yielded as
      ``(item, WorkerDied(...))`` instead of a result.

    ``fn`` and the items must pickle (a module-level function, plain data).
    """
    from collections import deque
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool
    import multiprocessing

    workers = max(1, int(workers))
    threads = threads_per_worker if threads_per_worker is not None else max(1, available_cores() // workers)
    window = window or 2 * workers
    task = functools.partial(_indexed, fn)
    source = iter(enumerate(items))
    again: deque[tuple[int, Any]] = deque()
    crashes: dict[int, int] = {}

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_init, initargs=(int(threads), tuple(limits)))

    pool = new_pool()
    pending: dict[Any, tuple[int, Any]] = {}
    finished = False
    try:
        while True:
            while len(pending) < window:
                job = again.popleft() if again else next(source, _END)
                if job is _END:
                    break
                pending[pool.submit(task, job)] = job
            if not pending:
                break
            done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                job = pending.pop(fut)
                try:
                    _, result = fut.result()
                except BrokenProcessPool:
                    broken = True
                    crashes[job[0]] = crashes.get(job[0], 0) + 1
                    if crashes[job[0]] > crash_retries:
                        crashes.pop(job[0])
                        yield job[1], WorkerDied(f"a pool worker died while running it ({crash_retries + 1} time(s))")
                    else:
                        again.append(job)
                    continue
                crashes.pop(job[0], None)
                yield job[1], result
            if broken:  # every other item in flight is lost with the pool: run them again
                again.extend(pending.values())
                pending.clear()
                terminate_pool(pool)
                pool = new_pool()
        finished = True
    finally:
        # Ctrl-C, an error, or the caller closing this generator: stop the workers now instead
        # of waiting for every item in flight
        pool.shutdown(wait=True) if finished else terminate_pool(pool)


def pool_map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int, *, limits: Sequence[str] = ("torch",),
             threads_per_worker: int | None = None) -> list[Any]:
    """``[fn(x) for x in items]`` on :func:`pool_imap`'s pool (in this process for one worker or
    one item). The first exception of ``fn`` stops the pool and is raised here; a worker that
    dies raises :class:`WorkerDied` naming the item's position."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    out: list[Any] = [None] * len(items)
    for (i, _), result in pool_imap(functools.partial(_indexed, fn), list(enumerate(items)), min(workers, len(items)),
                                    limits=limits, threads_per_worker=threads_per_worker):
        if isinstance(result, WorkerDied):
            raise WorkerDied(f"item {i} of {len(items)}: {result}")
        out[i] = result[1]
    return out


# --------------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------------

#: ``executor(sample_fn, ctx, samples_dir, units, options) -> iterator of SampleOutcome`` (any order);
#: ``units`` is a lazy iterable (read it once, a window at a time: it may hold billions).
Executor = Callable[[SampleFn, Any, Path, Iterable[WorkUnit], ExecutorOptions], Iterator[SampleOutcome]]
EXECUTORS: Registry[Executor] = Registry("executor")


@EXECUTORS.register("local")
def local_executor(sample_fn: SampleFn, ctx, samples_dir: Path, units: Iterable[WorkUnit], opts: ExecutorOptions
                   ) -> Iterator[SampleOutcome]:
    """In this process for one worker, else :func:`pool_imap`'s pool of ``opts.workers`` (Dr.Jit
    threads capped per worker); a worker that dies counts as a failed attempt of its sample."""
    if opts.workers <= 1:
        for unit in units:
            yield run_unit(sample_fn, ctx, samples_dir, unit, opts.retries)
        return
    task = functools.partial(_pool_task, sample_fn, ctx.cfg, str(samples_dir), opts.retries)
    for unit, outcome in pool_imap(task, units, opts.workers, limits=("render",),
                                   threads_per_worker=opts.threads_per_worker, crash_retries=opts.retries):
        if isinstance(outcome, WorkerDied):
            yield _died(unit, opts.retries + 1, "WorkerDied: a pool worker died while rendering it")
        else:
            yield outcome


@EXECUTORS.register("ray")
def ray_executor(sample_fn: SampleFn, ctx, samples_dir: Path, units: Iterable[WorkUnit], opts: ExecutorOptions
                 ) -> Iterator[SampleOutcome]:
    """One Ray task per sample, on ``opts.address`` or a local Ray with ``opts.workers`` CPUs."""
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        if opts.address:
            ray.init(address=opts.address, log_to_driver=False)
        else:
            _export_package_path()
            ray.init(num_cpus=max(1, opts.workers), include_dashboard=False, log_to_driver=False,
                     configure_logging=False)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        cfg_ref = ray.put(ctx.cfg)
        window = 2 * max(1, opts.workers if not opts.address else int(ray.cluster_resources().get("CPU", 1)))
        source = iter(units)  # lazy: at most a window of units in memory
        again: list[WorkUnit] = []
        crashes: dict[int, int] = {}
        pending: dict[Any, WorkUnit] = {}
        try:
            while True:
                while len(pending) < window:
                    unit = again.pop() if again else next(source, None)
                    if unit is None:
                        break
                    pending[task.remote(sample_fn, cfg_ref, str(samples_dir), unit, opts.retries, 1)] = unit
                if not pending:
                    break
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    unit = pending.pop(ref)
                    try:
                        yield ray.get(ref)
                    except (ray.exceptions.WorkerCrashedError, ray.exceptions.RayTaskError,
                            ray.exceptions.RaySystemError, ray.exceptions.ObjectLostError) as exc:
                        crashes[unit.index] = crashes.get(unit.index, 0) + 1
                        if crashes[unit.index] > opts.retries:
                            yield _died(unit, crashes.pop(unit.index), f"WorkerDied: {type(exc).__name__}")
                        else:
                            again.append(unit)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()


def import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--executor ray: Ray is not installed; install the optional extra with "
            "`pip install 'ray[default]'` (or use --executor local)"
        ) from None
    return ray


def _export_package_path() -> None:
    """Local Ray workers are fresh interpreters: make sure they import this same ``synth``."""
    root = str(Path(__file__).resolve().parents[2])
    parts = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if root not in parts:
        os.environ["PYTHONPATH"] = os.pathsep.join([root, *parts])


# --------------------------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------------------------


#: Failed samples a report keeps in memory (every one has its error file; the rest are counted).
MAX_FAILURES_KEPT = 100


@dataclass
class GenerationReport:
    """What :func:`run_generation` did. Its size does not grow with the number of samples:
    ``rendered`` and ``num_failed`` are counts, ``failed`` keeps the first
    :data:`MAX_FAILURES_KEPT` failures (without their tracebacks, which are in the error files)."""

    rendered: int = 0
    failed: list[SampleOutcome] = field(default_factory=list)
    num_failed: int = 0
    fatal: SampleOutcome | None = None
    elapsed_s: float = 0.0
    manifest: dict[str, Any] = field(default_factory=dict)
    todo: int = 0

    @property
    def ok(self) -> bool:
        return not self.num_failed and not self.failed and self.fatal is None

    def add_failure(self, outcome: SampleOutcome) -> None:
        self.num_failed += 1
        if len(self.failed) < MAX_FAILURES_KEPT:
            self.failed.append(SampleOutcome(outcome.index, False, outcome.attempts, error=outcome.error,
                                             fatal=outcome.fatal, seconds=outcome.seconds))


def error_file(out_dir: Path, index: int) -> Path:
    return out_dir / ERRORS_DIR / f"{index:06d}.txt"


def write_error_file(out_dir: Path, outcome: SampleOutcome, seed: int) -> Path | None:
    """Write the failed sample's traceback to ``errors/NNNNNN.txt``; None when the storage
    refuses it too (a full disk: the failure is reported on stderr all the same)."""
    from synth.io.files import write_text

    path = error_file(out_dir, outcome.index)
    try:
        path.parent.mkdir(exist_ok=True)
        write_text(path, f"sample {outcome.index:06d} (seed {seed}) failed after {outcome.attempts} attempt(s)\n"
                         f"{outcome.error}\n\n{outcome.traceback or ''}")
    except OSError:
        with contextlib.suppress(OSError):
            path.unlink()
        return None
    return path


def clear_error_file(out_dir: Path, index: int) -> None:
    path = error_file(out_dir, index)
    if path.exists():
        path.unlink()
    try:
        path.parent.rmdir()  # only when empty
    except OSError:
        pass


def run_generation(
    ctx,
    out_dir: Path,
    indices: Iterable[int],
    *,
    sample_fn: SampleFn,
    executor: str = "local",
    options: ExecutorOptions = ExecutorOptions(),
    progress: bool = True,
    total: int | None = None,
    initial: int = 0,
    count: int | None = None,
) -> GenerationReport:
    """Run ``sample_fn`` for ``indices`` with ``executor``; records failures in ``out_dir/errors``.

    ``indices`` may be a lazy iterable when ``count`` (its length) is given: nothing here or in
    the executors holds more than a window of work units, so memory does not grow with N.
    The caller prepares ``out_dir`` and rebuilds the manifest afterwards.
    """
    from tqdm import tqdm

    from synth.dataset.writer import SAMPLES_DIR, sample_seed

    run = EXECUTORS.get_method(executor, key="--executor")
    if count is None:
        indices = list(indices)
        count = len(indices)
    seed = ctx.cfg.seed
    units = (WorkUnit(i, sample_seed(seed, i)) for i in indices)  # lazy: memory does not grow with N
    if options.workers > max(1, count):
        options = dataclasses.replace(options, workers=max(1, count))
    report = GenerationReport(todo=count)
    t0 = time.perf_counter()
    bar = tqdm(total=total if total is not None else count, initial=initial, desc="samples", unit="sample",
               disable=not progress, file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
    stream = run(sample_fn, ctx, out_dir / SAMPLES_DIR, units, options)
    try:
        for outcome in stream:
            if outcome.ok:
                report.rendered += 1
                clear_error_file(out_dir, outcome.index)
                bar.update(1)
            else:
                write_error_file(out_dir, outcome, sample_seed(seed, outcome.index))
                if outcome.fatal:
                    report.fatal = outcome
                    break
                report.add_failure(outcome)
                bar.set_postfix(failed=report.num_failed, refresh=True)
    finally:
        close = getattr(stream, "close", None)
        if close is not None:
            close()
        bar.close()
    report.elapsed_s = time.perf_counter() - t0
    return report


def failure_summary(report: GenerationReport, out_dir: Path, prog: str = "synth generate") -> str:
    """The end-of-run summary on stderr: one line per failed sample and its error file."""
    lines = []
    n = max(report.num_failed, len(report.failed))
    if n:
        lines.append(f"{prog}: {n} of {report.todo} samples failed "
                     f"(tracebacks in {out_dir / ERRORS_DIR}/); rerun with --resume to retry them:")
        for o in sorted(report.failed, key=lambda o: o.index):
            lines.append(f"  {o.index:06d} after {o.attempts} attempt(s): {o.error}  -> {error_file(out_dir, o.index)}")
        if n > len(report.failed):
            lines.append(f"  ... and {n - len(report.failed)} more (see {out_dir / ERRORS_DIR}/)")
    return "\n".join(lines)
