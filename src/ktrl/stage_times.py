"""The wall time of every stage of one `dvc repro`, with the machine's environment-only ceiling.

    python -m ktrl.stage_times metrics/repro_times -- dvc repro     # what `make repro` runs

Runs the command (unbuffered, stderr and its progress bars straight to the terminal), copies its
stdout line by line as it comes, and notes when DVC starts a stage ("Running stage 'NAME':"),
skips one ("Stage 'NAME' didn't change, skipping") or restores one from the run cache. A stage's
time runs from its start to the next stage's start or skip, or to the command's end. Then it
measures the benchmark's environment-only ceiling (the params' number of environments, random
actions, a few seconds) and writes OUT.json and OUT.md: each stage with its seconds or
`skipped`, the total, the machine and the ceiling (measured after a run that succeeded).
Nothing is written when no stage ran. It exits with the command's exit status; Ctrl-C stops
the command and still writes what ran.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TextIO

import torch

from ktrl.benchmark import cpu_bf16, env_steps_per_second, machine
from ktrl.io import atomic_path, write_json
from ktrl.params import load_params
from ktrl.tables import markdown

RUNNING = re.compile(r"^Running stage '([^']+)'")
SKIPPED = re.compile(r"^Stage '([^']+)' didn't change, skipping")
CACHED = re.compile(r"^Stage '([^']+)' is cached - skipping run")  # outputs restored from the run cache


def stage_times(lines: Iterable[str], out: TextIO | None = None,
                clock: Callable[[], float] = time.monotonic) -> list[dict[str, Any]]:
    """Each stage that DVC ran, skipped or restored from the run cache, in order, with `seconds`
    (None for a skipped stage); every line is copied to `out` as it is read."""
    stages: list[dict[str, Any]] = []
    started: float | None = None

    def close(now: float) -> None:
        if started is not None:
            stages[-1]["seconds"] = round(now - started, 1)

    for line in lines:
        if out is not None:
            out.write(line)
            out.flush()
        now = clock()
        if m := RUNNING.match(line):
            close(now)
            stages.append({"stage": m.group(1), "seconds": None})
            started = now
        elif m := SKIPPED.match(line):
            close(now)
            started = None
            stages.append({"stage": m.group(1), "seconds": None, "skipped": True})
        elif m := CACHED.match(line):  # the checkout of its outputs is its time
            close(now)
            stages.append({"stage": m.group(1), "seconds": None, "cached": True})
            started = now
    close(clock())
    return stages


def about_machine() -> str:
    return f"{machine()}, CUDA {'yes' if torch.cuda.is_available() else 'no'}, CPU bf16 {cpu_bf16()}"


def ceiling(params_path: str, seconds: float) -> tuple[int, float]:
    """The params' number of learning environments and their agent steps/s on random actions."""
    params = load_params(params_path)
    n = params.source.pqn.num_envs
    return n, env_steps_per_second(params, n, seconds)


def write(stages: list[dict[str, Any]], out: Path, about: str,
          env_ceiling: tuple[int, float] | None, status: int = 0) -> list[Path]:
    """OUT.json and OUT.md; `env_ceiling` is (environments, agent steps/s) or None, `status` the
    timed command's exit status."""
    ran = [s for s in stages if not s.get("skipped")]
    total = round(sum(s["seconds"] or 0.0 for s in ran), 1)
    record = {"stages": stages, "total_seconds": total, "exit_status": status, "machine": about,
              "env_ceiling_envs": None if env_ceiling is None else env_ceiling[0],
              "env_ceiling_steps_per_second": None if env_ceiling is None else round(env_ceiling[1])}
    rows = [[s["stage"] + (" (from the run cache)" if s.get("cached") else ""),
             "skipped" if s.get("skipped") else f"{s['seconds']:.1f}",
             "–" if s.get("skipped") else f"{s['seconds'] / 60:.1f}"] for s in stages]
    rows.append(["**total**", f"**{total:.1f}**", f"**{total / 60:.1f}**"])
    ceiling_line = ("" if env_ceiling is None else f"; benchmark {env_ceiling[0]}-env ceiling "
                    f"(random actions) {env_ceiling[1]:,.0f} agent steps/s")
    failed = "" if status == 0 else f" It stopped with exit status {status} during its last stage."
    text = "\n".join([f"One `dvc repro` on {about}{ceiling_line}.{failed}", "",
                      *markdown(["stage", "seconds", "minutes"], rows)]) + "\n"
    json_path, md_path = out.with_suffix(".json"), out.with_suffix(".md")
    write_json(json_path, record)
    with atomic_path(md_path) as tmp:
        tmp.write_text(text)
    return [json_path, md_path]


def exit_status(returncode: int) -> int:
    """A shell's exit status for a child's return code (killed by signal N: 128 + N)."""
    return 128 - returncode if returncode < 0 else returncode


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="where to write OUT.json and OUT.md (no suffix)")
    parser.add_argument("command", nargs="+", help="the command to time, after --: dvc repro ...")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--ceiling-seconds", type=float, default=8.0,
                        help="seconds of the environment-only measurement (0: none)")
    args = parser.parse_args(argv)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    try:
        proc = subprocess.Popen(args.command, stdout=subprocess.PIPE, text=True, errors="replace",
                                bufsize=1, env=env)
    except OSError as e:
        raise SystemExit(f"error: {args.command[0]}: cannot run it: {e.strerror}") from None
    # Ctrl-C reaches the command too (DVC finishes or stops its stage and exits); the timer reads
    # on to the end, so that the record of what ran is written and the command's status kept.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert proc.stdout is not None
        stages = stage_times(proc.stdout, sys.stdout)
        status = exit_status(proc.wait())
    finally:
        signal.signal(signal.SIGINT, previous)
    ran = [s for s in stages if not s.get("skipped")]
    if not ran:  # nothing ran (everything up to date, or a failure before the first stage)
        sys.exit(status)
    measured = None
    if status == 0 and args.ceiling_seconds > 0:
        try:
            measured = ceiling(args.params, args.ceiling_seconds)
        except Exception as e:  # the times are what matters; a failed measurement is only reported
            print(f"stage times: no ceiling measured: {e}", file=sys.stderr)
    for path in write(stages, args.out, about_machine(), measured, status):
        print(f"stage times: {path}", file=sys.stderr)
    sys.exit(status)


if __name__ == "__main__":
    main()
