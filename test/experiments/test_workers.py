"""`dhc experiments --scheduler`: a Dask cluster gives the --jobs numbers, survives a lost worker,
and refuses bad addresses clearly (budget: under 60 s per test on 2 cores)."""

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import dask
import pytest
from distributed import Client, LocalCluster

from dhc_ros.cli import experiments_command
from dhc_ros.cli.main import main
from dhc_ros.experiments import runner, workers
from dhc_ros.experiments.feature_loop import FeatureLoopOptions

SETTINGS = FeatureLoopOptions()
# Where the results.json of two sweeps may differ: how long they took, and where they ran.
WHERE = ('command', 'jobs', 'scheduler', 'workers', 'timing')


def _args(*argv):
    parser = argparse.ArgumentParser()
    experiments_command.add_arguments(parser)
    return parser.parse_args(list(argv))


def _results(path):
    with open(os.path.join(path, 'results.json')) as f:
        return json.load(f)


def _cluster(n_workers):
    # Nanny processes (processes=True), as `dask worker` starts them: a killed worker is restarted.
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host='127.0.0.1',
                        dashboard_address=None)


def test_a_local_cluster_gives_the_jobs_numbers_digit_for_digit(tmp_path):
    outs = {}
    for where in (('--jobs', '2'), ('--scheduler', 'local:2')):
        out = tmp_path / where[1].replace(':', '')
        assert experiments_command.run(_args('alpha', '--runs', '20', '--seed', '4', *where,
                                             '--out', str(out), '--no-progress')) == 0
        outs[where[0]] = out
    jobs, dask_ = _results(outs['--jobs']), _results(outs['--scheduler'])
    assert {k: v for k, v in jobs.items() if k not in WHERE} == \
        {k: v for k, v in dask_.items() if k not in WHERE}
    for name in ('alpha_runs.csv', 'alpha.md'):
        assert (outs['--jobs'] / name).read_text() == (outs['--scheduler'] / name).read_text()
    assert dask_['scheduler'] == 'local:2' and dask_['workers'] == 2 and 'jobs' not in dask_
    assert dask_['command'] == ['dhc', 'experiments', 'alpha', '--runs', '20', '--seed', '4',
                                '--scheduler', 'local:2']
    assert jobs['command'][-2:] == ['--jobs', '2'] and jobs['jobs'] == 2


def _pid_of_a_busy_worker(client) -> tuple[int, tuple]:
    """The process id of a worker that is computing tasks right now, and those tasks' keys."""
    for _ in range(200):
        busy = {w: keys for w, keys in client.processing().items() if keys}
        if busy:
            addr, keys = next(iter(busy.items()))
            return client.run(os.getpid, workers=[addr])[addr], keys
        time.sleep(0.05)
    raise AssertionError('no worker became busy within 10 s')


def _times_started(client, key) -> int:
    """How often the scheduler sent a task to a worker (its transition log)."""
    return sum(1 for s in client.story(key) if s[0] == 'scheduler' and s[3] == 'processing')


def test_a_worker_killed_mid_sweep_costs_a_retry_not_a_row():
    runs = 60  # 2 conditions x 6 chunks of 10
    with workers.open_workers(jobs=2) as pool:
        expected = runner.run_experiment('alpha', runs, 2, SETTINGS, workers=pool).rows
    killed = []
    done = []
    with _cluster(2) as cluster, Client(cluster.scheduler_address, set_as_default=False) as spy:
        def progress(n):
            done.append(n)
            if not killed:  # after the first chunk: some done, most still to do
                pid, keys = _pid_of_a_busy_worker(spy)
                os.kill(pid, signal.SIGKILL)
                killed.extend(keys)
        with workers.open_workers(scheduler=cluster.scheduler_address) as dask_workers:
            got = runner.run_experiment('alpha', runs, 2, SETTINGS, progress=progress,
                                        workers=dask_workers).rows
        # The chunks the killed worker was computing were computed again.
        assert killed and all(_times_started(spy, k) >= 2 for k in killed)
        # The nanny brought a new worker process up in place of the killed one.
        spy.wait_for_workers(2, timeout=30)
    assert sum(done) == 2 * runs
    assert got == expected


def test_a_sweep_whose_workers_keep_dying_fails_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / 'out'
    # No retry allowed: the first worker lost while computing makes Dask give up (KilledWorker).
    with dask.config.set({'distributed.scheduler.allowed-failures': 0}), _cluster(2) as cluster, \
            Client(cluster.scheduler_address, set_as_default=False) as spy:
        def kill():
            os.kill(_pid_of_a_busy_worker(spy)[0], signal.SIGKILL)
        killer = threading.Thread(target=kill)
        killer.start()
        code = main(['experiments', 'alpha', '--runs', '60', '--scheduler', cluster.scheduler_address,
                     '--no-progress', '--out', str(out)])
        killer.join()
    assert code == 2
    err = capsys.readouterr().err
    assert 'Dask gave up on a task' in err and cluster.scheduler_address in err
    assert not out.exists() and os.listdir(tmp_path) == []


