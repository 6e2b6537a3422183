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
* ``--dask local`` runs its LocalCluster (scheduler, nannies, workers) in a helper process
  of its own session (:func:`serve_local_cluster`): a terminal's Ctrl-C, which reaches the
  sweep's process group, never reaches it, its processes start with SIGINT ignored (an
  ignored signal stays ignored through exec, so no worker installs Python's handler, not
  even while it imports), its log lines stay off the terminal, and the sweep stops the
  whole group (``killpg``) when it is done, interrupted or failed.  The helper watches
  the sweep as a pool worker does and its workers watch the helper, so a ``kill -9`` of
  the sweep leaves nothing behind either.
"""

from __future__ import annotations

import collections
import contextlib
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexrail.errors import FlexrailError

__all__ = ["Engine", "WorkerDied", "pool_engine", "dask_engine", "signals_blocked",
           "serve_local_cluster", "DASK_HINT"]

DASK_HINT = ('the Dask engine needs the sweep extra: pip install "flexrail[sweep]" (in a '
             'checkout: pip install ".[sweep]")')
_PARENT_POLL_SECONDS = 0.2
_CLUSTER_START_SECONDS = 120.0     # the helper's LocalCluster up, or it is one line
_CLUSTER_CLOSE_SECONDS = 10.0      # a finished sweep's cluster closing, then it is killed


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


class _LocalCluster:
    """The parent's side of :func:`serve_local_cluster`: the helper process (leader of its
    own process group), its scheduler address, and stopping the whole group."""

    def __init__(self, jobs: int) -> None:
        import dask.config
        root = str(Path(__file__).resolve().parents[3])     # the folder that holds flexrail
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, (root, env.get("PYTHONPATH"))))
        # the configuration of this process (files, environment, dask.config.set), as
        # LocalCluster's own workers would inherit it
        env["DASK_INTERNAL_INHERIT_CONFIG"] = dask.config.serialize(dask.config.global_config)
        self.stderr: collections.deque[str] = collections.deque(maxlen=20)
        self.proc = None
        read, write = os.pipe()
        try:
            with signals_blocked():     # a Ctrl-C now is raised once self.proc is set
                self.proc = subprocess.Popen(
                    [sys.executable, "-c", "from flexrail.runtime.sweep.engines import "
                     "serve_local_cluster; serve_local_cluster()", str(jobs),
                     str(os.getpid()), str(write)],
                    stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                    pass_fds=(write,), start_new_session=True, env=env)
        except OSError as exc:
            os.close(read)
            raise FlexrailError(f"--dask local: cannot start the LocalCluster's process "
                                f"({exc.strerror})") from None
        finally:
            os.close(write)
        try:
            threading.Thread(target=self._drain, name="flexrail-dask-stderr",
                             daemon=True).start()
            self.address = self._address(read)
        except BaseException:
            self.stop(abort=True)
            raise
        finally:
            os.close(read)

    def _drain(self) -> None:
        """The helper's stderr (its workers' too), kept off the terminal: the last lines
        say why, should it fail."""
        for raw in self.proc.stderr:
            line = raw.decode("utf-8", "replace").strip()
            if line:
                self.stderr.append(line)

    def _address(self, fd: int) -> str:
        deadline = time.monotonic() + _CLUSTER_START_SECONDS
        data = b""
        while b"\n" not in data:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise FlexrailError(f"--dask local: the LocalCluster did not start within "
                                    f"{_CLUSTER_START_SECONDS:.0f} s")
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            data += chunk
        line = data.decode("utf-8", "replace").strip()
        if line.startswith("address "):
            return line.removeprefix("address ")
        if not line:
            status = self.proc.wait()
            time.sleep(0.1)        # its last stderr lines
            line = self.stderr[-1] if self.stderr else f"it exited with status {status}"
        raise FlexrailError(f"--dask local: the LocalCluster did not start "
                            f"({line.removeprefix('error ')[:300]})")

    def stop(self, abort: bool) -> None:
        """Stop the helper and every process of its group; ``abort``: at once, else after
        the cluster has had a moment to close."""
        proc = self.proc
        if proc is None:
            return
        if not abort:
            with contextlib.suppress(OSError):
                proc.stdin.close()          # the helper closes its cluster and exits
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(_CLUSTER_CLOSE_SECONDS)
        with contextlib.suppress(OSError):  # whatever of the group is left (its workers)
            os.killpg(proc.pid, signal.SIGKILL)
        with contextlib.suppress(OSError):
            proc.stdin.close()
        proc.wait()
        self.proc = None


def serve_local_cluster() -> None:
    """The helper process of ``--dask local`` (argv: workers, the sweep's pid, the fd to
    write ``address <scheduler address>`` to): a LocalCluster until its stdin closes."""
    import logging
    jobs, parent, fd = (int(a) for a in sys.argv[1:4])
    _watch_parent(parent)       # SIGINT ignored from here on, in the workers too
    try:
        from distributed import LocalCluster
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.CRITICAL)
    except Exception as exc:  # noqa: BLE001 - any failure to start is the sweep's one line
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        os.write(fd, f"error {type(exc).__name__}: {first}\n".encode())
        os._exit(1)
    os.write(fd, f"address {cluster.scheduler_address}\n".encode())
    os.close(fd)
    sys.stdin.buffer.read()     # until the sweep is done with it (or gone)
    with contextlib.suppress(Exception):
        cluster.close(timeout=_CLUSTER_CLOSE_SECONDS / 2)
    os._exit(0)


def _silence_distributed() -> None:
    """distributed's log lines off from here on: once a sweep stops, the client's
    complaints (a scheduler gone, tasks cancelled, a reconnect given up) are not the
    user's business, the sweep says its one line.  distributed's logging configuration
    gives some loggers levels of their own (``distributed.client``), so each one is set,
    and the handlers it put on its loggers drop whatever a later logger sends them."""
    import logging
    names = [n for n in logging.root.manager.loggerDict
             if n == "distributed" or n.startswith("distributed.")]
    for name in names:
        log = logging.getLogger(name)
        log.setLevel(logging.CRITICAL + 1)
        for handler in log.handlers:
            handler.setLevel(logging.CRITICAL + 1)


def dask_engine(address: str, jobs: int) -> Engine:
    try:
        from distributed import Client, wait
        from distributed.scheduler import KilledWorker
    except ImportError:
        raise FlexrailError(DASK_HINT) from None
    check_tls(address)
    local = None
    if address == "local":
        local = _LocalCluster(jobs)
        name = f"Dask LocalCluster, {jobs} workers"
    else:
        name = f"Dask cluster at {address}"
    try:
        with signals_blocked():             # the client's threads start here
            try:
                client = Client(local.address if local else address, timeout="20s")
            except Exception as exc:  # noqa: BLE001 - any failure to connect is one line
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise FlexrailError(f"--dask {address}: cannot connect ({first[:300]})") \
                    from None
    except BaseException:
        if local is not None:
            local.stop(abort=True)
        raise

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
        _silence_distributed()
        if local is not None and abort:
            local.stop(abort=True)          # the workers stop now, not after their chunks
        with contextlib.suppress(Exception):
            client.close(timeout=5)
        if local is not None:
            local.stop(abort=False)

    try:
        workers = max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - a scheduler that cannot say: assume one per core here
        workers = jobs
    return Engine(name, workers, submit, wait_any, result, close)
