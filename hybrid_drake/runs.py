"""Long runs a user can stop: one pool loop (``run_all``) over worker pools
an interrupt takes down, the cores a run may use, and SIGTERM as an
exception the commands handle.

Ctrl-C (SIGINT) raises ``KeyboardInterrupt`` in the main process; inside
``sigterm_raises`` SIGTERM raises ``Terminated``, a ``KeyboardInterrupt``
too, so one ``except KeyboardInterrupt`` serves both: a command keeps what
finished (a sweep's records, simulate's schemes), the pool's workers are
killed, and the command exits ``EXIT_INTERRUPTED`` (130 = 128 + SIGINT) or
``EXIT_TERMINATED`` (143 = 128 + SIGTERM).  The workers ignore SIGINT (a
terminal's Ctrl-C reaches the whole process group): the main process
decides, and takes them down.

A pool's workers start the same way under every start method (fork,
forkserver, spawn: ``start_method``, ``HYBRID_DRAKE_START_METHOD``): what
their work needs reaches them as picklable values (``run_all``'s
``shared``, handed to each worker once as its initializer's argument, and
the items), never through globals a fork would copy.  A worker ends when
the process that started the pool dies, however it dies (SIGKILL too):
``_end_with_parent``.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from typing import Callable, Sequence

EXIT_INTERRUPTED = 128 + signal.SIGINT       # 130
EXIT_TERMINATED = 128 + signal.SIGTERM       # 143
STOP_TIMEOUT = 1.0                           # s a worker has to end after SIGTERM before SIGKILL
START_METHODS = ("fork", "forkserver", "spawn")
START_METHOD_VARIABLE = "HYBRID_DRAKE_START_METHOD"     # picks the pools' start method (default: Python's)
PARENT_POLL = 0.5                            # s between a worker's checks of its parent (without prctl)


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived (inside ``sigterm_raises``)."""


def _raise_terminated(signum, frame):
    raise Terminated()


@contextlib.contextmanager
def sigterm_raises():
    """SIGTERM raises ``Terminated`` in the main thread while inside (the
    previous handler is restored after); elsewhere than the main thread,
    where Python cannot install handlers, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system
    has one, else every core)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                     # macOS, Windows
        return max(1, os.cpu_count() or 1)


def capped_workers(requested: int) -> tuple[int, str | None]:
    """(workers, note): ``requested`` processes (0: every core), at most the
    cores available; the note says when the request was capped."""
    cores = available_cores()
    if requested <= 0:
        return cores, None
    if requested > cores:
        return cores, (f"--workers {requested} capped at the {cores} core{'s' if cores != 1 else ''} this machine "
                       "gives the run")
    return requested, None


def start_method() -> str | None:
    """The pools' start method: ``$HYBRID_DRAKE_START_METHOD`` (fork,
    forkserver or spawn), else None (Python's default for the platform);
    ValueError, one line, for another value or one the platform lacks."""
    method = os.environ.get(START_METHOD_VARIABLE) or None
    if method is not None and (method not in START_METHODS or method not in multiprocessing.get_all_start_methods()):
        available = [m for m in START_METHODS if m in multiprocessing.get_all_start_methods()]
        raise ValueError(f"{START_METHOD_VARIABLE}={method}: choose one of {', '.join(available)}")
    return method


# File descriptors a forked worker closes at its start (an output folder's lock:
# the worker's copy would keep it locked after this process ends).
_CLOSED_IN_WORKERS: set = set()


def close_in_workers(fd: int) -> None:
    """Workers forked from now on close ``fd`` at their start."""
    _CLOSED_IN_WORKERS.add(fd)


def keep_in_workers(fd: int) -> None:
    """Undoes ``close_in_workers`` (before ``fd`` is closed here)."""
    _CLOSED_IN_WORKERS.discard(fd)


def _ignore_interrupts() -> None:
    """A worker's start: Ctrl-C is for the main process; SIGTERM kills (the
    main process's handler, inherited through fork, is dropped)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, dead but not yet reaped by
    its parent, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False
    except OSError:                         # no /proc: ask the system
        pass
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _end_with_parent(owner: int) -> None:
    """This worker ends when ``owner``, the process that started its pool,
    does, however it ends: where the owner is the parent (fork, spawn) on
    Linux the kernel sends it SIGKILL then (``prctl(PR_SET_PDEATHSIG)``);
    elsewhere (a fork server's child, another system) a thread sees the
    owner gone within ``PARENT_POLL`` s.  If the owner died before this
    ran, the worker ends at once."""
    if os.getppid() == owner and sys.platform.startswith("linux"):
        try:
            import ctypes

            PR_SET_PDEATHSIG = 1
            armed = ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
        if armed:
            if os.getppid() != owner:       # it died before the kernel was told
                os._exit(1)
            return
    if not _alive(owner):
        os._exit(1)

    def watch():
        while _alive(owner):
            time.sleep(PARENT_POLL)
        os._exit(1)

    threading.Thread(target=watch, name="owner-watch", daemon=True).start()


# In a pool's worker: the ``shared`` value of the ``run_all`` that started it.
_SHARED = None


def _start_worker(owner: int, closed: tuple, shared) -> None:
    """A pool worker's initializer: interrupts for the main process
    (``_ignore_interrupts``), the end with its parent (``_end_with_parent``),
    the lock descriptors a fork copied (``closed``) closed, and ``shared``
    kept for its work."""
    global _SHARED
    _ignore_interrupts()
    _end_with_parent(owner)
    for fd in closed:
        try:
            os.close(fd)
        except OSError:
            pass
    _SHARED = shared


def _with_shared(work: Callable, item):
    """``work(shared, item)`` in a worker, with its pool's ``shared``."""
    return work(_SHARED, item)


def stop_pool(pool: ProcessPoolExecutor, timeout: float = STOP_TIMEOUT) -> None:
    """Cancels the pool's pending work and ends its worker processes now,
    without waiting for the runs in flight (SIGTERM, then SIGKILL after
    ``timeout`` s); every worker is reaped, none is left behind."""
    processes = list((getattr(pool, "_processes", None) or {}).values())   # (Python < 3.14: no terminate_workers)
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout)
        if process.is_alive():
            process.kill()
            process.join()


