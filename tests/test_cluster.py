"""A sweep on a real Ray cluster of two worker nodes on this machine, a bare git repository as the
shared git remote and a local directory as the DVC remote: two CartPole points (tiny sizes), each
run on its own node and pulled back by the driver; then a point that fails is retried, reported
failed with its log, and the command exits non-zero."""

from __future__ import annotations

import json
import secrets
import shutil
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from conftest import read_json, run

from ktrl.presets import PRESETS, apply

TINY_CARTPOLE = {
    "device": "cpu",
    "source.total_steps": 2048, "source.eval_games": 20, "source.eval_envs": 10, "source.curve_every": 1024,
    "source.pqn.num_envs": 8, "source.pqn.rollout_steps": 16, "source.pqn.minibatches": 2,
    "memory.transitions": 400, "memory.num_envs": 4,
    "env_model.epochs": 1,
    "correspondence.steps": 20, "correspondence.eval_every": 10, "correspondence.eval_games": 2,
    "correspondence.eval_envs": 2, "correspondence.log_every": 10,
    "evaluate.games": 4, "evaluate.num_envs": 4,
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_cluster(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """A head node and a second node, one CPU each, sharing a fresh authentication token (Ray's
    token authentication is on by default: every node and driver needs the cluster's token); the
    address to connect to."""
    ray = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray") or "ray"
    token = tmp_path / "ray_auth_token"
    token.write_text(secrets.token_hex(32))
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(token))  # the nodes, the driver and its workers
    monkeypatch.delenv("RAY_AUTH_TOKEN", raising=False)
    port = _free_port()
    address = f"127.0.0.1:{port}"
    common = ["--num-cpus", "1", "--disable-usage-stats"]
    try:
        run([ray, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
             "--include-dashboard", "false", *common], tmp_path, timeout=120)
        run([ray, "start", "--address", address, "--node-ip-address", "127.0.0.1", *common], tmp_path,
            timeout=120)
        yield address
    finally:
        subprocess.run([ray, "stop", "--force"], capture_output=True, timeout=120)


def _sweep(repo: Path, remotes: tuple[Path, Path], address: str, *args: str) -> subprocess.CompletedProcess:
    git_remote, dvc_remote = remotes
    return run([sys.executable, "-m", "ktrl.sweep", "run", *args, "--target", "evaluate",
                "--git-remote", str(git_remote), "--dvc-remote", str(dvc_remote), "--address", address],
               repo, check=False, timeout=900)


def test_a_sweep_runs_on_two_workers_and_reports_a_failed_point(repo: Path, tmp_path: Path, ray_cluster: str):
    base = yaml.safe_load((repo / "params.yaml").read_text())
    (repo / "params.yaml").write_text(yaml.safe_dump(apply(base, {**PRESETS["cartpole"], **TINY_CARTPOLE}),
                                                     sort_keys=False))
    run(["git", "commit", "-qam", "tiny cartpole"], repo)
    remotes = (tmp_path / "shared.git", tmp_path / "dvc-remote")
    run(["git", "init", "-q", "--bare", str(remotes[0])], tmp_path)

    out = _sweep(repo, remotes, ray_cluster, "cp", "--seeds", "0", "1")
    assert out.returncode == 0, out.stdout + out.stderr
    record = read_json(repo / "metrics/sweeps/cp.json")
    points = {p["name"]: p for p in record["points"]}
    assert sorted(points) == ["cp-seed0", "cp-seed1"]
    assert all(p["status"] == "done" and p["attempts"] == 1 for p in points.values())
    # One CPU per node and one per point: the two points ran at once, one on each node.
    assert len({p["node"] for p in points.values()}) == 2
    # The driver pulled both experiments: DVC lists them with their metrics.
    shown = json.loads(run(["dvc", "exp", "show", "--json"], repo).stdout)
    exps = {rev["name"]: rev["data"]["metrics"] for row in shown for exp in row.get("experiments") or []
            for rev in exp["revs"] if rev.get("name")}
    assert set(exps) == {"cp-seed0", "cp-seed1"}
    for name in exps:
        ev = exps[name]["metrics/evaluate.json"]["data"]
        assert ev["games"] == 4 and ev["transfer_mean_reward"] > 0
        snapshot = read_json(repo / f"metrics/experiments/{name}.json")["evaluate"]
        assert {k: v for k, v in snapshot.items() if v is not None} == ev  # dvc exp show drops nulls
    assert record["summary"]["transfer (30 games)"]["n"] == 2
    assert "| transfer (30 games) | 2 |" in (repo / "metrics/sweeps/cp.md").read_text()
    assert (repo / "metrics/sweeps/cp.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "cp-seed0" in out.stdout and "95% interval" in out.stdout

    # The same sweep again: both points are on the git remote already, pulled and not run.
    again = _sweep(repo, remotes, ray_cluster, "cp", "--seeds", "0", "1")
    assert again.returncode == 0 and "0 points to run" in again.stdout, again.stdout + again.stderr
    kept = {p["name"]: p for p in read_json(repo / "metrics/sweeps/cp.json")["points"]}
    assert all(p["reused"] and p["node"] == points[n]["node"] for n, p in kept.items())

    # A point bigger than every node would wait forever: refused before anything is submitted.
    big = _sweep(repo, remotes, ray_cluster, "big", "--seeds", "0", "--cpus-per-point", "2")
    assert big.returncode == 2 and "--cpus-per-point 2: no node of the cluster has that much" in big.stderr

    # A value the stages refuse: retried once, then reported with its log.
    bad = _sweep(repo, remotes, ray_cluster, "bad", "--grid", "correspondence.steps=-1", "--retries", "1")
    assert bad.returncode == 1, bad.stdout + bad.stderr
    (point,) = read_json(repo / "metrics/sweeps/bad.json")["points"]
    assert point["name"] == "bad-steps-1" and point["status"] == "failed" and point["attempts"] == 2
    log = Path(repo / point["log_file"]).read_text()
    assert "dvc exp run --temp -n bad-steps-1 -S correspondence.steps=-1" in log
    assert "correspondence.steps" in point["error"]
    assert "bad-steps-1" in bad.stderr and point["log_file"] in bad.stderr
