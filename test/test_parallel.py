"""sstp_ros.parallel: the core works without Dask; parallel work without it says what to do."""

import sys

import pytest

from sstp_ros import parallel
from sstp_ros.errors import InputError


def _square(x: int) -> int:
    return x * x


@pytest.fixture
def no_dask(monkeypatch):
    """As if dask.distributed were not installed (an import of it fails)."""
    monkeypatch.setitem(sys.modules, "distributed", None)
    monkeypatch.setattr(parallel, "_CLIENTS", {})


def test_without_dask_serial_work_runs_and_parallel_work_is_refused(no_dask):
    assert parallel.default_workers() == 1
    assert parallel.map_tasks(_square, [(i,) for i in range(5)]) == [0, 1, 4, 9, 16]
    with pytest.raises(InputError, match=r"needs dask\.distributed: pip install"):
        parallel.map_tasks(_square, [(1,), (2,)], workers=2)
    with pytest.raises(InputError, match="needs dask"):
        parallel.map_tasks(_square, [(1,)], scheduler="tcp://127.0.0.1:1")


def test_unreachable_scheduler_is_one_clear_error(monkeypatch):
    monkeypatch.setattr(parallel, "_CLIENTS", {})
    with pytest.raises(InputError, match=r"--scheduler tcp://127\.0\.0\.1:9: cannot connect"):
        parallel.map_tasks(_square, [(1,)], scheduler="tcp://127.0.0.1:9")


def test_workers_are_forked_only_from_a_process_without_dds_or_threads():
    """A fork copies every lock a native DDS thread may hold, which no Python thread count
    sees; such a process spawns its workers."""
    import subprocess
    import threading

    probe = ("from sstp_ros import parallel; print(parallel._fork_is_safe()); "
             "import rclpy; print(parallel._fork_is_safe())")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["True", "False"]
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait)
    thread.start()
    try:
        assert not parallel._fork_is_safe()
    finally:
        stop.set()
        thread.join()
