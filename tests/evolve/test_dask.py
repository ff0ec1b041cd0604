"""dask.distributed on loopback: real worker processes give the local result."""

from __future__ import annotations

import numpy as np
import pytest

from evolve import run, sweep


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, host="127.0.0.1")
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_dask_populations_and_sweeps_equal_the_local_run(tmp_path, make_config, client, h):
    cfg = make_config(populations=3, generations=5, checkpoint_every=2)
    local = run(cfg, tmp_path / "local", progress="none")
    remote = run(cfg, tmp_path / "dask", dask=client, progress="none")
    assert remote.fitness == local.fitness
    assert np.array_equal(remote.genome, local.genome)
    for a, b in zip(local.finals, remote.finals):
        assert np.array_equal(a.genomes, b.genomes)
        assert np.array_equal(a.final_fitness, b.final_fitness)
    assert h.csv_rows(tmp_path / "dask" / "logbook.csv") == \
        h.csv_rows(tmp_path / "local" / "logbook.csv")
    workers = {w for w in client.run(lambda: __import__("os").getpid()).values()}
    assert len(workers) == 2

    swept = sweep(cfg, [7, 8], dask=client, progress="none")
    assert swept[0].fitness == local.fitness
    assert swept[1].fitness == run(cfg.replace(seed=8), progress="none").fitness
