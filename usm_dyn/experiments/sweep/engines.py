"""Where a sweep's samples run: in this process, on a local Dask cluster, or
on an existing Dask cluster. The two Dask engines share everything but how
they get their client; none of them schedules work itself.

Every engine yields rows as samples finish, in any order. A Dask task whose
worker dies is rerun elsewhere by the scheduler (up to its
``distributed.scheduler.allowed-failures``); a sample that kills every worker
it runs on is a ``failed`` row. A scheduler that goes away is not the samples'
fault: the engine raises :class:`~usm_dyn.errors.EngineInterrupted`, the rows
that came back are kept and ``--resume`` runs the others.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time
from abc import ABC, abstractmethod
from typing import Iterable, Iterator
from urllib.parse import urlsplit

from usm_dyn.errors import EngineInterrupted, ParameterError, UsmError
from usm_dyn.experiments.sweep.task import SampleTask, failed_row, run_sample

#: Dask configuration of the workers a LocalEngine starts. The workers'
#: statistical profiler takes the GIL every 10 ms to sample the running task's
#: stack: measured on 16 samples of 20 s compiled thesis-motion, it made their
#: integration 32 % slower (14.7 s against 11.2 s in this process; 10.4 s with
#: it off). An external cluster's workers take the same setting from the
#: environment: ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``.
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}
#: Modules a worker imports when it starts (``dask worker --preload``), so that
#: its first sample does not pay for importing Pinocchio, casadi and the package
#: (about 2 s): that is the worker's start-up, not the sample's.
WORKER_PRELOAD = ("usm_dyn.experiments.sweep.task",)


class Engine(ABC):
    """Runs :class:`~usm_dyn.experiments.sweep.task.SampleTask` and yields their rows as they finish.

    Use as a context manager: ``with LocalEngine(2) as engine: ...``.
    """

    #: What it is, for the summary.
    label: str = ""

    def __enter__(self) -> "Engine":
        # Nested ``with`` blocks (the caller's, then run_sweep's): the one that
        # started the engine closes it, so a caller's engine stays up for its next sweep.
        owned = not self.started
        if owned:
            self.start()
        self._owned = [*getattr(self, "_owned", []), owned]
        return self

    def __exit__(self, *exc) -> None:
        owned = getattr(self, "_owned", [])
        if not owned or owned.pop():
            self.close()

    @property
    def started(self) -> bool:
        """Whether the workers are acquired (:meth:`start`)."""
        return False

    def start(self) -> None:
        """Acquire the workers."""

    def close(self) -> None:
        """Release them."""

    @abstractmethod
    def rows(self, tasks: Iterable[SampleTask]) -> Iterator[dict]:
        """The rows of ``tasks``, as they finish."""

    def running(self) -> int:
        """Samples running now (for the progress bar)."""
        return 0


class SerialEngine(Engine):
    """Every sample in this process, one after the other (no Dask)."""

    label = "serial (this process)"

    def rows(self, tasks):
        self._running = 1
        for task in tasks:
            yield run_sample(task)
        self._running = 0

    def running(self) -> int:
        return getattr(self, "_running", 0)


class DaskEngine(Engine):
    """The samples as tasks of a Dask ``distributed`` client (:meth:`connect`)."""

    def __init__(self):
        self._client = None
        self._keys: set[str] = set()
        self._last_poll, self._running = 0.0, 0

    @abstractmethod
    def connect(self):
        """A connected ``distributed.Client``."""

    @property
    def started(self) -> bool:
        return self._client is not None

    def start(self) -> None:
        if self._client is None:
            self._client = self.connect()

    def close(self) -> None:
        if self._client is not None:
            with _no_second_interrupt():
                self._client.close()
            self._client = None

    @property
    def client(self):
        """The connected ``distributed.Client`` (the engine must be started)."""
        if self._client is None:
            raise UsmError(f"{type(self).__name__}: not started (use it as a context manager)")
        return self._client

    def rows(self, tasks):
        from distributed import as_completed

        tasks = list(tasks)
        futures = {}
        for task in tasks:
            # The key names the sample: a rerun after a worker's death keeps it,
            # and a resubmitted sample cannot be a second, different task.
            key = f"usm-sample-{task.sample.index}-{task.sample.sample_id}"
            futures[self.client.submit(run_sample, task, key=key, pure=False, retries=0)] = task
            self._keys.add(key)
        for future in as_completed(futures):
            task = futures.pop(future)
            self._keys.discard(future.key)
            if future.status == "finished":
                row = future.result()
            else:
                exc = _exception(future)
                if not _killed_worker(exc):
                    # A cancelled future, a closed connection: the scheduler went away, the sample did not fail.
                    lost = len(futures) + 1
                    for other in futures:
                        other.release()
                    raise EngineInterrupted(
                        f"lost the Dask scheduler ({type(exc).__name__}: {exc}) with {lost} sample"
                        f"{'s' if lost != 1 else ''} unfinished; the finished rows are kept, --resume runs the rest",
                        lost,
                    )
                row = failed_row(task.sample, f"every worker that ran it died ({type(exc).__name__}: {exc})")
            future.release()
            yield row

    def running(self) -> int:
        now = time.monotonic()
        if now - self._last_poll >= 1.0:
            self._last_poll = now
            try:
                # processing() lists what each worker holds, queued included: at most nthreads run.
                threads = self.client.nthreads()
                self._running = sum(
                    min(threads.get(worker, 1), sum(1 for k in keys if k in self._keys))
                    for worker, keys in self.client.processing().items()
                )
            except Exception:  # a progress count is not worth failing the sweep
                pass
        return self._running


#: How long a LocalCluster may take to shut down [s].
CLOSE_TIMEOUT_S = 20.0


@contextlib.contextmanager
def _no_second_interrupt():
    """Ctrl-C ignored while a cluster shuts down: a second one there left its
    processes to the interpreter's exit handlers, which printed tracebacks.
    SIGTERM still ends the process; the shutdown itself has a time limit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _exception(future) -> BaseException:
    """The future's exception, or the one that asking for it raises (a closed client)."""
    try:
        exc = future.exception(timeout=5)
    except BaseException as raised:  # noqa: BLE001 - CancelledError is a BaseException
        if isinstance(raised, KeyboardInterrupt):
            raise
        return raised
    return exc if exc is not None else RuntimeError(f"task {future.status}")


