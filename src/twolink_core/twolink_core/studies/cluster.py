"""A study's chunks on a Dask distributed cluster (``twolink simulate --cluster``; no ROS).

:class:`DaskChunks` has the two methods of :class:`twolink_core.studies.study.LocalChunks`: it
submits every chunk as one task (:func:`twolink_core.studies.study.batch_chunk`, a pure function
of its scenarios) and yields the results as they complete, so the study's rows are the
local run's bit for bit and its progress follows the cluster. A worker that dies mid-task
is Dask's to handle: the scheduler re-runs the tasks it held on another worker (up to
``distributed.scheduler.allowed-failures`` times, 3 by default); each task's result is
taken once, and the study runner refuses a row filled twice.

Addresses: ``tcp://HOST:PORT`` (or ``HOST:PORT``) of a running scheduler, whose workers
must have twolink installed (the same version: the tasks are pickled by reference), or
``local:N`` for a cluster of N worker processes on this machine, bound to 127.0.0.1 and
closed with the study.
"""
from __future__ import annotations

from collections.abc import Iterator
from collections.abc import Sequence
import os

from twolink_core.errors import ParameterError

LOCAL_PREFIX = 'local:'
MAX_LOCAL_WORKERS = 256


def parse_address(text: str) -> tuple[str, int | None]:
    """('local', N) for ``local:N``, else (scheduler address, None); ParameterError if
    malformed."""
    text = (text or '').strip()
    if text.startswith(LOCAL_PREFIX):
        count = text[len(LOCAL_PREFIX):]
        if not count.isdigit() or not 1 <= int(count) <= MAX_LOCAL_WORKERS:
            raise ParameterError('--cluster', text, f'local:N needs 1 <= N <= '
                                 f'{MAX_LOCAL_WORKERS} worker processes')
        return 'local', int(count)
    host = text.removeprefix('tcp://')
    name, sep, port = host.rpartition(':')
    if not sep or not name or not port.isdigit() or not 0 < int(port) < 65536:
        raise ParameterError('--cluster', text, 'must be local:N or a scheduler address '
                             'tcp://HOST:PORT')
    return f'tcp://{host}', None


def _worker_threads() -> int:
    """Cores a task may use on the worker running it (its Dask thread count)."""
    try:
        from distributed import get_worker
        return max(1, int(get_worker().state.nthreads))
    except (ImportError, ValueError, AttributeError):
        return 1


def _batch_task(scenarios, record_period_s: float, final_window_s: float) -> tuple:
    from twolink_core.studies.study import batch_chunk
    return batch_chunk(scenarios, record_period_s, final_window_s, _worker_threads())


def _scalar_task(job: tuple) -> tuple:
    from twolink_core.studies.study import scalar_metrics
    return scalar_metrics(*job)


class DaskChunks:
    """Study chunks as Dask tasks; a context manager that closes what it opened."""

    def __init__(self, address: str, connect_timeout_s: float = 30.0) -> None:
        kind, workers = parse_address(address)
        try:
            from distributed import Client
            from distributed import LocalCluster
        except ImportError:
            raise ParameterError('--cluster', address, 'needs the distributed package '
                                 '(pip install distributed)') from None
        self.cluster = None
        if kind == 'local':
            # one thread per worker process: numba's threads and Dask's would compete
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                        processes=True, host='127.0.0.1',
                                        dashboard_address=None)
            address = self.cluster.scheduler_address
        try:
            self.client = Client(address, timeout=connect_timeout_s)
        except (OSError, TimeoutError) as err:
            if self.cluster is not None:
                self.cluster.close()
            raise ParameterError('--cluster', address,
                                 f'cannot reach the scheduler ({err})') from None
        self.name = address
        self.submitted = 0

    @property
    def threads(self) -> int:
        """Worker threads across the cluster now."""
        return sum(self.client.nthreads().values())

    def warm_up(self) -> float:
        """Compile the kernel on every worker now (numba's cache makes it a load); the
        slowest worker's seconds."""
        from twolink_core.sim.batch import warm_up
        return max(self.client.run(warm_up).values(), default=0.0)

    def worker_pids(self) -> dict[str, int]:
        """Process id of every worker, by worker address."""
        return self.client.run(os.getpid)

    def _gather(self, futures: list) -> Iterator[tuple[int, tuple]]:
        from distributed import as_completed
        index = {f.key: k for k, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                yield index[future.key], future.result()
        finally:
            self.client.cancel(futures)

    def batch(self, chunks: Sequence[Sequence], record_period_s: float,
              final_window_s: float) -> Iterator[tuple[int, tuple]]:
        """(chunk index, :func:`~twolink_core.studies.study.batch_chunk` output) as tasks
        finish."""
        futures = [self.client.submit(_batch_task, list(c), record_period_s, final_window_s,
                                      pure=False) for c in chunks]
        self.submitted += len(futures)
        return self._gather(futures)

    def scalar(self, jobs: Sequence[tuple]) -> Iterator[tuple[int, tuple]]:
        """(job index, :func:`~twolink_core.studies.study.scalar_metrics` output) as tasks
        finish."""
        futures = [self.client.submit(_scalar_task, job, pure=False) for job in jobs]
        self.submitted += len(futures)
        return self._gather(futures)

    def close(self) -> None:
        """Disconnect; a local cluster is shut down."""
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self) -> DaskChunks:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
