"""The points of a sweep run on a Ray cluster: each on a worker, as `dvc exp run --temp` in a clone
of its own, its inputs from a shared DVC remote, its experiment pushed with `dvc exp push` to a
shared git remote, from which the driver pulls it (`dvc exp pull`).

The driver (the machine where `python -m ktrl.sweep run` is started) pushes the current commit to
the git remote as refs/sweeps/<sweep> and the outputs it has in its cache to the DVC remote; a
worker clones that ref, pulls what the remote holds of its outputs (a point then reruns only the
stages that its `-S` values change) and runs its point. A point whose commands fail is run again
up to `retries` times (and Ray reruns one whose worker was lost as often); then it is reported
failed with the log of its last try. Ray is an optional
extra: `pip install -e '.[cluster]'`. docs/sweeps.md: several machines, and what a worker needs.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ktrl.errors import KtError
from ktrl.report_collect import collect_experiments
from ktrl.sweeps import Point

REMOTE = "ktrl_sweep"  # the name the shared DVC remote is given in each clone's .dvc/config.local
LOG_TAIL = 20_000  # characters of a failed point's log that come back to the driver


@dataclass(frozen=True)
class Job:
    """What every point of a sweep shares."""

    sweep: str
    git_remote: str
    dvc_remote: str
    targets: tuple[str, ...] = ()
    cpus: int = 1
    gpus: float = 0.0
    workdir: str | None = None
    base: str = ""  # the commit every point runs on, set by the driver when it publishes it

    @property
    def base_ref(self) -> str:
        return f"refs/sweeps/{self.sweep}"

    def exp_ref(self, name: str) -> str:
        """The git ref DVC keeps the experiment `name` of this base under."""
        return f"refs/exps/{self.base[:2]}/{self.base[2:]}/{name}"


class PointFailed(Exception):
    """A point's command failed on its worker; the log of what it ran is kept."""

    def __init__(self, name: str, log: str):
        super().__init__(name, log)
        self.name, self.log = name, log

    def __str__(self) -> str:
        """The stage's own one-line error where the log has one, else the log's last line."""
        lines = [line for line in self.log.splitlines() if line.strip()]
        ours = [line for line in lines if line.startswith("error: ")]
        return f"{self.name}: {(ours or lines or [''])[-1]}"


def _env(cpus: int) -> dict[str, str]:
    """The worker's environment for DVC and the stages: the clone's own src/ first on the path
    (a stage runs the code of the commit it belongs to), torch on `cpus` threads."""
    env = {**os.environ, "DVC_NO_ANALYTICS": "1", "PYTHONUNBUFFERED": "1",
           "OMP_NUM_THREADS": str(cpus), "MKL_NUM_THREADS": str(cpus)}
    env["PYTHONPATH"] = os.pathsep.join(["src", *filter(None, [os.environ.get("PYTHONPATH")])])
    return env


def _run(cmd: list[str], cwd: Path, log: list[str], env: dict[str, str]) -> None:
    log.append(f"$ {' '.join(cmd)}\n")
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    log.append(proc.stdout + proc.stderr)
    if proc.returncode != 0:
        log.append(f"exit status {proc.returncode}\n")
        raise RuntimeError(f"{cmd[0]} {cmd[1]} exited with {proc.returncode}")


def run_point(point: Point, job: Job) -> dict[str, Any]:
    """A worker's whole job for one point, in a fresh clone that is removed afterwards; its worker,
    its seconds and its log, or PointFailed with the log."""
    start, log = time.perf_counter(), []
    work = Path(tempfile.mkdtemp(prefix=f"ktrl-{point.name}-", dir=job.workdir))
    env = _env(job.cpus)
    repo = work / "repo"
    try:
        _run(["git", "init", "-q", "repo"], work, log, env)
        for cmd in (["git", "remote", "add", "origin", job.git_remote],
                    ["git", "fetch", "-q", "origin", job.base_ref],
                    ["git", "checkout", "-q", "FETCH_HEAD"]):
            _run(cmd, repo, log, env)
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True).stdout
        if head.strip() != job.base:  # the sweep's ref was pushed again, from another commit
            raise RuntimeError(f"{job.base_ref} is at {head.strip()[:12]}, not the sweep's {job.base[:12]}")
        for cmd in (["git", "config", "user.name", "ktrl sweep"],
                    ["git", "config", "user.email", "ktrl-sweep@localhost"],
                    ["dvc", "remote", "add", "--local", "-f", "-d", REMOTE, job.dvc_remote],
                    ["dvc", "pull", "-q", "--allow-missing"],
                    ["dvc", "exp", "run", "--temp", "-n", point.name, *point.flags(), *job.targets]):
            _run(cmd, repo, log, env)
        try:
            _run(["dvc", "exp", "push", "-f", "origin", point.name], repo, log, env)
        except RuntimeError:
            # The ref may be on the remote without its outputs: take it away, or a later run of
            # the sweep would count the point as finished.
            subprocess.run(["git", "push", "-q", "origin", "--delete", job.exp_ref(point.name)], cwd=repo,
                           capture_output=True)
            raise
    except (RuntimeError, OSError) as e:
        log.append(f"{e}\n")
        raise PointFailed(point.name, "".join(log)[-LOG_TAIL:]) from None
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"worker": socket.gethostname(), "node": _ray().get_runtime_context().get_node_id()[:12],
            "seconds": round(time.perf_counter() - start, 1), "log": "".join(log)[-LOG_TAIL:]}


