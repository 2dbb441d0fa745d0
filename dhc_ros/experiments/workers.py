"""Where the runs of `dhc experiments` run: this process, a pool of processes, or a Dask cluster.

Every experiment cuts its runs into tasks and hands them to one Workers object
(open_workers), which returns each task's result as it completes. A result depends only on its
task (see runner's docstring), so the place and the order of the work do not change a number;
the caller files each result under its key. Workers checks that every key arrives exactly once
before the caller writes anything: a Dask worker lost in the middle of a task makes the
scheduler compute that task again elsewhere, and a lost or doubled chunk would otherwise be a
silent hole or a doubled row in the tables.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass

__all__ = [
    'CONNECT_TIMEOUT_S',
    'LOCAL_PREFIX',
    'WorkerError',
    'Workers',
    'open_workers',
    'parse_scheduler',
]

LOCAL_PREFIX = 'local:'
# How long to wait for a scheduler to answer, and then for its first worker, before giving up:
# an unreachable address must be an error, not a hang.
CONNECT_TIMEOUT_S = 10.0
# Address schemes of distributed's comms that reach another machine without extra packages.
_SCHEMES = ('tcp', 'tls', 'ws', 'wss')
_ADDRESS = re.compile(r'^(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9a-fA-F:.]+\]|[^\s:/\[\]]+):(?P<port>\d+)$')


class WorkerError(OSError):
    """The workers could not deliver every result (unreachable, lost for good, or inconsistent).

    An OSError, as the other failures of the environment: `dhc` reports it in one line, exit 2.
    """


def parse_scheduler(text: str) -> str:
    """Check a --scheduler value: 'local:N' (N >= 1) or a scheduler address 'tcp://host:port'.

    Returns the value unchanged; raises ValueError naming what is wrong.
    """
    if text.startswith(LOCAL_PREFIX):
        n = text[len(LOCAL_PREFIX):]
        if not n.isdigit() or int(n) < 1:
            raise ValueError(f'{text!r}: local:N needs N >= 1 worker processes')
        return text
    m = _ADDRESS.match(text)
    if m is None:
        raise ValueError(f'{text!r} is neither local:N nor a scheduler address like tcp://host:8786')
    scheme = m['scheme'] or 'tcp'
    if scheme not in _SCHEMES:
        raise ValueError(f'{text!r}: unknown scheme {scheme}:// (expected one of '
                         f'{", ".join(s + "://" for s in _SCHEMES)})')
    if not 0 < int(m['port']) < 65536:
        raise ValueError(f'{text!r}: port {m["port"]} is outside 1..65535')
    return text


def _single_threaded(fn: Callable, task):
    # A Dask worker is a long-lived process of its own: OpenCV's threads are switched off there
    # before each task (cheap, and a restarted worker gets it too), as the pool's initializer does.
    import cv2
    cv2.setNumThreads(1)
    return fn(task)


def _init_pool_worker() -> None:
    import signal

    import cv2
    cv2.setNumThreads(1)
    # Ctrl-C goes to the whole process group; the parent alone decides to stop (it terminates
    # the pool), so the workers do not die with a traceback each.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@dataclass
class Workers:
    """Runs tasks and yields their results as they complete.

    kind is 'process' (this process), 'pool' (spawned processes) or 'dask'. describe() is what
    results.json records; command() the part of the command line that chose them.
    """

    kind: str
    count: int  # processes, or Dask workers connected when the sweep started
    scheduler: str | None = None  # the --scheduler value (dask only)
    _pool: object = None
    _client: object = None

    def describe(self) -> dict:
        if self.kind == 'dask':
            return {'scheduler': self.scheduler, 'workers': self.count}
        return {'jobs': self.count}

    def command(self) -> list[str]:
        if self.kind == 'dask':
            return ['--scheduler', self.scheduler]
        return ['--jobs', str(self.count)]

    def __str__(self) -> str:
        if self.kind == 'dask':
            return f'{self.count} Dask workers at {self.scheduler}'
        return f'{self.count} jobs'

    def run(self, fn: Callable, tasks: Sequence, key: Callable[[object], Hashable]) -> Iterator:
        """Yield fn(task) for every task, in the order they complete.

        fn must be a module-level function (the processes import it) returning (key, value),
        where key equals key(task). Raises WorkerError if a result's key is not one of the
        tasks', arrives twice, or is missing at the end.
        """
        expected = [key(t) for t in tasks]
        pending = set(expected)
        if len(pending) != len(expected):
            raise ValueError('two tasks have the same key')
        for result in self._results(fn, tasks):
            k = result[0]
            if k not in pending:
                what = 'twice' if k in expected else 'that no task has'
                raise WorkerError(f'the workers returned a result {what}: key {k!r}')
            pending.discard(k)
            yield result
        if pending:
            raise WorkerError(f'{len(pending)} of {len(expected)} tasks returned no result, e.g. '
                              f'{min(pending)!r}')

    def _results(self, fn, tasks) -> Iterator:
        if self.kind == 'process':
            import cv2
            threads = cv2.getNumThreads()
            cv2.setNumThreads(1)
            try:
                for t in tasks:
                    yield fn(t)
            finally:
                cv2.setNumThreads(threads)
        elif self.kind == 'pool':
            yield from self._pool.imap_unordered(fn, tasks)
        else:
            yield from self._dask_results(fn, tasks)

    def _dask_results(self, fn, tasks) -> Iterator:
        from distributed import KilledWorker, as_completed
        from distributed.client import FutureCancelledError

        client = self._client
        # pure=False: a new key per submission, so a second sweep never reuses cached results.
        futures = [client.submit(_single_threaded, fn, t, pure=False) for t in tasks]
        try:
            for future in as_completed(futures, loop=client.loop):
                try:
                    result = future.result()
                except KilledWorker as exc:
                    raise WorkerError(
                        f'Dask gave up on a task after its workers died repeatedly '
                        f'(distributed.scheduler.allowed-failures) at {self.scheduler}: {exc}') from None
                except FutureCancelledError as exc:
                    # The scheduler went away (or someone cancelled the sweep's tasks there).
                    raise WorkerError(f'lost the Dask scheduler at {self.scheduler}: the sweep\'s '
                                      f'tasks were cancelled ({exc})') from None
                future.release()
                yield result
        finally:
            # On an error or Ctrl-C nothing queued keeps the cluster busy.
            client.cancel([f for f in futures if not f.done()])


@contextlib.contextmanager
def open_workers(jobs: int | None = None, scheduler: str | None = None) -> Iterator[Workers]:
    """The workers of a command: `jobs` processes (1: this process) or a Dask scheduler.

    scheduler is 'local:N' (a LocalCluster of N single-threaded worker processes on 127.0.0.1,
    no dashboard, stopped on exit) or an address. A scheduler that does not answer, or has no
    worker, within CONNECT_TIMEOUT_S raises WorkerError naming the address.
    """
    if (jobs is None) == (scheduler is None):
        raise ValueError('give either jobs or scheduler')
    if scheduler is None:
        if jobs < 1:
            raise ValueError(f'jobs must be >= 1, got {jobs}')
        if jobs == 1:
            yield Workers('process', 1)
            return
        import multiprocessing
        # Fresh interpreters ('spawn'), never forks of a process whose OpenCV or BLAS threads
        # may hold locks. On an exception (Ctrl-C) the pool is terminated at once.
        pool = multiprocessing.get_context('spawn').Pool(jobs, initializer=_init_pool_worker)
        try:
            yield Workers('pool', jobs, _pool=pool)
        except BaseException:
            pool.terminate()
            raise
        else:
            pool.close()
        finally:
            pool.join()
        return
    parse_scheduler(scheduler)
    with contextlib.ExitStack() as stack:
        from distributed import Client, LocalCluster

        if scheduler.startswith(LOCAL_PREFIX):
            n = int(scheduler[len(LOCAL_PREFIX):])
            cluster = stack.enter_context(LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, host='127.0.0.1',
                dashboard_address=None))
            address = cluster.scheduler_address
        else:
            address = scheduler
        try:
            client = stack.enter_context(Client(address, timeout=CONNECT_TIMEOUT_S,
                                                set_as_default=False))
        except OSError as exc:
            raise WorkerError(f'no Dask scheduler answered at {scheduler} within '
                              f'{CONNECT_TIMEOUT_S:g} s ({exc})') from None
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError:
            raise WorkerError(f'the Dask scheduler at {scheduler} has no worker after '
                              f'{CONNECT_TIMEOUT_S:g} s (start some: dask worker {address})') from None
        yield Workers('dask', len(client.nthreads()), scheduler=scheduler, _client=client)
