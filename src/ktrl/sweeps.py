"""A sweep's points and record: the named experiments that a grid of `-S` values and seeds makes,
and what a finished sweep wrote, metrics/sweeps/NAME.json (every point: its `-S` values, status,
attempts, worker, seconds, metrics), NAME.md (every point, then each metric's mean, 95% interval,
min and max), NAME.png, NAME_grid.png and each point's log in NAME/<point>.log. ktrl.cluster runs the points;
ktrl.sweep is the command."""

from __future__ import annotations

import itertools
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ktrl.config import lookup
from ktrl.errors import KtError
from ktrl.io import atomic_path, write_json
from ktrl.tables import cell, markdown

SWEEPS = Path("metrics/sweeps")
EXPERIMENTS = Path("metrics/experiments")
# (section of an experiment's snapshot, key, column): the figures a sweep is summarised by. The
# source agent's appear where a point learnt its own Q_S (a seed of the whole pipeline, a sweep of
# train_source); a table shows the columns that some point of it reports.
SUMMARY = (("evaluate", "transfer_mean_reward", "transfer (30 games)"),
           ("correspondence", "steps", "updates"),
           ("correspondence", "best_eval_reward", "best eval"),
           ("correspondence", "final_eval_reward", "final eval"),
           ("correspondence", "wall_seconds", "correspondence wall s"),
           ("source", "eval_mean_reward", "source eval (20 games)"),
           ("source", "env_steps", "source steps"),
           ("source", "train_seconds", "source train s"))
# Student's t, two-sided 95%, by degrees of freedom: 1..30, then 40, 60 and 120 (a df between two
# of these takes the smaller df's value, the wider interval); beyond 120 the normal 1.96.
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
         2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
         2.052, 2.048, 2.045, 2.042)
_T975_LARGE = ((40, 2.021), (60, 2.000), (120, 1.980))
TASK_KEYS = ("env.game", "target.transform", "correspondence.generator")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


@dataclass(frozen=True)
class Point:
    """One experiment of a sweep: its name and the `-S key=value` pairs that make it."""

    name: str
    sets: tuple[tuple[str, str], ...]

    def flags(self) -> list[str]:
        return [arg for key, value in self.sets for arg in ("-S", f"{key}={value}")]


def _ref_safe(text: str) -> str:
    """`text` as a part of a git ref name: anything but letters, digits and `_.+-` becomes `_`."""
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", text)


def parse_assignment(text: str, option: str) -> tuple[str, list[str]]:
    """`KEY=V1,V2,...` into the key and its values."""
    key, sep, values = text.partition("=")
    if not sep or not key or not values:
        raise KtError(f"{option} {text!r}: expected KEY=VALUE[,VALUE...]")
    return key, values.split(",")


def parse_setting(text: str) -> tuple[str, str]:
    """`KEY=VALUE` of --set, the value whole (it may hold commas: `target.shift=[6,-4]`)."""
    key, sep, value = text.partition("=")
    if not sep or not key or not value:
        raise KtError(f"--set {text!r}: expected KEY=VALUE")
    return key, value


def points(sweep: str, grid: list[tuple[str, list[str]]], seeds: list[int],
           common: list[tuple[str, str]] = (), seed_key: str = "seed") -> list[Point]:
    """Every combination of the grid's values and the seeds (values of `seed_key`), named
    `<sweep>-<key><value>-...` by each key's last dotted part; `common` goes into every point."""
    if not _NAME.match(sweep):
        raise KtError(f"sweep name {sweep!r}: use letters, digits and _.+- only")
    if not grid and not seeds:
        raise KtError("a sweep needs --grid KEY=V1,V2 or --seeds N ...")
    axes = [[(key, v) for v in values] for key, values in grid]
    if seeds:
        axes.append([(seed_key, str(s)) for s in seeds])
    out = []
    for combo in itertools.product(*axes):
        name = "-".join([sweep, *(_ref_safe(k.rsplit(".", 1)[-1] + v) for k, v in combo)])
        out.append(Point(name, tuple(common) + tuple(combo)))
    if len({p.name for p in out}) != len(out):
        raise KtError("two points of the sweep would have one name: give each --grid key distinct values")
    return out