def _killed_worker(exc: BaseException) -> bool:
    """True for the scheduler's verdict that the task killed its workers."""
    from distributed.scheduler import KilledWorker

    return isinstance(exc, KilledWorker)


def parse_scheduler_address(address) -> str:
    """``tcp://HOST:PORT``, checked, or a ParameterError saying what was expected.

    Only plain TCP is accepted: ``tls://`` needs certificates the command line
    does not take, and ``inproc://`` is a scheduler of this very process.
    """
    expected = "expected tcp://HOST:PORT with PORT in 1..65535"
    if not isinstance(address, str):
        raise ParameterError(f"--scheduler: {expected}, got {address!r}")
    parts = urlsplit(address.strip())
    if parts.scheme != "tcp":
        raise ParameterError(f"--scheduler {address}: {expected} (the scheme {parts.scheme or 'none'!r} is not tcp)")
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None or not 1 <= port <= 65535 or parts.path not in ("", "/"):
        raise ParameterError(f"--scheduler {address}: {expected}")
    return f"tcp://{parts.netloc}"


class LocalEngine(DaskEngine):
    """A ``distributed.LocalCluster`` of worker processes, one thread each.

    Args:
        workers: Worker processes (default: the number of cores).
    """

    def __init__(self, workers: int | None = None):
        super().__init__()
        n = (os.cpu_count() or 1) if workers is None else workers
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ParameterError(f"--workers: expected an integer >= 1, got {workers!r}")
        self.n_workers = n
        self.label = f"Dask LocalCluster, {n} worker process{'es' if n > 1 else ''}"
        self._cluster = None

    def connect(self):
        import dask
        from distributed import Client, LocalCluster

        try:
            with dask.config.set(WORKER_CONFIG):
                # No dashboard; the scheduler's HTTP routes (health, metrics) on a free port, not
                # on 8787, which another cluster on the machine may hold.
                self._cluster = LocalCluster(
                    n_workers=self.n_workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    scheduler_kwargs={"dashboard_address": ":0"},
                    silence_logs=logging.ERROR,
                    preload=list(WORKER_PRELOAD),
                )
        except Exception as exc:
            raise UsmError(
                f"cannot start a Dask LocalCluster of {self.n_workers} workers ({exc}); a script that "
                'starts one must run it under `if __name__ == "__main__":` (the workers are new '
                "processes that import the script)"
            ) from exc
        return Client(self._cluster)

    def close(self) -> None:
        super().close()
        if self._cluster is not None:
            with _no_second_interrupt():
                self._cluster.close(timeout=CLOSE_TIMEOUT_S)
            self._cluster = None


class SchedulerEngine(DaskEngine):
    """An existing Dask cluster, through its scheduler's address.

    Args:
        address: ``tcp://HOST:PORT`` of a running ``dask scheduler``.
        timeout: Time to wait for the scheduler [s].
    """

    def __init__(self, address: str, timeout: float = 30.0):
        super().__init__()
        self.address, self.timeout = parse_scheduler_address(address), float(timeout)
        self.label = f"Dask scheduler at {address}"

    def connect(self):
        from distributed import Client

        try:
            client = Client(self.address, timeout=self.timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsmError(f"--scheduler {self.address}: cannot reach the Dask scheduler ({exc})") from exc
        n = sum(client.nthreads().values())
        if n == 0:
            try:
                client.wait_for_workers(1, timeout=self.timeout)
            except TimeoutError:
                client.close()
                raise UsmError(
                    f"--scheduler {self.address}: the scheduler has no workers (start some with "
                    f"`dask worker {self.address}`)"
                ) from None
            n = sum(client.nthreads().values())
        self.label = f"Dask scheduler at {self.address}, {n} worker thread{'s' if n != 1 else ''}"
        return client
