"""The searched start of G_S and G_T: each structured layer (angle, affine matrix, intensity
map) set to the best of a few candidates scored on the data before any gradient step."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from ktrl.cyclegan import Batch, LossSettings, Models, generator_terms
from ktrl.formats.base import SearchedLayer, StateFormat
from ktrl.gan_losses import mean_frame_distance, model_loss, relative_model_loss
from ktrl.q_views import PreciseQ


def search_start(models: Models, fmt: StateFormat, batch: Batch, q: PreciseQ, env_model: nn.Module,
                 loss: LossSettings, candidates: int, rng: np.random.Generator,
                 noise: torch.Generator | None = None) -> list[float]:
    """Start the searched layers (angle, affine matrix, intensity map) where the RL terms are lowest,
    found from the data.

    The losses are not convex in these parameters (L_M on Pong has many local minima in the angle,
    the right one in a narrow window, measured by `ktrl.angle_landscape` in docs/correspondence.md;
    a reflection is out of reach of gradient steps), so gradient descent from any single start can
    stall, and the candidates must lie closer together than that window is wide. Each
    searched layer is set in turn to the candidates of each stage of its search (the rotation:
    `candidates` evenly spaced angles at a random offset); the one where the weighted RL terms
    (everything but the GAN, whose discriminators are untrained here) are lowest is kept: for G_T,
    L_M alone when lambda_m > 0 (the other terms are cycles); for a layer that can crop, zoom,
    shift or flatten the picture, L_M relative to the change of G_T's output
    (`relative_model_loss`) plus the distance of G_T's mean frame to M_S's
    (`mean_frame_distance`: the relative L_M alone preferred a further zoom-in to the inverse
    of a zoom). A generator of
    several searched layers first scores every combination of its layers' coarse candidates (for
    affine+intensity: 8 dihedral elements times rising or falling grey levels), then is searched
    twice over, each layer with the others at their best so far. With all RL weights 0 (the GAN
    baseline) nothing is searched. Returns the weighted loss of each candidate of G_T's first
    stage.
    """
    rl = {k: w for k, w in loss.weights.items() if k != "gan" and w > 0.0}  # the weighted RL terms
    if candidates <= 1 or not rl:
        return []
    offset = float(rng.uniform(0.0, 1.0))
    # The cycle terms (cyc, q, f) see only G_S∘G_T: any pair of inverse maps satisfies them, the
    # pair at G_S's starting map best, so G_T is scored on L_M alone where it is weighted.
    # G_S, searched next with G_T fixed, is scored on every RL term.
    scored = {"g_t": {"m": rl["m"]} if "m" in rl else rl, "g_s": rl}
    first: list[float] = []
    with fmt.searching(models.generators()), torch.no_grad():
        for name in ("g_t", "g_s"):
            layers = fmt.search_layers(getattr(models, name))
            score = scorer(models, batch, q, env_model, loss, scored[name], noise)
            rank = mean_ranker(getattr(models, name), *((batch.real_t, batch.real_s) if name == "g_t"
                                                         else (batch.real_s, batch.real_t)))
            # L_M does not see G_S: scored on it alone, every G_S candidate ties and the first is kept.
            ties = name == "g_s" and set(scored[name]) == {"m"}
            coarse = [layer for layer in layers if layer.coarse_candidates()]
            if len(coarse) > 1 and not ties:
                losses = search_combinations(coarse, score)
                first = first or losses
            for _ in range(2 if len(layers) > 1 else 1):
                for layer in layers:
                    losses = search_layer(layer, offset, candidates, score, ties, rank)
                    first = first or losses
    return first


Score = Callable[[bool], float]  # the search's loss of the generators as they are; True: relative


def scorer(models: Models, batch: Batch, q: PreciseQ, env_model: nn.Module, loss: LossSettings,
           weights: dict[str, float], noise: torch.Generator | None) -> Score:
    """The weighted RL terms of the generators as they are, for a layer scored relative or not.
    L_M alone costs G_T's two passes and F_S, nothing else."""

    def score(relative: bool) -> float:
        if set(weights) == {"m"}:
            mapped = models.g_t(batch.real_t)
            if not relative:
                return float(weights["m"] * model_loss(env_model, mapped, batch.action_t,
                                                       models.g_t(batch.next_t)))
            m = relative_model_loss(env_model, mapped, batch.action_t, models.g_t(batch.next_t))
            return float(weights["m"] * (m + mean_frame_distance(mapped, batch.real_s)))
        terms, _ = generator_terms(models, batch, q, env_model, loss, noise)
        return float(sum(w * terms[k] for k, w in weights.items()))

    return score


def search_combinations(coarse: list[SearchedLayer], score: Score) -> list[float]:
    """Every combination of the layers' coarse candidates scored; the best kept. Returns the losses."""
    combos = list(itertools.product(*(layer.coarse_candidates() for layer in coarse)))
    relative = any(layer.relative_search for layer in coarse)
    losses = []
    for combo in combos:
        for layer, v in zip(coarse, combo, strict=True):
            layer.searched.copy_(v)
        losses.append(score(relative))
    for layer, v in zip(coarse, combos[int(np.argmin(losses))], strict=True):
        layer.searched.copy_(v)
    return losses


def mean_ranker(generator: nn.Module, inputs: torch.Tensor, other: torch.Tensor) -> Callable[[], float]:
    """The distance of the generator's mean output frame to `other`'s mean frame, computed on the
    mean input alone: for a linear map (an affine sampling) exactly `mean_frame_distance` of the
    whole batch, at the cost of one state."""
    mean_in = inputs.float().mean(0, keepdim=True)
    mean_other = other[:, -1].float().mean(0)
    return lambda: float((generator(mean_in)[0, -1].float() - mean_other).abs().mean())


def shortlisted(layer: SearchedLayer, values: list[torch.Tensor], rank: Callable[[], float]
                ) -> list[torch.Tensor]:
    """The best `layer.shortlist` candidates of each group by `rank`, groups in their first order."""
    groups: dict[object, list[tuple[float, int]]] = {}
    for k, v in enumerate(values):
        layer.searched.copy_(v)
        groups.setdefault(layer.shortlist_group(v), []).append((rank(), k))
    return [values[k] for members in groups.values() for _, k in sorted(members)[:layer.shortlist]]


def search_layer(layer: SearchedLayer, offset: float, candidates: int, score: Score, ties: bool,
                 rank: Callable[[], float] | None = None) -> list[float]:
    """Each stage of the layer's search: its candidates scored (only the first where all tie), the
    best kept; with `layer.shortlist`, only the best few of each group by `rank` (the mean frame's
    distance) are scored. Returns the losses of the first stage."""
    first: list[float] = []
    for stage in layer.search_stages(offset, candidates):
        values = stage(layer.searched.detach().clone())
        if rank is not None and not ties and layer.shortlist > 0:
            values = shortlisted(layer, values, rank)
        losses = []
        for v in values if not ties else values[:1]:
            layer.searched.copy_(v)
            losses.append(score(layer.relative_search))
        layer.searched.copy_(values[int(np.argmin(losses))])
        first = first or losses
    return first
