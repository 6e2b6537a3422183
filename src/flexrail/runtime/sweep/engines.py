"""The sweep's engines: a local process pool or Dask, with nothing left running.

* Workers start with SIGINT blocked (the mask is inherited through spawn; the parent
  blocks it only while it starts them), then ignore it: a Ctrl-C on the terminal, which
  reaches the whole process group, is the parent's alone, so no worker prints a
  traceback, not even one still importing numpy.
* Pool workers watch their parent (``PR_SET_PDEATHSIG`` on Linux, and a thread that
  polls ``getppid``) and exit when it dies, by ``kill -9`` included.
* A pool worker that dies (killed, out of memory) is a :class:`WorkerDied` naming the
  chunk it held; the chunks that finished are the caller's to keep.
* On an interrupt or an error the workers are stopped at once, not after their chunks.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from flexrail.errors import FlexrailError

__all__ = ["Engine", "WorkerDied", "pool_engine", "dask_engine", "signals_blocked",
           "DASK_HINT"]

DASK_HINT = ('the Dask engine needs the sweep extra: pip install "flexrail[sweep]" (in a '
             'checkout: pip install ".[sweep]")')
_PARENT_POLL_SECONDS = 0.2


class WorkerDied(FlexrailError):
    """A worker process died while it held a chunk."""


@dataclass
class Engine:
    name: str
    workers: int
    submit: Callable[[Callable, tuple], Any]
    wait_any: Callable[[Iterable[Any]], set]
    result: Callable[[Any], Any]
    close: Callable[[bool], None]          # close(abort): abort stops workers at once


@contextlib.contextmanager
def signals_blocked():
    """SIGINT blocked in this thread (and in the processes and threads it starts); a
    Ctrl-C that comes meanwhile is delivered when the block ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _watch_parent(parent: int) -> None:
    """In a pool worker: ignore SIGINT, and exit as soon as ``parent`` is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)      # PR_SET_PDEATHSIG
    except (OSError, AttributeError):    # pragma: no cover - not Linux: the thread does it
        pass
    if os.getppid() != parent:
        os._exit(1)

    def watch():
        while True:
            time.sleep(_PARENT_POLL_SECONDS)
            if os.getppid() != parent:
                os._exit(1)
    threading.Thread(target=watch, name="flexrail-parent-watch", daemon=True).start()


def pool_engine(jobs: int) -> Engine:
    import concurrent.futures
    import multiprocessing
    from concurrent.futures.process import BrokenProcessPool
    # spawn: a fresh interpreter that reads the one-thread settings when numpy loads.
    # The executor's queues start multiprocessing's resource tracker, which inherits this
    # environment: after a kill -9 of flexrail it cleans up the semaphores without a
    # warning on the terminal
    old = os.environ.get("PYTHONWARNINGS")
    os.environ["PYTHONWARNINGS"] = ",".join(filter(None, (
        old, "ignore:resource_tracker:UserWarning")))
    try:
        ex = concurrent.futures.ProcessPoolExecutor(
            jobs, mp_context=multiprocessing.get_context("spawn"), initializer=_watch_parent,
            initargs=(os.getpid(),))
    finally:
        if old is None:
            os.environ.pop("PYTHONWARNINGS", None)
        else:
            os.environ["PYTHONWARNINGS"] = old

    def submit(fn, args):
        with signals_blocked():          # a worker may be started here
            return ex.submit(fn, *args)

    def wait_any(futures):
        return concurrent.futures.wait(list(futures),
                                       return_when=concurrent.futures.FIRST_COMPLETED).done

    def result(fut):
        try:
            return fut.result()
        except BrokenProcessPool:
            raise WorkerDied("a worker process died") from None

    def close(abort: bool):
        if abort:         # Ctrl-C, an error: stop the workers now, not after their chunks
            for proc in list(getattr(ex, "_processes", {}).values()):
                with contextlib.suppress(OSError):
                    proc.terminate()
        ex.shutdown(wait=True, cancel_futures=True)

    return Engine(f"local process pool, {jobs} workers", jobs, submit, wait_any, result,
                  close)


def check_tls(address: str) -> None:
    """A ``tls://`` address needs Dask's TLS settings: flexrail passes none of its own."""
    if address.lower().startswith("tls://"):
        import dask
        if not dask.config.get("distributed.comm.tls.client.cert", None):
            raise FlexrailError(f"--dask {address}: a TLS scheduler needs Dask's TLS "
                                f"settings (distributed.comm.tls.ca-file, .client.cert, "
                                f".client.key in the Dask configuration); none are set")


def dask_engine(address: str, jobs: int) -> Engine:
    try:
        import logging

        from distributed import Client, LocalCluster, wait
        from distributed.scheduler import KilledWorker
    except ImportError:
        raise FlexrailError(DASK_HINT) from None
    check_tls(address)
    cluster = None
    with signals_blocked():             # the cluster's threads and processes start here
        if address == "local":
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL)
            client = Client(cluster)
            name = f"Dask LocalCluster, {jobs} workers"
        else:
            try:
                client = Client(address, timeout="20s")
            except Exception as exc:  # noqa: BLE001 - any failure to connect is one line
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise FlexrailError(f"--dask {address}: cannot connect ({first[:300]})") \
                    from None
            name = f"Dask cluster at {address}"

    def submit(fn, args):
        return client.submit(fn, *args, pure=False)

    def wait_any(futures):
        return set(wait(list(futures), return_when="FIRST_COMPLETED").done)

    def result(fut):
        try:
            return fut.result()
        except KilledWorker:
            raise WorkerDied("Dask gave up on the chunk after its workers died") from None

    def close(abort: bool):
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
        with contextlib.suppress(Exception):
            client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()

    try:
        workers = max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - a scheduler that cannot say: assume one per core here
        workers = jobs
    return Engine(name, workers, submit, wait_any, result, close)
