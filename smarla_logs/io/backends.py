"""Where independent tasks run: here, in local processes, or on a Ray cluster.

A backend maps a module-level function over items and returns the results in the items'
order; `shared` (a monitor, say) is passed before each item (Ray stores it once). A task may
hand its caller live notices with `notify` (a recording's finished episodes), which reach the
map's `on_notice` as they happen, here and in local processes. The commands
hand a backend the work that splits by file (reading logs, replaying them, recording shards);
forests fit their trees through `tree_parallelism`, which joblib spreads the same way. Nothing
imports Ray unless the Ray backend is asked for.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from ..base.callbacks import ignore
from ..base.errors import SmarlaError
from ..base.words import Named, Worded

BACKENDS = ("processes", "ray")
RAY_RETRIES = 3  # a task whose worker dies (a killed process, a lost node) runs again


class BackendError(SmarlaError):
    pass


# Where `notify` delivers: the running map's on_notice (here), or the queue to the parent (in
# a worker process); None where notices are not carried (a Ray task, or no on_notice).
_notice_sink: Callable[[Any], None] | None = None


def notify(value) -> bool:
    """Hands `value` to the on_notice of the map running this task, now. False where the
    backend carries no notices (Ray): the task should then return what it had to say."""
    if _notice_sink is None:
        return False
    _notice_sink(value)
    return True


class Backend:
    """What every backend is: `map` and `close`, its `name` and how many `cpus` it spreads
    over."""

    name: str
    cpus: int

    def map(
        self,
        fn: Callable,
        items: Sequence,
        *,
        on_result: Callable | None = None,
        shared=None,
        on_notice: Callable | None = None,
    ) -> list:
        """fn(item) (fn(shared, item) with `shared`) for every item, the results in the items'
        order; on_result sees each as it arrives, on_notice what tasks `notify`."""
        return self._map(
            fn, items, shared=shared, on_result=on_result or ignore, on_notice=on_notice
        )

    def _map(self, fn: Callable, items: Sequence, *, shared, on_result, on_notice) -> list:
        raise NotImplementedError  # each backend's own way of running the items

    def close(self) -> None:
        pass


class InProcess(Backend):
    """No backend: everything in this process, one item after another."""

    name = "in-process"
    cpus = 1

    def _map(self, fn: Callable, items: Sequence, *, shared, on_result, on_notice) -> list:
        global _notice_sink
        results, outer = [], _notice_sink
        _notice_sink = on_notice
        try:
            for item in items:
                results.append(fn(item) if shared is None else fn(shared, item))
                on_result(results[-1])
        finally:
            _notice_sink = outer
        return results


class Processes(Backend):
    """`jobs` local worker processes (spawned: no state forked from the parent)."""

    name = "processes"

    def __init__(self, jobs: int):
        self.cpus = max(1, jobs)

    def _map(self, fn: Callable, items: Sequence, *, shared, on_result, on_notice) -> list:
        if self.cpus == 1 or len(items) <= 1:
            return InProcess()._map(
                fn, items, shared=shared, on_result=on_result, on_notice=on_notice
            )
        context = multiprocessing.get_context("spawn")
        results: list[Any] = [None] * len(items)
        arguments = [(item,) if shared is None else (shared, item) for item in items]
        workers = min(self.cpus, len(items))
        threads = max(1, usable_cpus() // workers)
        # A plain queue handed over at start-up, not a Manager's: a Manager is a process of
        # its own that outlives a killed parent.
        notices = context.SimpleQueue() if on_notice is not None else None

        def drain() -> None:
            while notices is not None and not notices.empty():
                on_notice(notices.get())

        pool = ProcessPoolExecutor(
            workers,
            mp_context=context,
            initializer=_start_worker,
            initargs=(threads, notices, os.getpid()),
        )
        try:
            futures = {pool.submit(fn, *args): i for i, args in enumerate(arguments)}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                drain()
                for future in done:
                    results[futures[future]] = future.result()
                    on_result(results[futures[future]])
        except BaseException:  # a failed item or Ctrl-C: the items not started never start
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
        drain()
        if notices is not None:
            notices.close()
        return results


def usable_cpus() -> int:
    """The CPUs this process may run on (a container's affinity can be fewer than the machine's)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _start_worker(threads: int, notices, parent: int | None = None) -> None:
    """A local worker's set-up: its share of native threads, its notices to the parent, and
    death with its parent (a killed command), instead of running on orphaned (writing files
    nobody waits for)."""
    global _notice_sink
    die_with_parent(os.getppid() if parent is None else parent)
    limit_native_threads(threads)
    _notice_sink = notices.put if notices is not None else None


# -- children that die with their parent -------------------------------------------------------
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent: int) -> None:
    """This process (a child of `parent`) killed the moment its parent dies, however it dies:
    the kernel's parent-death signal (SIGKILL) on Linux, which no busy thread can delay; a
    thread watching os.getppid() elsewhere. Where the parent is gone already (it died before
    the signal was asked for), this process exits now."""
    if not _ask_parent_death_signal():
        _watch_parent(parent)
    if os.getppid() != parent:
        os._exit(1)


def parent_death_signal_preexec() -> Callable[[], None] | None:
    """For subprocess.Popen(preexec_fn=...): a child that dies with this process (its thread
    that starts it), or None where the kernel has no parent-death signal. The C function is
    found here, before the fork, so the child only calls it."""
    prctl = _prctl()
    if prctl is None:
        return None
    parent = os.getpid()

    def in_the_child() -> None:
        prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)

    return in_the_child


def _prctl():
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong,
                      ctypes.c_ulong]  # fmt: skip
    prctl.restype = ctypes.c_int
    return prctl