def check_keys(pts: list[Point], params: Path = Path("params.yaml")) -> None:
    """Refuse a `-S` key that params.yaml does not have before anything runs; values are checked
    by the stages, as in any `dvc exp run`."""
    data = yaml.safe_load(params.read_text())
    for key, _ in pts[0].sets:
        try:
            lookup(data, key)
        except KeyError:
            raise KtError(f"{key}: not a key of {params}") from None


def t975(df: int) -> float:
    """Student's t quantile for a two-sided 95% interval at `df` degrees of freedom."""
    if df <= len(_T975):
        return _T975[df - 1]
    if df > _T975_LARGE[-1][0]:
        return 1.96
    return min(t for d, t in ((len(_T975), _T975[-1]), *_T975_LARGE) if d <= df)


def interval(values: list[float]) -> dict[str, float | int]:
    """Mean, the 95% interval of the mean (Student's t), min and max of `values`."""
    n = len(values)
    mean = sum(values) / n
    half = 0.0
    if n > 1:
        std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
        half = t975(n - 1) * std / math.sqrt(n)
    return {"n": n, "mean": mean, "ci95_low": mean - half, "ci95_high": mean + half,
            "min": min(values), "max": max(values)}


def summarize(record: dict[str, Any]) -> dict[str, dict[str, float | int]]:
    """Each SUMMARY metric over the sweep's finished points (those that report it)."""
    out = {}
    for section, key, column in SUMMARY:
        values = [p["metrics"][section][key] for p in record["points"]
                  if p["status"] == "done" and isinstance((p.get("metrics") or {}).get(section), dict)
                  and isinstance(p["metrics"][section].get(key), int | float)]
        if values:
            out[column] = interval([float(v) for v in values])
    return out


def _reported(record: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The SUMMARY metrics that some point of the sweep reports (all of them for a sweep that has
    no metrics yet, so that a new sweep's table shows what it will fill in)."""
    def has(section: str, key: str) -> bool:
        return any(((p.get("metrics") or {}).get(section) or {}).get(key) is not None
                   for p in record["points"])

    shown = [m for m in SUMMARY if has(m[0], m[1])]
    return shown or [m for m in SUMMARY if m[0] != "source"]


def table(record: dict[str, Any]) -> str:
    """Every point of the sweep, then one line per summarised metric."""
    reported = _reported(record)
    columns = [c for _, _, c in reported]
    done = sum(p["status"] == "done" for p in record["points"])
    cells = []
    for p in record["points"]:
        m = p.get("metrics") or {}
        values = [cell((m.get(section) or {}).get(key), 2) for section, key, _ in reported]
        sets = ", ".join(f"{k}={v}" for k, v in p["sets"][len(record.get("common", [])):])
        cells.append([p["name"], sets, p["status"], str(p["attempts"]), p.get("worker") or "–",
                      cell(p.get("seconds"), 0), *values])
    lines = [f"Sweep `{record['name']}`: `{' '.join(record['targets']) or 'dvc.yaml'}` on "
             f"{record['base'][:7]}, {done} of {len(record['points'])} points done.", "",
             *markdown(["point", "-S", "status", "attempts", "worker", "s", *columns], cells)]
    summary = record.get("summary") or {}
    if summary:
        lines += ["", *markdown(["metric", "n", "mean", "95% interval", "min", "max"], (
            [column, str(s["n"]), f"{s['mean']:.2f}", f"[{s['ci95_low']:.2f}, {s['ci95_high']:.2f}]",
             f"{s['min']:.2f}", f"{s['max']:.2f}"] for column, s in summary.items()))]
    return "\n".join(lines)


def figure(record: dict[str, Any], path: Path) -> Path | None:
    """Each finished point's 30-game transfer (its own 95% interval as a bar) and the sweep's mean
    with its 95% interval; None if no point reports a transfer."""
    done = [p for p in record["points"] if p["status"] == "done"
            and ((p.get("metrics") or {}).get("evaluate") or {}).get("transfer_mean_reward") is not None]
    if not done:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(4.0, 0.7 * len(done) + 2.5), 3.6))
    xs = list(range(len(done)))
    ys = [p["metrics"]["evaluate"]["transfer_mean_reward"] for p in done]
    errs = [p["metrics"]["evaluate"].get("transfer_ci95") or 0.0 for p in done]
    ax.errorbar(xs, ys, yerr=errs, fmt="o", color="tab:green", capsize=3,
                label="each point (30 games, 95% CI)")
    s = (record.get("summary") or {}).get("transfer (30 games)")
    if s:
        ax.axhline(s["mean"], color="black", lw=1, label=f"mean {s['mean']:.2f}")
        ax.axhspan(s["ci95_low"], s["ci95_high"], color="black", alpha=0.12, label="95% interval of the mean")
    ax.set_xticks(xs, [p["name"].removeprefix(record["name"] + "-") for p in done], rotation=30, ha="right")
    ax.set_ylabel("transfer reward, Q_S(G_T(s))")
    ax.set_title(f"sweep {record['name']}")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    return path


