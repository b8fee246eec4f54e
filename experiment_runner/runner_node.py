"""``experiment-runner`` / ``ros2 run experiment_runner runner``: one experiment through the graph.

Examples::

    experiment-runner --controller pdf --output results/try
    experiment-runner --experiment my_experiment.yaml --output results/try
    experiment-runner --controller smc --set plant.fidelity=analytical \\
        --set controller_parameters.k1=32 --set trajectory.cycles=1 --output results/try
    experiment-runner --controller external --set external_package=my_pkg \\
        --set external_executable=my_controller --output results/try
    experiment-runner --repeat results/try/bags/cyclic --output results/again

Exit codes: 0 the run completed; 1 the run failed or was stopped by SIGINT or SIGTERM (the
reason is printed, the bag is closed and complete up to that step; a disk that fills stops
the recording before it is full); 2 the configuration is invalid, or the bag's estimated size
exceeds the free space under --output (unless --no-space-check); nothing was started.
"""
import argparse
import json
import sys
from pathlib import Path

import yaml

from experiment_runner.bag.reader import CONFIGURATION_TOPIC, iter_messages
from experiment_runner.experiment import Experiment, set_setting
from experiment_runner.graph import RunOptions, run_experiment
from experiment_runner.processes import DISCOVERY_RANGES, GraphError
from experiment_runner.space import space_problem
from platform_sim.stopping import stop_on_signals

MAX_DOMAIN_ID = 232  # the highest whose ports Fast DDS can compute (ROS 2's domain ID docs)


def configuration_of(bag: Path) -> dict:
    """The configuration a bag of this runner carries (its latched configuration message)."""
    for item in iter_messages(bag, [CONFIGURATION_TOPIC]):
        return json.loads(item.message.data)
    raise ValueError(f"{bag}: no {CONFIGURATION_TOPIC} message; not a bag of this runner")


def build_experiment(args: argparse.Namespace) -> Experiment:
    if args.repeat:
        data = configuration_of(Path(args.repeat))["experiment"]
    elif args.experiment:
        data = Experiment.from_file(Path(args.experiment)).to_dict()
    else:
        data = {"name": args.name or f"{args.controller}_run", "controller": args.controller}
    if args.controller and (args.repeat or args.experiment):
        data["controller"] = args.controller
    if args.name:
        data["name"] = args.name
    for item in args.set or []:
        if "=" not in item:
            raise ValueError(f"--set {item}: expected key=value")
        key, text = item.split("=", 1)
        set_setting(data, key, yaml.safe_load(text))  # YAML: numbers, booleans, lists
    return Experiment.from_dict(data)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="experiment-runner", description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--experiment", help="experiment YAML file")
    p.add_argument("--repeat", help="a bag recorded by this runner: run its configuration again")
    p.add_argument("--controller", help="smc, pdf, external (an executable of yours the runner "
                   "starts) or remote (started elsewhere: the runner waits for it in its "
                   "domain); overrides the file")
    p.add_argument("--name", help="experiment name (the bag's folder name)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override one setting, e.g. plant.drive.force_limit_n=200")
    p.add_argument("--output", default="results/runs", help="folder for bags/ and logs/")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    p.add_argument("--domain", type=int, metavar="ID",
                   help="the ROS domain to run in (leased: refused while another run holds it);"
                        " default: a free one, printed at start")
    p.add_argument("--discovery-range", choices=DISCOVERY_RANGES, default="LOCALHOST",
                   help="ROS_AUTOMATIC_DISCOVERY_RANGE of the run's nodes: SUBNET lets a "
                        "controller on another host in the same domain take part")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--foxglove", type=int, metavar="PORT",
                   help="serve the run live to Foxglove on ws://127.0.0.1:PORT")
    p.add_argument("--no-space-check", action="store_true",
                   help="start even if the bag's estimated size exceeds the free space (the "
                        "recording then stops before the disk is full)")
    p.add_argument("--print-config", action="store_true",
                   help="print the complete configuration as JSON and exit")
    return p


def main(argv: list[str] | None = None) -> int:
    stop_on_signals()
    argv = sys.argv[1:] if argv is None else argv
    if "--ros-args" in argv:
        argv = argv[:argv.index("--ros-args")]
    args = parser().parse_args(argv)
    if not (args.experiment or args.repeat or args.controller):
        args.controller = "pdf"
    if args.domain is not None and not 0 <= args.domain <= MAX_DOMAIN_ID:
        print(f"experiment-runner: --domain {args.domain}: a ROS domain is 0..{MAX_DOMAIN_ID}",
              file=sys.stderr)
        return 2
    try:
        experiment = build_experiment(args)
    except (ValueError, OSError, KeyError) as exc:
        print(f"experiment-runner: invalid experiment: {exc}", file=sys.stderr)
        return 2
    if args.print_config:
        print(json.dumps(experiment.to_dict(), indent=2, sort_keys=True))
        return 0
    output = Path(args.output)
    options = RunOptions(compression=args.compression, show_progress=not args.quiet,
                         domain_id=args.domain, discovery_range=args.discovery_range,
                         foxglove_port=args.foxglove)
    if not args.no_space_check:
        try:
            problem = space_problem(experiment, output, args.compression)
        except (ValueError, OSError) as exc:
            problem = f"{experiment.name}: cannot estimate the bag's size: {exc}"
        if problem:
            print(f"experiment-runner: {problem}", file=sys.stderr)
            return 2
    try:
        result = run_experiment(experiment, output / "bags" / experiment.name,
                                output / "logs" / experiment.name, options)
    except GraphError as exc:
        print(f"experiment-runner: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # the output folder or its logs cannot be made (a full disk)
        print(f"experiment-runner: {experiment.name}: {exc.strerror or exc}"
              f"{f' ({exc.filename})' if exc.filename else ''}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # while the graph started or closed; in the loop, a GraphError
        print(f"experiment-runner: {experiment.name}: interrupted (the bag, if begun, is "
              f"closed: {output / 'bags' / experiment.name})", file=sys.stderr)
        return 1
    print(f"{experiment.name}: {result.steps} steps in {result.wall_s:.1f} s -> {result.bag}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
