"""The files a traced stage executed against the deps dvc.yaml lists for it."""

from __future__ import annotations

import json
import os
import shlex
from pathlib import Path

import yaml

import ktrl

TRACER = Path(__file__).resolve().parent / "tracing"

# Modules that cannot change a number a stage writes: argument and params parsing, the checks of
# a config's bounds, atomic writes, errors, disk-space checks, the progress display. A change to
# one of them reruns nothing.
PLUMBING = {
    "src/ktrl/cli.py",
    "src/ktrl/config.py",
    "src/ktrl/params.py",
    "src/ktrl/io.py",
    "src/ktrl/errors.py",
    "src/ktrl/resources.py",
}


def traced_env(trace_dir: Path) -> dict[str, str]:
    """The environment that makes every Python process of a run record what it executes of the
    ktrl it imports (the editable install's src/, wherever the run's copy of the repository is)."""
    trace_dir.mkdir(parents=True, exist_ok=True)
    path = os.pathsep.join(p for p in (str(TRACER), os.environ.get("PYTHONPATH", "")) if p)
    return {"KTRL_TRACE": str(trace_dir), "KTRL_TRACE_SRC": str(Path(ktrl.__file__).resolve().parents[1]),
            "PYTHONPATH": path}


def missing_deps(repo: Path, trace_dir: Path) -> dict[str, list[str]]:
    """For each stage of repo's dvc.yaml that ran under the trace: the executed files under
    src/ktrl that are neither in its deps nor plumbing."""
    stages = yaml.safe_load((repo / "dvc.yaml").read_text())["stages"]
    by_argv = {tuple(shlex.split(s["cmd"])[1:]): name for name, s in stages.items()}
    missing: dict[str, list[str]] = {}
    seen = set()
    for record in trace_dir.glob("*.json"):
        data = json.loads(record.read_text())
        name = by_argv.get(tuple(data["argv"]))
        if name is None:
            continue
        seen.add(name)
        lacking = sorted(set(data["files"]) - set(stages[name].get("deps", [])) - PLUMBING)
        if lacking:
            missing[name] = lacking
    unseen = set(stages) - seen
    assert not unseen, f"stages that ran no traced process: {sorted(unseen)}"
    return missing
