"""(e) of ``make bench``: the analysis of one bag, timed, in a process whose memory is its own.

``python -m benchmarks.analysis_memory BAG`` prints one JSON line: the wall time of loading and
summarising the bag, the process's resident memory before (imports done) and at its peak, and
the bytes of the decoded arrays the analysis keeps; peak minus baseline over those bytes says
whether memory is bounded by what is kept, or by the bag.
"""
import json
import sys
import time

import numpy as np

from experiment_runner.analyse_cli import summarise
from experiment_runner.bag.reader import load_run
from experiment_runner.processes import memory_mb


def _array_bytes(value) -> int:
    """The bytes of the numpy arrays in ``value`` and in its dataclass fields, one level down."""
    if isinstance(value, np.ndarray):
        return value.nbytes
    return sum(v.nbytes for v in getattr(value, "__dict__", {}).values()
               if isinstance(v, np.ndarray))


def main(bag: str) -> None:
    baseline_mb = memory_mb("VmRSS")
    start = time.perf_counter()
    record = load_run(bag)
    summarise(record)
    elapsed_s = time.perf_counter() - start
    kept = sum(_array_bytes(v) for v in vars(record).values())
    print(json.dumps({"analysis_s": elapsed_s, "baseline_rss_mb": baseline_mb,
                      "peak_rss_mb": memory_mb("VmHWM"),
                      "decoded_arrays_mb": kept / 2**20,
                      "steps": int(record.state_time_ns.size)}))


if __name__ == "__main__":
    main(sys.argv[1])
