"""Starting and stopping the graph's processes, isolated in their own ROS domain (no rclpy).

Executables are found exactly as ``ros2 run`` finds them: the package's prefix from the ament
index (``AMENT_PREFIX_PATH``), then ``lib/<package>/<executable>``. Each process gets its own
process group and is stopped by its PID: SIGINT to the group, then SIGKILL after a grace period.
Domains are leased with a lock file, so concurrent runs and tests on one machine never share one.
"""
import ctypes
import fcntl
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_prefix

from platform_sim.dds import use_discovery_profile

DOMAIN_RANGE = range(1, 101)  # 0 is the default domain of everyone else on the machine
# A fixed place, not $TMPDIR: every process on the machine must see the same leases.
_LOCK_DIR = Path("/tmp/servo_emulator_domains")


class GraphError(RuntimeError):
    """A one-line reason why the graph could not be started or did not finish."""


class DomainLease:
    """Exclusive use of one ROS_DOMAIN_ID on this machine while the lease is held."""

    def __init__(self, preferred: int | None = None) -> None:
        _LOCK_DIR.mkdir(exist_ok=True)
        candidates = [preferred] if preferred is not None else list(DOMAIN_RANGE)
        start = os.getpid() % len(candidates)
        for domain in candidates[start:] + candidates[:start]:
            handle = open(_LOCK_DIR / f"{domain}.lock", "w")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            self.domain_id, self._handle = domain, handle
            return
        raise GraphError(f"no free ROS domain in {candidates[0]}..{candidates[-1]}")

    def release(self) -> None:
        self._handle.close()

    def __enter__(self) -> "DomainLease":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def with_own_prefix(env: dict[str, str]) -> dict[str, str]:
    """``env`` with this install's prefix first on AMENT_PREFIX_PATH (the wheels do not set it,
    and without it neither ``ros2 run`` nor the ament index finds our packages)."""
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
                if p and p != sys.prefix]
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    return env


DISCOVERY_RANGES = ("LOCALHOST", "SUBNET")  # ROS_AUTOMATIC_DISCOVERY_RANGE's we run with


def graph_environment(domain_id: int, base: dict[str, str] | None = None,
                      discovery_range: str = "LOCALHOST") -> dict[str, str]:
    """The environment of every process of one graph: its domain, its discovery range
    (localhost-only unless a graph across hosts asks for SUBNET), our Fast DDS discovery profile
    unless it names its own, and this install's prefix on AMENT_PREFIX_PATH."""
    if discovery_range not in DISCOVERY_RANGES:
        raise GraphError(f"discovery range {discovery_range!r}: one of {DISCOVERY_RANGES}")
    env = with_own_prefix(dict(os.environ if base is None else base))
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    use_discovery_profile(env)  # discovery in milliseconds, not seconds (platform_sim/dds.py)
    env["PYTHONUNBUFFERED"] = "1"
    return env


class _QuotedStrings(yaml.SafeDumper):
    """Strings always quoted: rcl's YAML parser reads a bare ``y`` or ``on`` as a boolean."""


_QuotedStrings.add_representer(
    str, lambda dumper, value: dumper.represent_scalar("tag:yaml.org,2002:str", value, style='"'))


def write_parameters_file(path: Path, parameters: dict) -> Path:
    """A ``ros__parameters`` file for every node of the process (``/**``).

    Empty lists are left out: rcl's parser cannot type them, and a node reads an array it was
    not given as empty.
    """
    kept = {k: v for k, v in parameters.items() if v != []}
    path.write_text(yaml.dump({"/**": {"ros__parameters": kept}}, Dumper=_QuotedStrings,
                              sort_keys=True))
    return path


def resolve_executable(package: str, executable: str) -> Path:
    """``<prefix of package>/lib/<package>/<executable>``, as ``ros2 run`` resolves it."""
    with_own_prefix(os.environ)  # a user of the console scripts need not set it
    try:
        prefix = get_package_prefix(package)
    except (PackageNotFoundError, KeyError, ValueError, OSError) as exc:
        raise GraphError(f"package '{package}' not found on AMENT_PREFIX_PATH: {exc}") from None
    path = Path(prefix) / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise GraphError(f"no executable '{executable}' in package '{package}' ({path})")
    return path


def process_age_s() -> float:
    """Seconds since this process was started (its fork: the interpreter's start, and the
    re-exec of the ROS wheels, included); to 10 ms (the kernel's clock ticks)."""
    start_ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
    return time.clock_gettime(time.CLOCK_BOOTTIME) - start_ticks / os.sysconf("SC_CLK_TCK")


def memory_mb(field: str, pid: int | str = "self") -> float | None:
    """A memory figure of /proc/<pid>/status in MB (VmRSS now, VmHWM the peak); None if the
    process is gone. Not getrusage's ru_maxrss: Linux carries that over fork and exec, so a
    child started by a large parent reports the parent's peak."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(f"{field}:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


@dataclass
class NodeProcess:
    """One running executable of the graph, with its log file."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    _log: object = field(repr=False, default=None)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def exit_code(self) -> int | None:
        return self.popen.poll()

    def log_tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])

    def peak_rss_mb(self) -> float | None:
        """Peak resident memory while the process runs; None once it has ended."""
        return memory_mb("VmHWM", self.pid)

    def stop(self, grace_s: float = 5.0) -> int:
        """SIGINT to the process group, SIGKILL after ``grace_s``; returns the exit code."""
        if self.popen.poll() is None:
            _signal_group(self.popen.pid, signal.SIGINT)
            try:
                self.popen.wait(grace_s)
            except subprocess.TimeoutExpired:
                _signal_group(self.popen.pid, signal.SIGKILL)
                self.popen.wait()
        if self._log is not None:
            self._log.close()
        return self.popen.returncode


_PR_SET_PDEATHSIG = 1


def _end_with_parent() -> None:
    """In the child before exec: SIGINT when the runner dies, even by SIGKILL (no orphans)."""
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGINT)


def ignore_sigint() -> None:
    """In the child before exec: SIGINT ignored, as a job started in the background by a
    script (``cmd &``, nohup) inherits it. Tests start every executable so, to prove that each
    installs its own handler (platform_sim.stopping)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _signal_group(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except ProcessLookupError:
        pass


def start_node(name: str, package: str, executable: str, env: dict[str, str], log_dir: Path,
               params_file: Path | None = None, extra_args: list[str] | None = None,
               sigint: int | None = None) -> NodeProcess:
    """Start ``ros2 run <package> <executable>`` equivalently, in a process group of its own;
    ``sigint`` (signal.SIG_IGN or SIG_DFL): the SIGINT disposition it inherits, not ours."""
    path = resolve_executable(package, executable)
    args = [str(path), *(extra_args or [])]
    if params_file is not None:
        args += ["--ros-args", "--params-file", str(params_file)]
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    log = open(log_path, "wb")
    popen = subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True,
                             preexec_fn=_end_with_parent if sigint is None else
                             lambda: (_end_with_parent(), signal.signal(signal.SIGINT, sigint)))
    return NodeProcess(name, popen, log_path, log)


def stop_all(processes: list[NodeProcess], grace_s: float = 5.0) -> None:
    """Stop every process: SIGINT to all at once, then wait; SIGKILL what is left."""
    for p in processes:
        if p.exit_code() is None:
            _signal_group(p.pid, signal.SIGINT)
    deadline = time.monotonic() + grace_s
    for p in processes:
        p.stop(max(0.0, deadline - time.monotonic()))
