"""Long runs a user can stop: worker pools an interrupt takes down, the
cores a run may use, and SIGTERM as an exception the commands handle.

Ctrl-C (SIGINT) raises ``KeyboardInterrupt`` in the main process; inside
``sigterm_raises`` SIGTERM raises ``Terminated``, a ``KeyboardInterrupt``
too, so one ``except KeyboardInterrupt`` serves both: a command keeps what
finished (a sweep's records, simulate's schemes), the pool's workers are
killed, and the command exits ``EXIT_INTERRUPTED`` (130 = 128 + SIGINT) or
``EXIT_TERMINATED`` (143 = 128 + SIGTERM).  The workers ignore SIGINT (a
terminal's Ctrl-C reaches the whole process group): the main process
decides, and takes them down.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from concurrent.futures import ProcessPoolExecutor

EXIT_INTERRUPTED = 128 + signal.SIGINT       # 130
EXIT_TERMINATED = 128 + signal.SIGTERM       # 143
STOP_TIMEOUT = 1.0                           # s a worker has to end after SIGTERM before SIGKILL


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


def _ignore_interrupts() -> None:
    """A worker's start: Ctrl-C is for the main process; SIGTERM kills (the
    main process's handler, inherited through fork, is dropped)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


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
def worker_pool(workers: int):
    """A process pool of ``workers`` processes that ignore SIGINT; leaving
    it normally waits for its work, leaving it by an exception (an
    interrupt among them) stops it at once (``stop_pool``)."""
    pool = ProcessPoolExecutor(workers, initializer=_ignore_interrupts)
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