def task_of(sets: list[tuple[str, str]], params: Path = Path("params.yaml")) -> dict[str, str]:
    """The task a sweep runs on: TASK_KEYS of params.yaml, as `sets` (the common -S values) leave them."""
    data = yaml.safe_load(params.read_text())
    task = {}
    for key in TASK_KEYS:
        try:
            task[key] = str(lookup(data, key))
        except KeyError:
            task[key] = "None"
    task.update({k: v for k, v in sets if k in TASK_KEYS})
    return task


def paper_note(task: dict[str, str], values: dict[str, str]) -> str | None:
    """What the paper reports for this cell of the lambda grid of Experiment 2 (the rotation
    generator on Pong rotated 90 degrees), where it reports anything."""
    if (task.get("env.game"), task.get("target.transform"), task.get("correspondence.generator")) != \
            ("pong", "rot90", "rotation"):
        return None
    try:
        cyc, q, m = (float(values[k]) for k in ("lambda_cyc", "lambda_q", "lambda_m"))
    except (KeyError, ValueError):
        return None
    if q == m == 0:
        return "paper: -21 (CycleGAN)" if cyc > 0 else "paper: -21 (GAN)"
    if cyc == q == 0 and m == 10:
        return "paper: about +20"
    return None


def grid_figure(record: dict[str, Any], path: Path) -> Path | None:
    """The mean 30-game transfer of each cell of a grid of two or three keys: the first key down,
    the second across, one panel per value of the third (other keys and seeds averaged); each
    cell with its value, its number of points and what the paper reports there. None for a sweep
    of fewer than two grid keys."""
    grid = record.get("grid") or []
    if len(grid) < 2:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (rk, rows), (ck, cols) = grid[0], grid[1]
    panels = grid[2] if len(grid) > 2 else [None, [None]]
    pk, pvals = panels
    task = record.get("task") or {}
    fig, axes = plt.subplots(1, len(pvals), figsize=(3.2 * len(pvals) + 1.0, 3.6), squeeze=False,
                             layout="constrained")
    image = None
    for ax, pv in zip(axes[0], pvals, strict=True):
        cells = [[[] for _ in cols] for _ in rows]
        failed = set()
        for p in record["points"]:
            sets = dict(p["sets"])
            if pk is not None and sets.get(pk) != pv:
                continue
            at = (rows.index(sets[rk]), cols.index(sets[ck]))
            transfer = ((p.get("metrics") or {}).get("evaluate") or {}).get("transfer_mean_reward")
            if p["status"] == "done" and transfer is not None:
                cells[at[0]][at[1]].append(transfer)
            elif p["status"] == "failed":
                failed.add(at)
        means = [[sum(c) / len(c) if c else float("nan") for c in row] for row in cells]
        image = ax.imshow(means, cmap="RdYlGn", vmin=-21, vmax=21)
        for i, row in enumerate(cells):
            for j, c in enumerate(row):
                values = {rk: rows[i], ck: cols[j], **({pk: pv} if pk else {})}
                note = paper_note(task, values)
                text = (f"{means[i][j]:.1f}" + (f" (n={len(c)})" if len(c) > 1 else "") if c
                        else "failed" if (i, j) in failed else "no run")
                ax.text(j, i, text + (f"\n{note}" if note else ""), ha="center", va="center", fontsize=6.5)
        ax.set_xticks(range(len(cols)), cols)
        ax.set_yticks(range(len(rows)), rows)
        ax.set_xlabel(ck)
        ax.set_ylabel(rk)
        ax.set_title(f"{pk} = {pv}" if pk else record["name"], fontsize=9)
    fig.colorbar(image, ax=list(axes[0]), label="transfer reward (30 games)", shrink=0.9)
    fig.suptitle(f"sweep {record['name']}: {task.get('target.transform', '')} "
                 f"{task.get('correspondence.generator', '')}", fontsize=9)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    return path