def _ask_parent_death_signal() -> bool:
    prctl = _prctl()
    return prctl is not None and prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0


def _watch_parent(parent: int) -> None:
    """A daemon thread that ends this process once its parent has gone (it is then another
    process's child); it runs only when the interpreter lets it."""

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def limit_native_threads(threads: int) -> None:
    """A worker's share of the CPUs for native thread pools (OpenMP in gradient boosting,
    BLAS): each would otherwise start one thread per CPU, and several workers' spinning
    threads on the same cores slow everything down several times over."""
    os.environ["OMP_NUM_THREADS"] = str(threads)  # read by OpenMP when a task first loads it
    from threadpoolctl import threadpool_limits

    threadpool_limits(threads)  # those already loaded (numpy's BLAS)


class RayBackend(Backend):
    """Tasks on a Ray cluster: `address` of a running one ("auto": the one `ray start` left
    on this machine), or None for a local instance of `num_cpus` started here and stopped by
    close(). A task whose worker dies is retried (RAY_RETRIES); an exception raised by the
    task itself is not retried and reaches the caller as itself."""

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray
        except ImportError:
            raise BackendError(
                'the Ray backend needs Ray: pip install -e ".[ray]" (or pip install ray)'
            ) from None
        self._ray = ray
        self._owned = not ray.is_initialized()  # connected (or started) here: close() ends it
        self._local = self._owned and address is None  # an instance of our own, stopped whole
        if self._owned:
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                options["num_cpus"] = num_cpus or os.cpu_count()
            try:
                with _sigint_ignored_by_children():
                    ray.init(address=address, **options)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise BackendError(f"cannot reach the Ray cluster at {address}: {exc}") from None
        self.cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))

    # on_notice is not carried: a Ray task's notify says False
    def _map(self, fn: Callable, items: Sequence, *, shared, on_result, on_notice) -> list:
        ray = self._ray
        task = ray.remote(max_retries=RAY_RETRIES, retry_exceptions=False)(fn)
        if shared is None:
            refs = [task.remote(item) for item in items]
        else:  # stored once in the object store, not once per task
            shared_ref = ray.put(shared)
            refs = [task.remote(shared_ref, item) for item in items]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    results[index[ref]] = self._get(ref)
                    on_result(results[index[ref]])
        except BaseException:  # Ctrl-C or a failed task: nothing of this map keeps running
            if not self._local:  # on a cluster, disconnecting would leave the tasks running
                for ref in pending:
                    ray.cancel(ref, force=True)
            raise
        return results

    def _get(self, ref):
        try:
            return self._ray.get(ref)
        except self._ray.exceptions.RayTaskError as exc:
            cause = exc.cause if isinstance(exc.cause, BaseException) else None
            if cause is not None:
                raise cause from None  # the task's own error (a bad file, ...), as raised there
            raise BackendError(f"a Ray task failed: {exc}") from None

    def close(self) -> None:
        if self._owned and self._ray.is_initialized():
            self._ray.shutdown()


@contextlib.contextmanager
def _sigint_ignored_by_children() -> Iterator[None]:
    """Ctrl-C in a terminal reaches the whole process group, the Ray processes a local
    instance starts included; killed under the driver, they take it down with a crash. Started
    with SIGINT ignored (kept across exec), they leave Ctrl-C to the driver, which cancels its
    tasks and shuts them down."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


# An address is a Ray cluster's (open_backend's `name` is the command's --backend).
ADDRESS_NEEDS_RAY = Worded(
    Named("address"), " needs ", Named("backend", "ray", api_words="name='ray'")
)


def make_backend(name: str | None, jobs: int = 1, address: str | None = None):
    """The backend a command's --backend/--jobs/--address ask for."""
    if address is not None and name != "ray":
        raise BackendError(ADDRESS_NEEDS_RAY)
    if name is None:
        return InProcess() if jobs <= 1 else Processes(jobs)
    if name == "processes":
        return Processes(jobs)
    if name == "ray":
        return RayBackend(address, num_cpus=jobs if jobs > 1 else None)
    raise BackendError(f"unknown backend {name!r} (one of {', '.join(BACKENDS)})")


@contextlib.contextmanager
def opened(name: str | None, jobs: int = 1, address: str | None = None) -> Iterator:
    backend = make_backend(name, jobs, address)
    try:
        with tree_parallelism(backend):
            yield backend
    finally:
        backend.close()


# -- forests ----------------------------------------------------------------------------------
_tree_jobs = {"n_jobs": 1, "joblib_backend": None, "backend": None}


@contextlib.contextmanager
def tree_parallelism(backend) -> Iterator[None]:
    """Inside: random forests fit their trees on the backend's CPUs. The trees are the same as
    a one-process fit with the same seed (sklearn draws every tree's seed before dispatch)."""
    saved = dict(_tree_jobs)
    _tree_jobs["n_jobs"] = backend.cpus
    _tree_jobs["joblib_backend"] = "ray" if backend.name == "ray" else None
    _tree_jobs["backend"] = backend
    try:
        yield
    finally:
        _tree_jobs.update(saved)


def current():
    """The backend opened around this work (InProcess when none is)."""
    return _tree_jobs["backend"] or InProcess()


def forest_jobs() -> int:
    return _tree_jobs["n_jobs"]


@contextlib.contextmanager
def joblib_backend() -> Iterator[None]:
    """joblib's Ray backend while a forest fits, when the Ray backend is open."""
    if _tree_jobs["joblib_backend"] != "ray":
        yield
        return
    import joblib
    from ray.util.joblib import register_ray

    register_ray()
    with joblib.parallel_backend("ray"):
        yield