def _git(args: list[str], cwd: Path = Path(".")) -> str:
    proc = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise KtError(f"git {' '.join(args)}: {(proc.stderr.strip().splitlines() or [''])[-1]}")
    return proc.stdout.strip()


def _dvc(args: list[str], cwd: Path = Path(".")) -> subprocess.CompletedProcess:
    return subprocess.run(["dvc", *args], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "DVC_NO_ANALYTICS": "1"})


def publish_base(job: Job, root: Path = Path(".")) -> str:
    """Push HEAD to the git remote as the sweep's base and the outputs the local cache holds to the
    DVC remote; HEAD's commit. A tracked file with changes not committed is refused: the workers
    would not see them."""
    status = _git(["status", "--porcelain", "--untracked-files=no"], root)
    dirty = [line.strip() for line in status.splitlines() if line.strip()]
    if dirty:
        raise KtError(f"uncommitted changes ({dirty[0]} ...): commit them, the workers run the commit")
    sha = _git(["rev-parse", "HEAD"], root)
    _git(["push", "-q", "-f", job.git_remote, f"HEAD:{job.base_ref}"], root)
    proc = _dvc(["remote", "add", "--local", "-f", REMOTE, job.dvc_remote], root)
    if proc.returncode != 0:
        raise KtError(f"dvc remote add {job.dvc_remote}: {proc.stderr.strip()}")
    # Outputs that were never made here are simply not pushed (dvc reports them missing).
    _dvc(["push", "-q", "-r", REMOTE], root)
    return sha


def finished_on_remote(job: Job, root: Path = Path(".")) -> set[str]:
    """The experiments based on the sweep's commit that the git remote already holds."""
    prefix = job.exp_ref("")
    refs = _git(["ls-remote", job.git_remote, f"{prefix}*"], root)
    return {line.split("\t", 1)[1].removeprefix(prefix) for line in refs.splitlines() if "\t" in line}


def _ray():
    try:
        import ray
    except ImportError:
        raise KtError("ray is not installed: pip install -e '.[cluster]'") from None
    return ray


def _check_fits(ray, job: Job) -> None:
    """Refuse a point larger than every node: Ray would wait for it forever."""
    nodes = [n.get("Resources", {}) for n in ray.nodes() if n.get("Alive")]
    if not any(r.get("CPU", 0) >= job.cpus and r.get("GPU", 0) >= job.gpus for r in nodes):
        biggest = max(nodes, key=lambda r: r.get("CPU", 0), default={})
        asked = f"--cpus-per-point {job.cpus}" + (f" --gpus-per-point {job.gpus:g}" if job.gpus else "")
        raise KtError(f"{asked}: no node of the cluster has that much (the largest: "
                      f"{biggest.get('CPU', 0):.0f} CPUs, {biggest.get('GPU', 0):.0f} GPUs)")


def _pull(job: Job, name: str, pull_cache: bool, entry: dict[str, Any], out: dict[str, Any], root: Path,
          reused: bool = False) -> None:
    """`dvc exp pull` of one finished point into `root`; its record entry updated."""
    cache = ["-r", REMOTE] if pull_cache else ["--no-cache"]
    pull = _dvc(["exp", "pull", "-f", *cache, job.git_remote, name], root)
    if pull.returncode != 0:
        entry.update(status="failed", log=out["log"] + pull.stdout + pull.stderr,
                     error=f"dvc exp pull: {(pull.stderr.strip().splitlines() or [''])[-1]}")
        print(f"  {name}: finished, but {entry['error']}", flush=True)
        return
    entry.update(status="done", error=None, reused=reused,
                 **{k: out[k] for k in ("worker", "node", "seconds", "log") if k in out and out[k]})
    print(f"  {name}: " + ("already on the git remote, pulled" if reused else
                           f"done on {out['worker']} in {out['seconds']:.0f} s"), flush=True)