def with_metrics(record: dict[str, Any], experiments: Path = EXPERIMENTS) -> dict[str, Any]:
    """The record with each finished point's correspondence and evaluate metrics, and its source
    agent's where the point learnt its own Q_S, from the snapshot that `ktrl.report collect` wrote
    for it, and the summary over them."""
    for p in record["points"]:
        snap = experiments / f"{p['name']}.json"
        if p["status"] == "done" and snap.is_file():
            data = json.loads(snap.read_text())
            p["metrics"] = {"correspondence": data.get("correspondence"), "evaluate": data.get("evaluate"),
                            "source": data.get("source") if data.get("source_ran") else None}
    record["summary"] = summarize(record)
    return record


def write(record: dict[str, Any], root: Path = SWEEPS) -> list[Path]:
    """metrics/sweeps/NAME.json, NAME.md, NAME.png, NAME_grid.png for a grid of two keys or more,
    and the log of each point run by this driver; the paths written."""
    name = record["name"]
    paths = []
    for p in record["points"]:
        if p.get("log"):  # what the point's worker ran and printed, failed or not
            log = root / name / f"{p['name']}.log"
            with atomic_path(log) as tmp:
                tmp.write_text(p["log"])
            p["log_file"] = str(log)
            paths.append(log)
    write_json(root / f"{name}.json", {k: v for k, v in record.items()} | {
        "points": [{k: v for k, v in p.items() if k != "log"} for p in record["points"]]})
    with atomic_path(root / f"{name}.md") as tmp:
        tmp.write_text(table(record) + "\n")
    paths += [root / f"{name}.json", root / f"{name}.md"]
    pngs = [figure(record, root / f"{name}.png"), grid_figure(record, root / f"{name}_grid.png")]
    return paths + [png for png in pngs if png]


def keep_earlier(record: dict[str, Any], earlier: dict[str, Any] | None) -> dict[str, Any]:
    """A point pulled from the git remote rather than run keeps what the earlier record of the same
    sweep said of its run (attempts, worker, node, seconds)."""
    before = {p["name"]: p for p in (earlier or {}).get("points", []) if p.get("status") == "done"}
    for p in record["points"]:
        if p.get("reused") and p["name"] in before:
            p.update({k: before[p["name"]][k] for k in ("attempts", "worker", "node", "seconds")
                      if k in before[p["name"]]})
    return record


def read(name: str, root: Path = SWEEPS) -> dict[str, Any]:
    path = root / f"{name}.json"
    if not path.is_file():
        raise KtError(f"{path}: no such sweep (run `python -m ktrl.sweep run {name} ...` first)")
    return json.loads(path.read_text())
