"""What the fault tests share: the runner as a process, finding its nodes, waiting."""
import os
import subprocess
import time
import warnings
from pathlib import Path

from ament_index_python.packages import get_package_prefix

from experiment_runner.bag.reader import iter_messages
from experiment_runner.processes import ignore_sigint
from experiment_runner.testing import pids_mentioning
from platform_sim import contract

RUNNER = Path(get_package_prefix("experiment_runner")) / "lib/experiment_runner/runner"


def start_runner(out: Path, *settings: str, name: str = "fault") -> subprocess.Popen:
    """The runner with SIGINT ignored, as a script's background job starts it."""
    args = [str(RUNNER), "--quiet", "--name", name, "--output", str(out)]
    for s in settings:
        args += ["--set", s]
    return subprocess.Popen(args, env=dict(os.environ), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=ignore_sigint)


def node_pid(out: Path, params_file: str) -> int:
    """The PID of the graph node started with ``params_file`` (plant.yaml, controller.yaml)."""
    pids = [p for p in pids_mentioning(str(out)) if params_file in
            Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")]
    assert len(pids) == 1, pids
    return pids[0]


def wait_until(predicate, timeout_s: float, what: str,
               runner: subprocess.Popen | None = None, poll_s: float = 0.05) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if runner is not None and runner.poll() is not None:
            raise AssertionError(f"the runner exited ({runner.returncode}) while waiting for "
                                 f"{what}: {runner.stderr.read()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)


def recorded_steps(out: Path, name: str = "fault") -> int:
    """State messages readable so far in a bag that is still being written."""
    bag = out / "bags" / name
    if not list(bag.glob("*.mcap")):
        return 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a torn last chunk is expected while writing
        try:
            return sum(1 for _ in iter_messages(bag, [contract.STATE_TOPIC]))
        except ValueError:  # created, its magic not written yet
            return 0


def no_processes_left(out: Path) -> bool:
    return pids_mentioning(str(out)) == []