def test_every_chunk_must_arrive_exactly_once(monkeypatch):
    tasks = [(0, 0), (0, 10), (1, 0)]

    def work(task):
        return task, [task]

    w = workers.Workers('process', 1)
    assert sorted(k for k, _ in w.run(work, tasks, key=tuple)) == sorted(tasks)
    with pytest.raises(workers.WorkerError, match='twice'):
        list(w.run(lambda t: ((0, 0), []), tasks, key=tuple))
    with pytest.raises(workers.WorkerError, match='that no task has'):
        list(w.run(lambda t: ((9, 9), []), tasks, key=tuple))
    monkeypatch.setattr(workers.Workers, '_results', lambda self, fn, ts: (fn(t) for t in ts[:-1]))
    with pytest.raises(workers.WorkerError, match='1 of 3 tasks returned no result'):
        list(w.run(work, tasks, key=tuple))


@pytest.mark.parametrize('argv, message', [
    (['--jobs', '2', '--scheduler', 'local:2'], 'not allowed with argument'),
    (['--scheduler', 'local:0'], 'local:N needs N >= 1'),
    (['--scheduler', 'local:two'], 'local:N needs N >= 1'),
    (['--scheduler', 'tcp://127.0.0.1'], 'neither local:N nor a scheduler address'),
    (['--scheduler', 'somewhere'], 'neither local:N nor a scheduler address'),
    (['--scheduler', 'http://127.0.0.1:8786'], 'unknown scheme http://'),
    (['--scheduler', 'tcp://127.0.0.1:70000'], 'outside 1..65535'),
])
def test_bad_scheduler_arguments_give_a_clear_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(['experiments', 'alpha', '--runs', '1'] + argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_addresses_distributed_accepts_pass():
    for text in ('tcp://10.0.0.5:8786', 'tls://sched.lan:8786', '127.0.0.1:8786', 'tcp://[::1]:8786',
                 'local:3'):
        assert workers.parse_scheduler(text) == text


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_the_docs_commands_make_a_cluster_and_a_lost_scheduler_is_a_clear_error(tmp_path, capsys):
    # `dask scheduler` and `dask worker` as docs/experiments.md starts them on several machines.
    dask_cli = os.path.join(os.path.dirname(sys.executable), 'dask')
    address = f'tcp://127.0.0.1:{_free_port()}'
    procs = [subprocess.Popen([dask_cli, 'scheduler', '--host', '127.0.0.1', '--port',
                               address.rsplit(':', 1)[1], '--no-dashboard'],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([dask_cli, 'worker', address, '--nworkers', '2', '--nthreads',
                                       '1', '--no-dashboard'],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout=30, set_as_default=False) as spy:
            spy.wait_for_workers(2, timeout=30)
        out = tmp_path / 'ok'
        assert main(['experiments', 'alpha', '--runs', '10', '--scheduler', address,
                     '--no-progress', '--out', str(out)]) == 0
        assert _results(out)['scheduler'] == address and _results(out)['workers'] == 2

        def lose_the_scheduler(n):
            if procs[0].poll() is None:
                procs[0].kill()
                procs[0].wait()
        with workers.open_workers(scheduler=address) as dask_workers:
            with pytest.raises(workers.WorkerError, match=f'lost the Dask scheduler at {address}'):
                runner.run_experiment('alpha', 60, 0, SETTINGS, progress=lose_the_scheduler,
                                      workers=dask_workers)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_an_unreachable_scheduler_is_a_clear_error_not_a_hang(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(workers, 'CONNECT_TIMEOUT_S', 2.0)
    address = f'tcp://127.0.0.1:{_free_port()}'
    out = tmp_path / 'out'
    assert main(['experiments', 'alpha', '--runs', '1', '--scheduler', address, '--no-progress',
                 '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert f'no Dask scheduler answered at {address} within 2 s' in err
    assert not out.exists()


def test_a_scheduler_without_workers_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(workers, 'CONNECT_TIMEOUT_S', 1.0)
    out = tmp_path / 'out'
    with _cluster(0) as cluster:
        assert main(['experiments', 'alpha', '--runs', '1', '--scheduler', cluster.scheduler_address,
                     '--no-progress', '--out', str(out)]) == 2
    assert f'the Dask scheduler at {cluster.scheduler_address} has no worker' in capsys.readouterr().err
    assert not out.exists()
