"""Where a campaign's runs execute: a process pool whose workers leave Ctrl-C to the command and
end with it (a watchdog thread), stopping them at once, or a Dask cluster.

The command's main thread touches a pool only with SIGINT and SIGTERM held (held_signals): an
interrupt raised inside concurrent.futures' own locking (wait() takes every future's lock in a
loop) leaves a lock taken, the pool's manager thread blocks on it for good and shutdown waits
for that thread forever. So a wait polls (POLL_SECONDS) and a signal takes effect between
polls."""

from __future__ import annotations

import multiprocessing
import multiprocessing.context
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ProcessPoolExecutor, wait
from typing import Any

from ..sim.simulate import held_signals
from .spec import CampaignError

#: The longest a wait on the pool holds off a Ctrl-C.
POLL_SECONDS = 0.1

#: How long stopped workers get to die of SIGTERM before they are killed.
STOP_GRACE_SECONDS = 5.0


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)  # the campaign process died (e.g. SIGKILL): do not linger as an orphan


def _worker_init(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the campaign process's to handle
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked since it started
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


class _Worker(multiprocessing.context.SpawnProcess):
    """A pool process started with SIGINT blocked (the mask outlives exec) until _worker_init
    ignores it: a Ctrl-C while it still imports is not its traceback on the terminal."""

    def start(self) -> None:
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            super().start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


class _Spawn(multiprocessing.context.SpawnContext):
    Process = _Worker


def stop_workers(executor: Any) -> None:
    """End a process pool's workers now (on Ctrl-C: a batch in flight would take seconds to
    finish; its runs are not written, so a rerun does them again). The pool's own thread then
    finds it broken and may trip over futures already cancelled (InvalidStateError): that is
    the end we asked for, not an error to print."""
    from concurrent.futures import InvalidStateError

    previous = threading.excepthook

    def quiet(args: threading.ExceptHookArgs) -> None:
        if not issubclass(args.exc_type, InvalidStateError):
            previous(args)

    threading.excepthook = quiet
    with held_signals():  # a second Ctrl-C takes effect once they are gone
        calls = getattr(executor, "_call_queue", None)
        if calls is not None:  # its feeder may block on a pipe no worker reads (gh-107219)
            calls.cancel_join_thread()
        processes = list((getattr(executor, "_processes", None) or {}).values())
        for process in processes:
            process.terminate()
        deadline = time.monotonic() + STOP_GRACE_SECONDS
        for process in processes:
            process.join(max(0.0, deadline - time.monotonic()))
            if process.is_alive():  # the pool's manager thread would wait for it forever
                process.kill()
                process.join()


def gather(executor: Any, fn: Callable[[Any], Any], items: Iterable[Any],
           each: Callable[[Any], None] | None = None) -> list[Any]:
    """fn of every item on executor, the results in order (the first task's error raised, as
    Executor.map), waited for in polls with SIGINT and SIGTERM held; each (if given) is called
    with every result as it arrives, so a caller can keep what finished before a stop."""
    futures: list[Future] = []
    try:
        with held_signals():
            futures = [executor.submit(fn, item) for item in items]
        unseen = list(futures) if each is not None else []
        while True:
            with held_signals():
                pending = wait(futures, POLL_SECONDS).not_done
                for future in [f for f in unseen if f.done()]:
                    unseen.remove(future)
                    each(future.result())  # type: ignore[misc]
                if not pending:
                    return [future.result() for future in futures]
    finally:
        with held_signals():
            for future in futures:
                future.cancel()


def run_on_pool(job: Callable[[Any], Any], todo: list[Any], workers: int | None = None,
                each: Callable[[Any], None] | None = None) -> list[Any]:
    """job of every item of todo on a process pool of `workers` (default: all cores), in
    order (each: as gather's); on Ctrl-C the workers end at once (nothing is waited for)."""
    pool = process_pool(workers)  # its workers leave Ctrl-C to this process
    try:
        return gather(pool, job, todo, each)
    except KeyboardInterrupt:
        stop_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def quiet_resource_tracker() -> None:
    """Start multiprocessing's resource tracker told to keep quiet about 'leaked semaphore
    objects': when a pool's process is killed (SIGTERM, SIGKILL) the tracker unlinks its
    semaphores, as it should, then warns on the terminal of what it just cleaned up."""
    import sys
    from multiprocessing import resource_tracker

    quiet = "ignore:resource_tracker:UserWarning:multiprocessing.resource_tracker"
    if quiet not in sys.warnoptions:  # the tracker's command line takes the -W options from here
        sys.warnoptions.append(quiet)
    resource_tracker.ensure_running()


def process_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """The default executor: `workers` spawned processes (default os.cpu_count()), reused."""
    quiet_resource_tracker()
    return ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1, mp_context=_Spawn(),
                               initializer=_worker_init, initargs=(os.getpid(),))


def dask_client(address: str) -> Any:
    """A dask.distributed Client on the scheduler at address (dask imported only here)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise CampaignError("--scheduler: needs dask.distributed, which is not installed: "
                            "pip install 'ahv-codegen[dask]'") from None
    try:
        return Client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CampaignError(f"--scheduler: cannot connect to {address!r} ({text})") from None