def new_record(job: Job, points: list[Point], retries: int, meta: dict[str, Any]) -> dict[str, Any]:
    """A sweep's record before any point ran: how it was made, and every point pending."""
    return {
        "name": job.sweep, "base": job.base, "targets": list(job.targets), "git_remote": job.git_remote,
        "dvc_remote": job.dvc_remote, "retries": retries, **meta,
        "points": [{"name": p.name, "sets": [list(s) for s in p.sets], "status": "pending", "attempts": 0}
                   for p in points]}


def run_sweep(points: list[Point], job: Job, address: str | None = None, retries: int = 1,
              pull_cache: bool = True, meta: dict[str, Any] | None = None, rerun: bool = False,
              on_update: Callable[[dict[str, Any]], None] = lambda record: None,
              root: Path = Path(".")) -> dict[str, Any]:
    """Every point on the cluster at `address` (None: a new local one on this machine's CPUs); each
    finished point pulled into `root` and snapshotted into metrics/experiments/; the sweep's record
    (`meta` added to it: how the points were made). A point that the git remote already holds for
    this commit is pulled, not run again, unless `rerun`: a sweep that was stopped goes on where it
    stopped. `on_update(record)` is called whenever a point has finished or failed (each finished
    point snapshotted first), so that what an interrupted driver had is on disk."""
    ray = _ray()
    sha = publish_base(job, root)
    job = dataclasses.replace(job, base=sha)
    kept = set() if rerun else finished_on_remote(job, root) & {p.name for p in points}
    record = new_record(job, points, retries, meta or {})
    by_name = {p["name"]: p for p in record["points"]}
    # "local": a new cluster of this machine's CPUs even where RAY_ADDRESS is set or `ray start` ran
    ray.init(address=address or "local", log_to_driver=False, include_dashboard=False,
             **({} if address else {"num_cpus": os.cpu_count()}))
    try:
        _check_fits(ray, job)
        # Ray reruns a point whose worker was lost; a point whose commands failed is resubmitted
        # here, so that each attempt and its log are counted.
        task = ray.remote(run_point).options(num_cpus=job.cpus, num_gpus=job.gpus, max_retries=retries)
        pending = {task.remote(p, job): p for p in points if p.name not in kept}
        print(f"sweep {job.sweep}: {len(pending)} points to run on "
              f"{ray.cluster_resources().get('CPU', 0):.0f} CPUs, {job.cpus} per point"
              + (f"; {len(kept)} already on the git remote" if kept else ""), flush=True)
        for name in sorted(kept):
            _pull(job, name, pull_cache, by_name[name], {"log": ""}, root, reused=True)
            _settled(record, by_name[name], on_update, root)
        on_update(record)  # every point pending or kept: the record exists from the start
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            point = pending.pop(ready[0])
            entry = by_name[point.name]
            entry["attempts"] += 1
            try:
                out = ray.get(ready[0])
            except Exception as e:  # the point's own failure, or its worker's after Ray's retries
                cause = getattr(e, "cause", None) or e
                entry.update(status="failed", log=cause.log if isinstance(cause, PointFailed) else str(e),
                             error=str(cause).splitlines()[0] if str(cause) else type(cause).__name__)
                if isinstance(cause, PointFailed) and entry["attempts"] <= retries:
                    print(f"  {point.name}: attempt {entry['attempts']} failed ({entry['error']}), again",
                          flush=True)
                    pending[task.remote(point, job)] = point
                else:
                    print(f"  {point.name}: failed after {entry['attempts']} attempts: {entry['error']}",
                          flush=True)
                    _settled(record, entry, on_update, root)
                continue
            _pull(job, point.name, pull_cache, entry, out, root)
            _settled(record, entry, on_update, root)
    finally:
        ray.shutdown()
    return record


def _settled(record: dict[str, Any], entry: dict[str, Any], on_update, root: Path) -> None:
    """A point has its outcome: snapshot it into metrics/experiments/ if it finished, then report."""
    if entry["status"] == "done":
        collect_experiments(root, rev=record["base"], out=root, names={entry["name"]})
    on_update(record)
