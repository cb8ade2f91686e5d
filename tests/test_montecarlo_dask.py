"""The Dask engine of `jaxmrac.montecarlo.run` (`executor=`), on a `LocalCluster` of two worker
processes on this machine: the results equal the local run, and killing a worker mid-study
still completes it with every chunk recorded once."""

import os
import signal
import time

import distributed  # the "cluster" extra; the "test" extra installs it too
import numpy as np
import pytest

import jaxmrac as jm
from jaxmrac import montecarlo as mc

pytestmark = pytest.mark.slow

SAMPLES = {"d0": mc.uniform(0.7, 1.3), "gamma": mc.loguniform(200.0, 2000.0)}


@pytest.fixture(scope="module")
def client():
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None)  # fmt: skip
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_dask_results_equal_the_local_run_and_survive_a_killed_worker(client, tmp_path):
    wr = jm.scenarios.wing_rock(mu=85.0)
    kw = dict(n=96, seed=4, chunk_size=16, progress=False)
    local = mc.run(wr, SAMPLES, 3.0, **kw)
    # a worker is killed (SIGKILL) once the first chunk is in: the study still completes
    pids = client.run(os.getpid)
    killed = []

    def kill_one(c, lo, hi):
        if not killed:
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    path = tmp_path / "dask_study"
    t0 = time.time()
    got = mc.run(wr, SAMPLES, 3.0, store=path, executor=client, on_chunk=kill_one, **kw)
    assert killed and time.time() - t0 < 300
    assert mc._store.done_chunks(path) == set(range(6))
    for k in local.metrics:
        np.testing.assert_allclose(got.metrics[k], local.metrics[k], rtol=1e-13, atol=0,
                                   err_msg=k)  # fmt: skip
    for k in local.samples:
        np.testing.assert_array_equal(got.samples[k], local.samples[k])
    # a rerun finds every chunk done and runs nothing
    ran = []
    mc.run(wr, SAMPLES, 3.0, store=path, executor=client, on_chunk=lambda *a: ran.append(a), **kw)
    assert ran == []


def test_executor_needs_a_store(client):
    wr = jm.scenarios.wing_rock(mu=85.0)
    with pytest.raises(ValueError, match="executor= needs store="):
        mc.run(wr, SAMPLES, 3.0, n=8, executor=client, progress=False)
