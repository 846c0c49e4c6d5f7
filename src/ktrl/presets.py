"""Named experiments that differ from params.yaml in many keys, as `dvc exp run -S` flags.

    dvc exp run -n cartpole $(python -m ktrl.presets cartpole)

`cartpole` is the vector-state experiment: CartPole-v1 as the source task, the same task seen
through a seeded signed permutation of its state as the target, the linear generator.
`exp1-fw-800` (Experiment 1, identical target) and `exp2-rr-fw` (the paper's ResNet arm of
Experiment 2) are the frame-wise ResNet recipe of docs/correspondence.md; `exp1-fw` is the same
recipe at 400 updates and `exp1-fw-no-PART` its ablation, one change of it undone (ABLATED);
`exp1-fw-simple` and `exp2-rr-fw-simple` the recipe with M_S from Q_S's own play, `exp1-fw-long`
the first up to 1,200 updates with 10 selection games, `exp1-fw-starts` with one selection game from
each of Pong's 29 starts, `exp1-fw-starts-eps` those games at evaluate's epsilon;
`affine-rot90`, `affine-zoom`, `affine-shift`, `affine-hflip`, `affine-vflip`, `intensity-invert` and
`affint-rot90-invert-joint` the structured generators on Pong seen through those transforms
(docs/structured.md); `breakout` Breakout as the source task, `breakout-sched` the same with
a schedule of its own, and `breakout-constant-rectangle`, `breakout-moving-square` and
`breakout-green-lines` its visual variants through `exp1-fw-starts-eps` (`-random-ms`: with M_S
from random play; `-random-ms-no-lm`: that, without L_M; `-random-ms-no-lm-skip`: that, with
G_T and G_S the input plus a learnt change; `-skip-dz`: that, with G_T's small changes zero in
use; `-skip-dz-stack`: that, with G_T and G_S seeing the frame stack, not one frame;
`-skip-dz-eval100`: `-skip-dz` with its selection games every 100 updates; `NAME-still`: run NAME's
kept G_T played behind the still gate, `evaluate.still_gate`), and
`breakout-green-lines-finetune` the fine-tuning arms on green lines through the G_T of
`breakout-green-lines-random-ms-no-lm` (docs/targets.md).
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path
from typing import Any

from ktrl.config import Params, lookup, parse, read_yaml
from ktrl.formats.registry import check_params
from ktrl.games import with_game_scores

# The frame-wise ResNet recipe that makes the ResNet generators transfer (docs/correspondence.md):
# one single-frame 84x84 ResNet per frame, M_S from random play like M_T, Q_S's feature term, a
# cycle through noisy uint8 grey levels weighted on moving pixels, a smaller batch and D.
FRAMEWISE_RESNET: dict[str, Any] = {
    "memory.source_epsilon": 1.0,
    "correspondence.framewise": True,
    "correspondence.filters": 8,
    "correspondence.downsampling": 0,
    "correspondence.disc_filters": 16,
    "correspondence.cycle_change_weight": 10.0,
    "correspondence.feature_weight": 10.0,
    "correspondence.cycle_quantize": True,
    "correspondence.cycle_noise": 0.02,
    "correspondence.batch_size": 8,
    "correspondence.lr": 0.0005,
}

# The ablation of that recipe (docs/correspondence.md "The ablation"): exp1-fw with one change
# back at its params.yaml default; the smaller networks, batch and learning rate go together.
ABLATED: dict[str, tuple[str, ...]] = {
    "random-ms": ("memory.source_epsilon",),
    "framewise": ("correspondence.framewise",),
    "fullres": ("correspondence.downsampling",),
    "feature": ("correspondence.feature_weight",),
    "quantnoise": ("correspondence.cycle_quantize", "correspondence.cycle_noise"),
    "motion": ("correspondence.cycle_change_weight",),
    "small": ("correspondence.filters", "correspondence.disc_filters", "correspondence.batch_size",
              "correspondence.lr"),
}
# The structured generators' runs (docs/structured.md): the searched start scored before any update.
STRUCTURED: dict[str, Any] = {"correspondence.steps": 600, "correspondence.eval_at_start": True}

# Breakout's source learner: epsilon at its floor after a fifth of the budget, the learning rate
# decayed linearly to 0, 2.5M agent steps.
BREAKOUT_SOURCE: dict[str, Any] = {"env.game": "breakout", "source.total_steps": 2_500_000,
                                   "source.pqn.eps_decay_fraction": 0.2, "source.pqn.lr_decay": True}

PRESETS: dict[str, dict[str, Any]] = {
    "exp1-fw": {"lambda_cyc": 1.0, "lambda_q": 1.0, "lambda_m": 1.0, "target.transform": "identity",
                "correspondence.generator": "resnet", "correspondence.steps": 400, **FRAMEWISE_RESNET},
    "exp1-fw-800": {"lambda_cyc": 1.0, "lambda_q": 1.0, "lambda_m": 1.0, "target.transform": "identity",
                    "correspondence.generator": "resnet", "correspondence.steps": 800, **FRAMEWISE_RESNET,
                    "correspondence.search_batch": 32, "correspondence.eval_games": 10},
    "exp2-rr-fw": {"lambda_cyc": 1.0, "lambda_q": 0.0, "lambda_m": 1.0, "target.transform": "rot90",
                   "correspondence.generator": "resnet_rotation", "correspondence.steps": 400,
                   **FRAMEWISE_RESNET, "correspondence.search_batch": 32},
    "affine-rot90": {"target.transform": "rot90", **STRUCTURED, "correspondence.generator": "affine"},
    "affine-zoom": {"target.transform": "zoom", **STRUCTURED, "correspondence.generator": "affine"},
    "affine-shift": {"target.transform": "shift", **STRUCTURED, "correspondence.generator": "affine"},
    "affine-hflip": {"target.transform": "hflip", **STRUCTURED, "correspondence.generator": "affine"},
    "affine-vflip": {"target.transform": "vflip", **STRUCTURED, "correspondence.generator": "affine"},
    "intensity-invert": {"target.transform": "invert", **STRUCTURED,
                         "correspondence.generator": "intensity"},
    "affint-rot90-invert-joint": {"target.transform": "rot90+invert", **STRUCTURED,
                                  "correspondence.generator": "affine+intensity"},
    # Breakout as the source task: its scores from ktrl.games (no early stop; 30 is learned).
    "breakout": {"env.game": "breakout"},
    # The same with a schedule of Breakout's own: Pong's left its learner at high epsilon for the
    # first 1M of 2M steps and its scores swinging at the end (docs/source-agent.md, "Breakout").
    "breakout-sched": BREAKOUT_SOURCE,
    "cartpole": {
        # L_M weighs 100 to the GAN's 1: a 4-number state distribution has near-symmetries the
        # GAN cannot tell apart, and with lambda_m 10 some seeds stuck in a wrong map.
        "lambda_m": 100.0,
        "env.game": "CartPole-v1",
        "source.total_steps": 400_000,
        "source.stop_every": 0,  # as its committed run: every step of the budget
        "source.bf16": False,
        "source.eval_games": 20,
        "source.eval_envs": 10,
        "source.curve_every": 5_000,
        "source.mlp_hidden": 128,
        "source.pqn.num_envs": 32,
        "source.pqn.rollout_steps": 32,
        "source.pqn.epochs": 4,
        "source.pqn.minibatches": 8,
        "source.pqn.lr": 0.0003,
        "source.pqn.lr_decay": True,
        "source.pqn.td_lambda": 0.9,
        "source.pqn.eps_end": 0.01,
        "source.pqn.eps_decay_fraction": 0.2,
        "memory.transitions": 10_000,
        "memory.num_envs": 8,
        # M_S by the uniform random policy, like M_T: the GAN then compares like with like
        # (the states an expert visits are not the states of random play), and F_S is fitted
        # where L_M uses it.
        "memory.source_epsilon": 1.0,
        "target.transform": "signed_permutation",
        "env_model.epochs": 20,
        "env_model.batch_size": 128,
        "env_model.lr": 0.001,
        "env_model.bf16": False,
        "correspondence.generator": "linear",
        "correspondence.steps": 4000,
        "correspondence.batch_size": 128,
        "correspondence.lr": 0.003,
        "correspondence.pool_size": 0,
        "correspondence.eval_every": 250,
        "correspondence.eval_games": 10,
        "correspondence.eval_envs": 10,
        "correspondence.log_every": 50,
        # Stop only at Q_S's own score: a perfect 500 in every selection game, which CartPole allows.
        "correspondence.stop_fraction": 1.0,
        "correspondence.bf16": False,
        "evaluate.games": 30,
        "finetune.total_steps": 400_000,
        "finetune.threshold": 475.0,
        "finetune.lr_scale": 0.1,
        "finetune.curve_every": 5_000,
    },
}




def _without(name: str, keys: tuple[str, ...]) -> dict[str, Any]:
    """Preset `name` with `keys` left at their params.yaml defaults."""
    return {k: v for k, v in PRESETS[name].items() if k not in keys}


PRESETS.update({f"exp1-fw-no-{part}": _without("exp1-fw", keys) for part, keys in ABLATED.items()})
# The simpler recipe: M_S from Q_S's own play (the memory default) in place of random play, the
# part of the recipe whose removal gave the higher mean over the ablation's three seeds; run at
# correspondence seeds 3, 4, 5, which no choice of the recipe looked at (docs/correspondence.md).
PRESETS.update({f"{name}-simple": _without(name, ABLATED["random-ms"]) for name in ("exp1-fw", "exp2-rr-fw")})
# The simpler Experiment 1 recipe with a stop rule that extends rather than ends: up to the
# params.yaml 1,200 updates, stopping once 10 selection games (not 5) reach the stop score; the
# two ways it failed at seeds 3-5 were too few updates and too few selection games.
PRESETS["exp1-fw-long"] = {**_without("exp1-fw-simple", ("correspondence.steps",)),
                           "correspondence.eval_games": 10}
# A G_T that wins 10 selection games can still lose whole games from other starts (seed 7 of
# exp1-fw-long, docs/correspondence.md); Pong has 29 starts, so a selection can play them all.
PRESETS["exp1-fw-starts"] = {**_without("exp1-fw-long", ("correspondence.eval_games",)),
                             "correspondence.eval_starts": True}
# Greedy games from every start still kept G_Ts that lose test games played at evaluate.epsilon
# (seed 11 of exp1-fw-starts): the selection games played as the test games are.
PRESETS["exp1-fw-starts-eps"] = {**PRESETS["exp1-fw-starts"], "correspondence.eval_epsilon": 0.01}
# Gamrian & Goldberg's visual variants of Breakout (docs/targets.md), each through that recipe on
# the Q_S of breakout-sched. The moving square shows all three of its places only in a memory of 4
# environments (2,500 steps each); 8 environments of 1,250 steps see two.
PRESETS.update({f"breakout-{variant.replace('_', '-')}": {**PRESETS["exp1-fw-starts-eps"], **BREAKOUT_SOURCE,
                                                          "target.transform": variant, **extra}
                for variant, extra in (("constant_rectangle", {}), ("moving_square", {"memory.num_envs": 4}),
                                       ("green_lines", {}))})
# M_S from random play, like M_T: on Breakout Q_S's own play clears bricks that random play never
# reaches, a difference between the memories that no G_T of the target should learn.
BREAKOUT_VARIANTS = ("breakout-constant-rectangle", "breakout-moving-square", "breakout-green-lines")
PRESETS.update({f"{name}-random-ms": {**PRESETS[name], "memory.source_epsilon": 1.0}
                for name in BREAKOUT_VARIANTS})
# Without L_M: Breakout's F_S leaves the ball out of the frames it predicts (its env model strip),
# so L_M does not tell a G_T that erases the ball from one that keeps it.
PRESETS.update({f"{name}-random-ms-no-lm": {**PRESETS[f"{name}-random-ms"], "lambda_m": 0.0}
                for name in BREAKOUT_VARIANTS})
# The same with G_T and G_S as changes of their input frame (resnet_skip): the identity at the
# start, so that the ball and paddle, which no variant moves, need not be learnt again.
PRESETS.update({f"{name}-random-ms-no-lm-skip": {**PRESETS[f"{name}-random-ms-no-lm"],
                                                 "correspondence.generator": "resnet_skip"}
                for name in BREAKOUT_VARIANTS})
# The same with the dead zone 0.06 on G_T's change in use (correspondence.dead_zone): the best of 0,
# 0.03, 0.06, 0.1, 0.2 and 0.3 for the green-lines G_T of the -skip run, on the paired states of the
# illustration seeds (python -m ktrl.g_t_check --dead-zone), never a test game (docs/targets.md).
PRESETS.update({f"{name}-random-ms-no-lm-skip-dz": {**PRESETS[f"{name}-random-ms-no-lm-skip"],
                                                    "correspondence.dead_zone": 0.06}
                for name in BREAKOUT_VARIANTS})
# The same with G_T and G_S seeing the whole frame stack (framewise: false) in place of one frame at a
# time: the moving square stays put for 1,000 agent steps while the ball moves from frame to frame,
# which a frame-wise map, seeing one frame, cannot tell apart.
PRESETS.update({f"{name}-random-ms-no-lm-skip-dz-stack": {**PRESETS[f"{name}-random-ms-no-lm-skip-dz"],
                                                          "correspondence.framewise": False}
                for name in BREAKOUT_VARIANTS})
# The green-lines -skip-dz run with its selection games every 100 updates, not 200: its selection
# scores swung by 5 or more from one evaluation to the next (docs/targets.md), so twice the G_Ts
# are looked at on the selection games before one is kept.
PRESETS["breakout-green-lines-random-ms-no-lm-skip-dz-eval100"] = {
    **PRESETS["breakout-green-lines-random-ms-no-lm-skip-dz"], "correspondence.eval_every": 100}
# The -skip-dz runs with L_id weighted 1 (correspondence.identity_weight): G_T leaves a source state as
# it is, G_S a target state. The moving square's kept G_T dimmed the ball along with the square; L_id
# charges such a change on a source state, where G_S cannot make up for it as in the cycle. At weight 1
# it left G_T's change of the moving pixels as it was (docs/targets.md).
PRESETS.update({f"{name}-random-ms-no-lm-skip-dz-id": {**PRESETS[f"{name}-random-ms-no-lm-skip-dz"],
                                                       "correspondence.identity_weight": 1.0}
                for name in BREAKOUT_VARIANTS})
# The -skip-dz runs with L_cyc's moving pixels weighted by 41 in place of 11 (cycle_change_weight 40).
# Under a green line that covers 0.8 of a pixel the ball adds at most 22 of 255 grey levels (0.2 of
# its 110), which G_T has to give back five times over; the source cycle G_T(G_S(s)) = s charges its
# error there at that weight.
PRESETS.update({f"{name}-random-ms-no-lm-skip-dz-ccw40": {**PRESETS[f"{name}-random-ms-no-lm-skip-dz"],
                                                          "correspondence.cycle_change_weight": 40.0}
                for name in BREAKOUT_VARIANTS})
# The -skip-dz runs with the coordinate planes (correspondence.coords): with no stride-2 layer the
# frame-wise G_T sees a 25x25-pixel window around each pixel and maps a patch alike wherever it is,
# so it cannot tell the moving square, drawn at three places on one band of rows, from a ball of its
# size elsewhere; the -skip-dz run's kept G_T dimmed the ball. With them the moving square scored a
# little higher, green lines near random play (docs/targets.md).
PRESETS.update({f"{name}-random-ms-no-lm-skip-dz-xy": {**PRESETS[f"{name}-random-ms-no-lm-skip-dz"],
                                                       "correspondence.coords": True}
                for name in BREAKOUT_VARIANTS})
# The moving square's -skip-dz-xy run with L_id weighted 1 and the moving pixels of L_cyc and L_id
# weighted by 151 (cycle_change_weight 150): its kept G_T still dimmed the ball, and changed a
# source state's ball and paddle as much as a target state's; L_id charges that change on a source
# state, and at weight 151 the moving pixels, 0.0064 of a state, hold about half of its weight. It
# kept the ball and scored the moving square's highest, short of 0.8 of Q_S on Breakout (docs/targets.md).
PRESETS["breakout-moving-square-random-ms-no-lm-skip-dz-xy-id-ccw150"] = {
    **PRESETS["breakout-moving-square-random-ms-no-lm-skip-dz-xy"],
    "correspondence.identity_weight": 1.0, "correspondence.cycle_change_weight": 150.0}
# The -skip-dz runs with G_T averaged over its recent updates (correspondence.weight_average 0.99,
# about the last 100 updates, half the 200 between evaluations): the green-lines run's selection
# scores swung by 5 or more from one evaluation to the next and its kept G_T scored 27.7 on the test
# games against 32.2 on the selection games; the average of a GAN generator's weights swings less. On
# green lines its selection games rose at every evaluation and reached the stop score, and its test
# games stayed level with -skip-dz's (docs/targets.md).
PRESETS.update({f"{name}-random-ms-no-lm-skip-dz-avg": {**PRESETS[f"{name}-random-ms-no-lm-skip-dz"],
                                                        "correspondence.weight_average": 0.99}
                for name in BREAKOUT_VARIANTS})
# The -skip-dz runs with the L_id and moving-pixel weighting of the moving square's
# -skip-dz-xy-id-ccw150 run, without its coordinate planes (with them green lines fell to random
# play): every green-lines G_T below 0.8 of Q_S on Breakout dimmed the ball, and L_id at 151 on the
# moving pixels charges that change on a source state, where G_S cannot make up for it.
PRESETS.update({f"{name}-random-ms-no-lm-skip-dz-id-ccw150": {**PRESETS[f"{name}-random-ms-no-lm-skip-dz-id"],
                                                              "correspondence.cycle_change_weight": 150.0}
                for name in BREAKOUT_VARIANTS})
# Kept G_Ts of earlier runs played behind the still gate (evaluate.still_gate, ktrl.still_gate): G_T's
# change only at the pixels that are the same in all 4 frames of the stack, the target's own pixels
# wherever anything moves. Every variant's mark holds still over a stack; the kept G_Ts erred as much
# or more on the moving ball and paddle, which the transform leaves alone. On the paired
# states of the illustration seeds (python -m ktrl.g_t_check --still-gate) Q_S's action through G_T
# matched its action on the source 0.977 of the time behind the gate against 0.676 without it
# (moving square), 0.885 against 0.690 (green lines, -skip-dz). Only evaluate runs again (its run-cache
# holds the runs' other stages). Over the 30 test games Q_S through the gated G_T played 41.6 on the
# moving square (21.7 without the gate) and 33.6 and 33.1 on green lines (27.7 and 26.7), against
# Q_S's 36.8 on Breakout (docs/targets.md).
STILL_GATED = ("breakout-moving-square-random-ms-no-lm-skip-dz-xy-id-ccw150",
               "breakout-green-lines-random-ms-no-lm-skip-dz",
               "breakout-green-lines-random-ms-no-lm-skip-dz-avg")
PRESETS.update({f"{name}-still": {**PRESETS[name], "evaluate.still_gate": True} for name in STILL_GATED})
# The fine-tuning arms on green lines (transfer through the G_T of its -random-ms-no-lm run, naive,
# scratch), 600,000 agent steps each.
PRESETS["breakout-green-lines-finetune"] = {**PRESETS["breakout-green-lines-random-ms-no-lm"],
                                            "finetune.total_steps": 600_000}


def apply(params: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A copy of the params mapping with dotted keys overridden; an unknown key is refused."""
    out = copy.deepcopy(params)
    for dotted, value in overrides.items():
        parent, _, last = dotted.rpartition(".")
        try:
            node = lookup(out, parent) if parent else out
            lookup(node, last)
        except KeyError:
            raise KeyError(f"{dotted}: not a params key") from None
        node[last] = value
    return out


def preset_params(name: str, path: str | Path = "params.yaml") -> Params:
    """params.yaml with the preset applied, validated."""
    data = apply(read_yaml(path), PRESETS[name])
    where = f"{Path(path).name} + preset {name}: "
    return check_params(with_game_scores(parse(Params, data, where), where), where)


def flags(name: str) -> list[str]:
    return [f"-S {k}={v}" for k, v in PRESETS[name].items()]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("preset", choices=sorted(PRESETS))
    print(" ".join(flags(parser.parse_args(argv).preset)))


if __name__ == "__main__":
    main()
