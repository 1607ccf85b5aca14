"""``bench paper --scheduler``: the same trials on a Dask cluster (a local one, on loopback) give the same numbers."""

from __future__ import annotations

import json

import pytest

from benchmarks import paper
from tests.benchmarks.test_bench import _strip_times

distributed = pytest.importorskip("distributed")


def test_dask_scheduler_matches_serial():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None, processes=True
    ) as cluster:
        on_dask = _strip_times(paper.run(2, quick=True, scheduler=cluster.scheduler_address))
    serial = _strip_times(paper.run(2, quick=True, workers=1))
    assert json.dumps(on_dask["cells"], sort_keys=True) == json.dumps(serial["cells"], sort_keys=True)
