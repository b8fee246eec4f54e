"""run-sweep on a real Dask cluster on localhost (a scheduler and two worker processes started
with dask's own CLI, bound to 127.0.0.1, stopped by PID): the table equals the local run's, and
a worker killed mid-sweep loses no point and doubles none."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from dask.distributed import Client
from sweep_cases import tiny_sweep

from experiment_runner import sweep as sweeps

DASK = str(Path(sys.executable).parent / "dask")


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(10)


def _wait(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(address, {worker name: its process}) of a scheduler and two single-thread workers."""
    work = tmp_path_factory.mktemp("dask")
    scheduler_file = work / "scheduler.json"
    processes = []

    def start(name: str, *args: str) -> subprocess.Popen:
        log = (work / f"{name}.log").open("w")
        process = subprocess.Popen([DASK, *args], stdout=log, stderr=subprocess.STDOUT,
                                   cwd=work, start_new_session=True)
        processes.append(process)
        return process

    try:
        start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0",
              "--no-dashboard", "--scheduler-file", str(scheduler_file))
        _wait(scheduler_file.is_file, 60, "the scheduler's file")
        _wait(lambda: "address" in scheduler_file.read_text(), 10, "the scheduler's address")
        address = json.loads(scheduler_file.read_text())["address"]
        workers = {name: start(name, "worker", address, "--host", "127.0.0.1", "--name", name,
                               "--nthreads", "1", "--no-nanny", "--no-dashboard",
                               "--local-directory", str(work / name))
                   for name in ("w1", "w2")}
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address, workers
    finally:
        for process in reversed(processes):
            _stop(process)


@pytest.fixture(scope="module")
def local_table(tmp_path_factory):
    output = tmp_path_factory.mktemp("local")
    sweeps.run_sweep(tiny_sweep(), output, workers=1, show_progress=False)
    return (output / "sweep.csv").read_text()


def test_the_table_on_dask_equals_the_local_one(cluster, local_table, tmp_path):
    address, _ = cluster
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(tiny_sweep().to_dict()))
    assert sweeps.main([str(path), "--output", str(tmp_path / "dask"), "--scheduler", address,
                        "--quiet"]) == 0
    assert (tmp_path / "dask" / "sweep.csv").read_text() == local_table


def test_a_worker_killed_mid_sweep_loses_no_point_and_doubles_none(cluster, tmp_path):
    address, workers = cluster
    sweep = sweeps.Sweep.from_dict({**tiny_sweep().to_dict(), "random": {
        "samples": 12, "seed": 5, "uniform": {"plant.platform.payload_mass_kg": [0.0, 5.0]}}})
    expected = tmp_path / "local"
    sweeps.run_sweep(sweep, expected, workers=1, show_progress=False)
    yielded: list[int] = []

    def counted(s, points):
        for row in sweeps.run_on_dask(s, points, address):
            yielded.append(int(row["point"]))
            yield row

    done = threading.Event()
    errors: list[BaseException] = []

    def run() -> None:
        try:
            sweeps.run_sweep(sweep, tmp_path / "dask", show_progress=False, runner=counted)
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            errors.append(exc)
        finally:
            done.set()

    victim = workers["w1"]
    with Client(address, timeout="30s") as client:
        thread = threading.Thread(target=run)
        thread.start()

        def victim_busy() -> bool:
            processing = {client.scheduler_info()["workers"][w]["name"]: keys
                          for w, keys in client.processing().items()}
            return bool(processing.get("w1")) and len(yielded) >= 2

        _wait(victim_busy, 120, "w1 to be running a point after two rows came in")
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait(10)
        assert not done.is_set(), "the sweep ended before the worker was killed"
        thread.join(300)
    assert not errors, errors
    assert sorted(yielded) == list(range(sweep.size))  # every point once: none lost or twice
    assert ((tmp_path / "dask" / "sweep.csv").read_text()
            == (expected / "sweep.csv").read_text())
