"""Sweeps: one experiment at many points, a grid of `-S` values or seeds, each point a named DVC
experiment run on a Ray cluster (ktrl.cluster), and the summary of the sweep (ktrl.sweeps).

    python -m ktrl.sweep run NAME --seeds 0 1 2 3 4 --git-remote URL --dvc-remote URL
    python -m ktrl.sweep run NAME --grid lambda_q=0,1 --grid lambda_cyc=0,1 --target evaluate ...
    python -m ktrl.sweep show NAME          the table of metrics/sweeps/NAME.json again
    python -m ktrl.sweep show NAME --write  the same, its metrics taken again from metrics/experiments/

`run` runs every point as `dvc exp run --temp` on a worker of the cluster (docs/sweeps.md: how to
set one up over several machines), pulls the points it finished, snapshots them into
metrics/experiments/<point>.json and writes metrics/sweeps/NAME.json, NAME.md and NAME.png (each
point, then each metric's mean, 95% interval, min and max) and each point's log. It exits
with status 1 when a point failed, after writing all of that.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ktrl import sweeps
from ktrl.cluster import Job, run_sweep
from ktrl.errors import KtError


def _absolute(url: str) -> str:
    """A remote given as a local path, made absolute: a worker runs in a directory of its own."""
    scp_like = ":" in url.split("/", 1)[0] and not Path(url).exists()  # host:path
    if "://" in url or scp_like:
        return url
    return str(Path(url).resolve())


def parser() -> argparse.ArgumentParser:
    """The command line: `run` a sweep, `show` its table."""
    parser = argparse.ArgumentParser(prog="python -m ktrl.sweep", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a sweep on a Ray cluster")
    r.add_argument("name", help="the sweep's name, the prefix of its points' experiment names")
    r.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="a params key and its values (repeat for a grid of several keys)")
    r.add_argument("--seeds", type=int, nargs="+", default=[], help="run every grid point at each seed")
    r.add_argument("--seed-key", default="seed",
                   help="the params key the seeds go to (default seed, which every stage uses; "
                        "correspondence.seed_offset: the correspondence alone)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a -S value common to every point (repeatable)")
    r.add_argument("--target", action="append", default=[], metavar="STAGE",
                   help="the stage(s) each point runs up to (default: the whole pipeline)")
    r.add_argument("--git-remote", required=True, help="a git URL every worker and the driver reach")
    r.add_argument("--dvc-remote", required=True, help="a DVC remote URL every worker and the driver reach")
    r.add_argument("--address", default=None,
                   help="the Ray cluster: host:port of its head, or auto (RAY_ADDRESS, else the one "
                        "`ray start` began here); default: a new local one")
    r.add_argument("--cpus-per-point", type=int, default=1,
                   help="CPUs each point takes, and torch's threads in it (default 1)")
    r.add_argument("--gpus-per-point", type=float, default=0.0,
                   help="GPUs Ray reserves for each point (default 0; a fraction shares one)")
    r.add_argument("--retries", type=int, default=1, help="times a failed point is run again (default 1)")
    r.add_argument("--workdir", default=None, help="where a worker clones the repository (default: its temp)")
    r.add_argument("--rerun", action="store_true",
                   help="run every point, also those the git remote already holds for this commit")
    r.add_argument("--no-cache", action="store_true",
                   help="pull only the points' git refs (metrics, params), not their outputs")
    s = sub.add_parser("show", help="print a sweep's table")
    s.add_argument("name")
    s.add_argument("--write", action="store_true",
                   help="take each finished point's metrics again from metrics/experiments/ (after "
                        "`python -m ktrl.report collect`) and rewrite the sweep's .json, .md and figures")
    return parser


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    try:
        if args.command == "show":
            record = sweeps.read(args.name)
            if args.write:
                for path in sweeps.write(sweeps.with_metrics(record)):
                    print(path)
            print(sweeps.table(record))
            return
        run(args)
    except KtError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


def run(args: argparse.Namespace) -> None:
    """`run`: the sweep's points on the cluster, its record and table written as points finish."""
    sets = [sweeps.parse_setting(t) for t in args.set]
    grid = [sweeps.parse_assignment(g, "--grid") for g in args.grid]
    pts = sweeps.points(args.name, grid, args.seeds, sets, args.seed_key)
    sweeps.check_keys(pts)
    if args.cpus_per_point < 1 or args.gpus_per_point < 0 or args.retries < 0:
        raise KtError("--cpus-per-point must be >= 1, --gpus-per-point and --retries >= 0")
    job = Job(sweep=args.name, git_remote=_absolute(args.git_remote),
              dvc_remote=_absolute(args.dvc_remote), targets=tuple(args.target),
              cpus=args.cpus_per_point, gpus=args.gpus_per_point,
              workdir=str(Path(args.workdir).resolve()) if args.workdir else None)
    meta = {"grid": [[k, v] for k, v in grid], "seed_key": args.seed_key, "seeds": args.seeds,
            "common": [list(c) for c in sets], "task": sweeps.task_of(sets)}
    earlier = sweeps.read(args.name) if (sweeps.SWEEPS / f"{args.name}.json").is_file() else None

    def update(record: dict) -> list[Path]:  # the record on disk after every point
        return sweeps.write(sweeps.with_metrics(sweeps.keep_earlier(record, earlier)))

    try:
        record = run_sweep(pts, job, address=args.address, retries=args.retries,
                           pull_cache=not args.no_cache, meta=meta, rerun=args.rerun, on_update=update)
    except KeyboardInterrupt:
        print(f"error: interrupted; what finished is in {sweeps.SWEEPS / args.name}.json, and the same "
              "command goes on from there", file=sys.stderr)
        sys.exit(130)
    for path in update(record):
        print(path)
    print(sweeps.table(record))
    failed = [p for p in record["points"] if p["status"] != "done"]
    if failed:
        print(f"error: {len(failed)} of {len(record['points'])} points failed: "
              + ", ".join(f"{p['name']} (log: {p.get('log_file')})" for p in failed), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
