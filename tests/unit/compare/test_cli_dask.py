"""A Dask LocalCluster started for a sweep: quiet on a shared machine (no dashboard, no fixed port)."""

from __future__ import annotations

import distributed

from compare.harness.executors import DaskExecutor


class FakeFuture:
    def __init__(self, value):
        self.value = value

    def result(self):
        return self.value


class FakeClient:
    def __init__(self, cluster):
        self.cluster = cluster

    def submit(self, fn, job, key=None, pure=True):
        return FakeFuture(fn(job))

    def close(self):
        pass


def test_the_local_cluster_has_no_dashboard_and_no_fixed_http_port(monkeypatch):
    started = []

    class FakeCluster:
        def __init__(self, **kwargs):
            started.append(kwargs)

        def close(self):
            pass

    monkeypatch.setattr(distributed, "LocalCluster", FakeCluster)
    monkeypatch.setattr(distributed, "Client", FakeClient)
    monkeypatch.setattr(distributed, "as_completed", lambda futures: iter(futures))
    assert sorted(DaskExecutor(None, workers=2).map_unordered(abs, [-1, -2])) == [(0, 1), (1, 2)]
    (kwargs,) = started
    assert kwargs["n_workers"] == 2 and kwargs["dashboard_address"] is None
    # port 0: the scheduler's HTTP server takes a free port, so a second cluster finds nothing taken to warn about
    assert kwargs["scheduler_kwargs"] == {"dashboard": False, "dashboard_address": "127.0.0.1:0"}