@contextlib.contextmanager
def worker_pool(workers: int, shared=None):
    """A process pool of ``workers`` processes (started by ``start_method``)
    that ignore SIGINT, end with this process and hold ``shared`` for their
    work (``_start_worker``); leaving it normally waits for its work,
    leaving it by an exception (an interrupt among them) stops it at once
    (``stop_pool``)."""
    context = multiprocessing.get_context(start_method())
    closed = tuple(sorted(_CLOSED_IN_WORKERS)) if context.get_start_method() == "fork" else ()  # else not inherited
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker,
                               initargs=(os.getpid(), closed, shared))
    try:
        yield pool
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown()


@contextlib.contextmanager
def signals_deferred():
    """SIGINT and SIGTERM wait until the block is done (a record written
    whole, and counted); in the main thread of a POSIX system only."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    signals = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, signals)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def one_line_error(error: BaseException) -> str:
    """``Type: first line of the message``: an error as a record keeps it."""
    return f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"


_UNSHARED = object()


def run_all(work: Callable, items: Sequence, keep: Callable[[int, object], None], *, workers: int = 1,
            executor: Executor | None = None, progress: Callable[[int, int], None] | None = None,
            shared=_UNSHARED) -> None:
    """``work(item)`` — ``work(shared, item)`` if ``shared`` is given: a
    picklable value every item's work needs (a task), sent once to each
    worker of an own pool (its initializer's argument), with each item to
    an ``executor`` — for each of ``items`` — on ``executor`` (any
    ``concurrent.futures.Executor``: a Dask client's, a process pool) if
    given, else on a pool of ``workers`` processes (``worker_pool``), else
    (one worker, or one item) here — and ``keep(index, result)`` here as
    each completes, with SIGINT and SIGTERM deferred (a result is kept
    whole, once), then ``progress(items kept, len(items))``.  ``work`` is
    a picklable module-level function (or a ``functools.partial`` of one)
    that keeps its items' errors apart in its results; an error it raises
    propagates.
    An interrupt (KeyboardInterrupt, ``Terminated``) keeps the results
    finished by then, cancels the others, stops an own pool's workers at
    once and propagates."""
    kept: set = set()

    def kept_whole(index, result):
        with signals_deferred():
            keep(index, result)
            kept.add(index)
        if progress is not None:
            progress(len(kept), len(items))

    call = work if shared is _UNSHARED else functools.partial(work, shared)
    if executor is None and (workers <= 1 or len(items) <= 1):
        for index, item in enumerate(items):
            kept_whole(index, call(item))
        return
    with contextlib.ExitStack() as stack:
        if executor is not None:
            futures = {executor.submit(call, item): index for index, item in enumerate(items)}
        elif shared is _UNSHARED:
            pool = stack.enter_context(worker_pool(min(workers, len(items))))
            futures = {pool.submit(work, item): index for index, item in enumerate(items)}
        else:
            pool = stack.enter_context(worker_pool(min(workers, len(items)), shared))
            futures = {pool.submit(_with_shared, work, item): index for index, item in enumerate(items)}
        try:
            for future in as_completed(futures):
                kept_whole(futures[future], future.result())
        except KeyboardInterrupt:
            for future in futures:
                future.cancel()
            for future, index in futures.items():
                if index not in kept and future.done() and not future.cancelled() and future.exception() is None:
                    keep(index, future.result())
            raise
