"""L_M against G_T's rotation angle: the landscape inside which the angle search must start
(frame tasks, a generator with a rotation layer).

    python -m ktrl.angle_landscape [--params P] [--batches 2] [--step 1.0]

For each of `--batches` batches of correspondence.search_batch transitions (drawn from the memories
as the learner draws its search batch), G_T's angle is set to every `--step` degrees of the circle
and scored on L_M (`model_loss`, unweighted, F_S in fp32 as the learner has it), as the search
scores it. It prints the scan's local minima, the global one, the lowest L_M more than 45 degrees
from it (the next basin's floor), and the window of angles around the global minimum where L_M is
below that floor, its edges refined to a tenth of `--step`: only a start inside that window
descends to the right angle, so the search's candidates (360 / correspondence.angle_candidates
apart) must lie closer together than the window is wide. It also prints the seconds one angle's
score took, the cost of each of the search's candidates for G_T.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.cli import run_stage, stage_parser
from ktrl.cyclegan import Batch, make_models, sample_batch
from ktrl.errors import KtError
from ktrl.formats.registry import load_env_model, state_format
from ktrl.gan_losses import model_loss
from ktrl.memory import read_memory
from ktrl.params import load_params
from ktrl.runtime import seed_everything


def angle_loss(g_t: nn.Module, layer: Any, env_model: nn.Module, batch: Batch, degrees: float) -> float:
    """L_M of the batch with G_T's rotation layer (`StateFormat.angle_layer`) at `degrees`."""
    with torch.no_grad():
        layer.angle.copy_(torch.tensor(math.radians(degrees)))
        return float(model_loss(env_model, g_t(batch.real_t), batch.action_t, g_t(batch.next_t)))


def local_minima(angles: np.ndarray, losses: np.ndarray) -> list[tuple[float, float]]:
    """(angle, loss) of every point of a circular scan lower than both neighbours, lowest first."""
    lower = (losses < np.roll(losses, 1)) & (losses < np.roll(losses, -1))
    return sorted(((float(a), float(v)) for a, v in zip(angles[lower], losses[lower], strict=True)),
                  key=lambda p: p[1])


def circular_distance(a: np.ndarray | float, b: float) -> np.ndarray:
    """|a - b| in degrees on the circle, in [0, 180]."""
    return np.abs((np.asarray(a) - b + 180.0) % 360.0 - 180.0)


def window(loss_at: Callable[[float], float], best: float, floor: float, step: float) -> tuple[float, float]:
    """The contiguous angles around `best` where `loss_at` stays below `floor`, each edge found by
    walking out in `step` and then in tenths of it."""
    edges = []
    for sign in (-1.0, 1.0):
        angle = best
        for size in (step, step / 10):
            while abs(angle + sign * size - best) < 180.0 and loss_at(angle + sign * size) < floor:
                angle += sign * size
        edges.append(angle)
    return edges[0], edges[1]


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--env-model", default="models/env_model.pt")
    parser.add_argument("--source-memory", default="data/memories/source.zarr")
    parser.add_argument("--target-memory", default="data/memories/target.zarr")
    parser.add_argument("--batches", type=int, default=2)
    parser.add_argument("--step", type=float, default=1.0, help="degrees between scanned angles")
    args = parser.parse_args(argv)
    params = load_params(args.params)
    fmt, c = state_format(params.env), params.correspondence
    rng = seed_everything(params.seed).numpy
    env_model = fmt.fp32_output(load_env_model(args.env_model, "cpu").eval().requires_grad_(False))
    mem_s, _ = read_memory(args.source_memory, expect={"role": "source", "state_format": fmt.name})
    mem_t, attrs_t = read_memory(args.target_memory, expect={"role": "target", "state_format": fmt.name})
    g_t = make_models(c, torch.device("cpu"), fmt, mem_t.obs.shape[1:]).g_t
    layer = fmt.angle_layer(g_t)
    if layer is None:
        raise KtError(f"correspondence.generator: {c.generator!r} has no rotation layer to scan")
    angles = np.arange(-180.0 + args.step, 180.0 + args.step / 2, args.step)
    print(f"L_M (unweighted) of G_T's rotation against its angle; target {attrs_t['transform']}, "
          f"{c.search_batch} transitions a batch, every {args.step:g} degrees; the search's candidates "
          f"are {360 / c.angle_candidates:g} degrees apart ({c.angle_candidates})")
    for k in range(args.batches):
        batch = sample_batch(mem_s, mem_t, c.search_batch, rng, torch.device("cpu"))

        def loss_at(degrees: float, batch: Batch = batch) -> float:
            return angle_loss(g_t, layer, env_model, batch, degrees)

        start = time.perf_counter()
        with fmt.searching([g_t]):  # as the search scores it (a ResNet before the rotation skipped)
            losses = np.array([loss_at(a) for a in angles])
            seconds = (time.perf_counter() - start) / len(angles)
            best_angle = float(angles[int(np.argmin(losses))])
            far = circular_distance(angles, best_angle) > 45.0
            floor_angle, floor = float(angles[far][np.argmin(losses[far])]), float(losses[far].min())
            lo, hi = window(loss_at, best_angle, floor, args.step)
        minima = ", ".join(f"{a:+.0f} {v:.4g}" for a, v in local_minima(angles, losses)[:6])
        print(f"batch {k + 1}: local minima (degrees, L_M), lowest first: {minima}")
        print(f"   global minimum {best_angle:+.0f}: {losses.min():.4g}; lowest more than 45 degrees from it "
              f"{floor_angle:+.0f}: {floor:.4g}")
        print(f"   below that from {lo:+.1f} to {hi:+.1f}: a window of {hi - lo:.1f} degrees", flush=True)
        print(f"   {seconds:.3f} s an angle scored ({torch.get_num_threads()} torch threads)", flush=True)


if __name__ == "__main__":
    run_stage(main)
