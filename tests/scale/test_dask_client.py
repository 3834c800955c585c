"""The Dask seam: a real LocalCluster with 2 workers, results in order, a worker killed
mid-map loses no result (the task is retried)."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from daq.scale import SchedulerError, dask_client, map_tasks


def square(x: int) -> int:
    return x * x


def slow_pid(x: int) -> tuple[int, int]:
    time.sleep(0.3)
    return x, os.getpid()


def test_local_cluster_maps_in_order() -> None:
    with dask_client(workers=2) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        assert map_tasks(client, square, list(range(20)), progress=False) == [
            x * x for x in range(20)]


def test_a_killed_worker_loses_no_result() -> None:
    with dask_client(workers=2) as client:
        pids = sorted(client.run(os.getpid).values())
        # kill one worker while the 12 tasks (0.3 s each, 2 at a time) are under way
        threading.Timer(0.5, os.kill, args=(pids[0], signal.SIGKILL)).start()
        out = map_tasks(client, slow_pid, list(range(12)), progress=False)
        assert [x for x, _ in out] == list(range(12))


def test_unreachable_scheduler_is_a_clear_error() -> None:
    with pytest.raises(SchedulerError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        with dask_client("tcp://127.0.0.1:9", timeout_s=2.0):
            pass
