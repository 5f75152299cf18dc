"""Studies on a Dask cluster: the local run's rows bit for bit, progress per chunk, and a
worker killed mid-study recovered by Dask without a lost or duplicated row."""
import os
import signal

import numpy as np
import pytest

from twolink_core.errors import ParameterError
from twolink_core.sim.simulation import Scenario
from twolink_core.studies import study

distributed = pytest.importorskip('distributed')
from twolink_core.studies.cluster import DaskChunks  # noqa: E402
from twolink_core.studies.cluster import parse_address  # noqa: E402


def study_arms():
    """A gain sweep crossed with a Monte Carlo, plus two LuGre arms (the scalar path)."""
    base = Scenario(duration_s=0.6)
    arms = study.build_arms(base, [study.parse_sweep('controller.joint1.p=10:40:4')],
                            study.MonteCarlo(count=12, seed=7))
    robot = base.robot
    lugre = base.replace(robot=robot.replace(friction=robot.friction.replace(model='lugre')),
                         plant=base.plant.replace(substeps=10))     # stiff: 10 sub-steps
    return arms + [study.StudyArm({}, lugre), study.StudyArm({}, lugre)]


def assert_same_rows(a, b):
    assert a.n_arms == b.n_arms
    for name in a.metrics:
        assert np.array_equal(a.metrics[name], b.metrics[name]), name
    for name in ('position', 'reference', 'voltage', 'inputs'):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name


@pytest.mark.parametrize('text,expected', [('local:2', ('local', 2)),
                                           ('tcp://10.0.0.1:8786', ('tcp://10.0.0.1:8786',
                                                                    None)),
                                           ('sched:8786', ('tcp://sched:8786', None))])
def test_addresses_parse(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize('text', ['local:0', 'local:x', 'local:', 'nohost', 'tcp://h:0',
                                  'h:70000', ''])
def test_bad_addresses_are_refused_naming_the_option(text):
    with pytest.raises(ParameterError, match='--cluster'):
        parse_address(text)


@pytest.mark.timeout(240)
@pytest.mark.multicore                      # a Dask cluster of several processes
def test_cluster_rows_equal_the_local_run_and_survive_a_killed_worker():
    arms = study_arms()
    local = study.run_study(arms, chunk_arms=4)
    with DaskChunks('local:2') as runner:
        assert runner.threads == 2
        before = runner.worker_pids()
        progress = []
        killed = []

        def on_progress(p):
            progress.append(p.done)
            if len(progress) == 2:                 # mid-study: the others still queued
                pid = next(iter(before.values()))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
        remote = study.run_study(arms, chunk_arms=4, runner=runner, progress=on_progress)
        assert killed
        assert remote.runner == runner.name and remote.chunks == 12 + 2
        assert remote.scalar_arms == 2
        assert_same_rows(local, remote)
        # one report per task, growing to every arm (none twice: the runner refuses that)
        assert len(progress) == 14 and progress == sorted(progress)
        assert progress[-1] == len(arms)
        print(f'FIGURE cluster_killed_worker_rows={remote.n_arms}/{len(arms)}')
    # a second study on a fresh cluster, no kill: the same rows again
    with DaskChunks('local:1') as runner:
        assert_same_rows(local, study.run_study(arms, chunk_arms=16, runner=runner))


def test_unreachable_scheduler_is_one_clear_error():
    with pytest.raises(ParameterError, match='cannot reach the scheduler'):
        DaskChunks('tcp://127.0.0.1:9', connect_timeout_s=1.0)
