"""Typed, frozen configs read from params.yaml.

Every section of params.yaml maps to one frozen dataclass below. `parse` refuses unknown keys,
missing keys, wrong types and out-of-range values, and names the offending key in its message
(``params.yaml: source.pqn.lr: must be > 0, got -1.0``). A field's bounds and choices live in
its metadata, next to the one-line description that serves as its documentation. What depends on
the state format (which games, transforms and generators exist) is checked by `ktrl.params`.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

from ktrl.errors import KtError

T = TypeVar("T")


class ConfigError(KtError):
    """A params file that does not match its typed config."""


def field(doc: str, *, gt: float | None = None, ge: float | None = None, le: float | None = None,
          lt: float | None = None, default: Any = dataclasses.MISSING) -> Any:
    """A dataclass field with a description and optional numeric bounds."""
    meta = {"doc": doc, "gt": gt, "ge": ge, "le": le, "lt": lt}
    return dataclasses.field(metadata=meta, default=default)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The ALE game and its preprocessing, shared by every stage that plays it."""

    game: str = field("ALE ROM id in snake_case (frames: pong, breakout), or a gymnasium "
                      "classic-control id (vector states: CartPole-v1, Acrobot-v1); the four keys "
                      "below apply to ALE games only")
    frame_skip: int = field("agent steps repeat the action this many frames (max over last two)", ge=1)
    noop_max: int = field("at most this many no-op actions at the start of each game", ge=0)
    repeat_action_probability: float = field("sticky-action probability (0: deterministic ALE)",
                                             ge=0.0, le=1.0)
    num_threads: int = field("threads that step the vectorised emulators", ge=1)


@dataclasses.dataclass(frozen=True)
class PQNConfig:
    """Parallel Q-learning with lambda-returns and no replay memory (Gallici et al. 2024)."""

    num_envs: int = field("environments stepped in parallel", ge=1)
    rollout_steps: int = field("steps per environment between updates", ge=1)
    epochs: int = field("passes over each rollout", ge=1)
    minibatches: int = field("minibatches each rollout is split into", ge=1)
    optimizer: Literal["adam", "radam"] = field("adam, or radam (rectified Adam, as the reference PQN)")
    lr: float = field("learning rate of the optimizer", gt=0.0)
    lr_decay: bool = field("decay the learning rate linearly to 0 over total_steps")
    gamma: float = field("discount factor", gt=0.0, le=1.0)
    td_lambda: float = field("lambda of the Q(lambda) returns", ge=0.0, le=1.0)
    eps_start: float = field("exploration epsilon at step 0", ge=0.0, le=1.0)
    eps_end: float = field("exploration epsilon after eps_decay_fraction of training", ge=0.0, le=1.0)
    eps_decay_fraction: float = field("fraction of total_steps over which epsilon decays",
                                      gt=0.0, le=1.0)
    max_grad_norm: float = field("gradient norm clip", gt=0.0)
    channels_last: bool = field("frames: the Q-network's weights and inputs in channels-last memory "
                                "layout (the same arithmetic; a faster convolution backward on CPUs)")
    overlap: bool = field("act for one half of the environments while the other half steps in its "
                          "emulator threads (the same run; pays only where cores are left idle, "
                          "docs/source-agent.md)")


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """The paper's Algorithm 1: DQN with a replay memory and a target network."""

    replay_size: int = field("transitions kept in the replay memory (n_M)", ge=1)
    batch_size: int = field("minibatch size (n_B)", ge=1)
    learning_starts: int = field("steps of experience before the first update", ge=1)
    train_every: int = field("agent steps per gradient update", ge=1)
    target_sync: int = field("updates between target-network synchronisations (n_U)", ge=1)
    lr: float = field("RMSprop learning rate", gt=0.0)
    gamma: float = field("discount factor", gt=0.0, le=1.0)
    eps_start: float = field("exploration epsilon at step 0", ge=0.0, le=1.0)
    eps_end: float = field("exploration epsilon after eps_decay_steps", ge=0.0, le=1.0)
    eps_decay_steps: int = field("agent steps over which epsilon decays linearly", ge=1)


@dataclasses.dataclass(frozen=True)
class SourceConfig:
    """Stage train_source: learn Q_S on the source task."""

    algo: Literal["pqn", "dqn"] = field("learning algorithm")
    total_steps: int = field("agent steps of experience (all environments together); at most the "
                             "10,000,000 seeds of a range (ktrl.seeds)", ge=1, le=10_000_000)
    width: float = field("channel multiplier of the Nature CNN (1.0: the paper's network)", gt=0.0)
    mlp_hidden: int = field("units of each of the two hidden layers of the MLP Q-network (vector "
                            "states)", ge=1)
    layer_norm: bool = field("LayerNorm after every hidden layer (PQN needs it: no target net)")
    conv_norm: Literal["map", "channels"] = field(
        "frames: what LayerNorm normalises a convolution's output over: map (its channels and "
        "positions together) or channels (the channels at each position, as the reference PQN)")
    init: Literal["torch", "he"] = field(
        "frames: first weights of the Q-network: torch (the layers' defaults) or he (He-normal, zero "
        "biases, as the reference PQN)")
    bf16: bool = field("bfloat16 autocast for the network on the device in use (CUDA, or a CPU with AMX)")
    eval_games: int = field("greedy games played to measure the final agent", ge=20)
    eval_epsilon: float = field("epsilon of the evaluation games", ge=0.0, le=0.01)
    eval_envs: int = field("environments that play the evaluation games in parallel", ge=1)
    stop_every: int = field("0: learn for total_steps; N > 0: while the last 20 learning games average "
                            "stop_gate or more, play stop_games greedy games at most every N agent "
                            "steps, and stop once they average stop_score", ge=0)
    stop_score: float | None = field("the score that stops learning early (with stop_every > 0); null: "
                                     "env.game's own (ktrl.games; none for a game without one)")
    stop_gate: float | None = field("the mean of the last 20 learning games from which evaluations "
                                    "that may stop learning are played (with stop_every > 0); null: "
                                    "env.game's own")
    stop_games: int = field("greedy games of each evaluation that may stop learning early", ge=1)
    curve_every: int = field("agent steps between learning-curve points", ge=1)
    checkpoint_seconds: float = field("wall seconds between checkpoints", gt=0.0)
    pqn: PQNConfig = field("settings used when algo is pqn")
    dqn: DQNConfig = field("settings used when algo is dqn")


@dataclasses.dataclass(frozen=True)
class MemoryConfig:
    """Stages collect_source_memory and collect_target_memory: the experience memories."""

    transitions: int = field("transitions written to each memory", ge=1)
    num_envs: int = field("environments that collect in parallel", ge=1)
    chunk_transitions: int = field("transitions per zarr chunk (few, large chunks)", ge=1)
    source_epsilon: float = field("exploration epsilon of the trained policy on the source task",
                                  ge=0.0, le=1.0)


@dataclasses.dataclass(frozen=True)
class TargetConfig:
    """The target task: the source task seen through a transform of every state."""

    transform: str = field(
        "frames: identity, rot90, rot180, rot270, hflip, vflip, transpose, antitranspose, zoom, shift, "
        "invert, gamma, constant_rectangle, moving_square, green_lines, or a composition applied left "
        "to right (rot90+invert); vector states: a seeded map (identity, orthogonal, "
        "signed_permutation, affine); either: package.module:function, a pure map of one state "
        "defined outside the project (docs/targets.md)")
    map_seed: int = field("seed that draws the map of a vector-state transform", ge=0)
    zoom: float = field("frames, transform zoom: the centre 1/zoom of each side enlarged to the frame",
                        ge=1.0, le=1.5)
    shift: tuple[int, int] = field("frames, transform shift: [dx, dy] pixels right and down", ge=-20, le=20)
    gamma: float = field("frames, transform gamma: grey level 255 (x / 255) ** gamma", ge=0.3, le=3.0)
    env: str | None = field(
        "the target task's environment, null for env.game itself: frames, another ALE game with the "
        "source's actions (breakout, ALE/Breakout-v5); vector states, any registered gymnasium id "
        "(module:Name-v0 imports module first) with the source's actions and state size", default=None)


@dataclasses.dataclass(frozen=True)
class EnvModelConfig:
    """Stage train_env_model: F_S, (s_t, a_t) -> s_t+1, learned on M_S. Vector states use
    hidden, epochs, batch_size, lr and val_fraction; the other keys are the frame model's."""

    filters: int = field("filters of the first layer of the ResNet (the paper: 64)", ge=1)
    blocks: int = field("residual blocks; the action enters the middle one (the paper: 9)", ge=1)
    epochs: int = field("passes over the training split", ge=1)
    batch_size: int = field("minibatch size", ge=2)
    lr: float = field("Adam learning rate, linearly decayed to 0", gt=0.0)
    val_fraction: float = field("share of M_S held out for validation", gt=0.0, lt=1.0)
    hidden: int = field("units of each of the two hidden layers of the MLP model (vector states)",
                        ge=1)
    change_weight: float = field("extra loss weight of pixels that change between frames", ge=0.0)
    dead_zone: float = field("in use, predicted pixel changes smaller than this are zero", ge=0.0, lt=1.0)
    bf16: bool = field("bfloat16 autocast on the device in use (CUDA or CPU)")


@dataclasses.dataclass(frozen=True)
class CorrespondenceConfig:
    """Stage learn_correspondence: G_S, G_T, D_S, D_T of the RL-specific CycleGAN."""

    generator: str = field(
        "frames: rotation (one learnable angle), affine (a 2x3 matrix), intensity (a map of grey "
        "levels), affine+intensity, resnet (the CycleGAN ResNet), resnet_skip (the ResNet's output added "
        "to its input, the identity at the start), resnet_rotation and resnet+affine "
        "(the ResNet, then the rotation or affine layer); vector states: linear (one affine map), mlp "
        "(two hidden layers)")
    filters: int = field("ResNet generator filters (the paper: 64)", ge=1)
    blocks: int = field("ResNet generator residual blocks (the paper: 9)", ge=1)
    downsampling: int = field("ResNet generator stride-2 layers before its blocks (CycleGAN and the "
                              "paper: 2, 84 -> 21 pixels; 0 keeps the 84x84 frame)", ge=0, le=2)
    framewise: bool = field("ResNet generators map each frame of a stack alike with one set of "
                            "single-frame filters (false: the first layer mixes the frames)")
    disc_filters: int = field("PatchGAN filters of the first layer (the paper: 64)", ge=1)
    disc_layers: int = field("PatchGAN strided layers (the paper: 3)", ge=1)
    hidden: int = field("hidden units of the MLP generator (vector states)", ge=1)
    disc_hidden: int = field("hidden units of the MLP discriminator (vector states)", ge=1)
    dead_zone: float = field("resnet_skip: in use (eval mode), changes of a frame smaller than this are "
                             "zero; learning sees the raw change (0: off)", ge=0.0, lt=1.0)
    coords: bool = field("resnet, resnet_skip: the first layer also sees each pixel's row and column in "
                         "[-1, 1] (CoordConv), so that a change can depend on where it is on the screen")
    weight_average: float = field("decay of an exponential moving average of G_T's weights, taken after "
                                  "every update from the first: the averaged G_T plays the selection "
                                  "games and is the one kept (0: G_T as learnt)", ge=0.0, lt=1.0)
    cycle_change_weight: float = field("extra weight of L_cyc at the pixels that move within a frame "
                                       "stack (0: the paper's unweighted L_cyc)", ge=0.0)
    feature_weight: float = field("weight of L_F, L1 between Q_S's convolution features of a source "
                                  "state and of its reconstruction (0: off, the paper)", ge=0.0)
    identity_weight: float = field("weight of L_id, L1 between a source state and G_T's image of it and "
                                   "between a target state and G_S's (0: off, the paper)", ge=0.0)
    cycle_quantize: bool = field("round G_S's and G_T's outputs to uint8 grey levels (straight-through) "
                                 "before the other generator maps them back in L_cyc, L_Q and L_F")
    cycle_noise: float = field("std of Gaussian noise added to those outputs before the rounding", ge=0.0)
    steps: int = field("generator updates (one discriminator update each)", ge=1)
    batch_size: int = field("transitions per memory per update", ge=1)
    lr: float = field("Adam learning rate of the networks", gt=0.0)
    rotation_lr: float = field("Adam learning rate of the searched layers: the rotation angle (radians), "
                               "the affine matrix, the grey-level map", gt=0.0)
    beta1: float = field("Adam beta1", ge=0.0, lt=1.0)
    beta2: float = field("Adam beta2", ge=0.0, lt=1.0)
    decay_fraction: float = field("final share of steps over which lr decays linearly to 0",
                                  ge=0.0, le=1.0)
    pool_size: int = field("image pool size (0: none)", ge=0)
    angle_candidates: int = field("evenly spaced start angles tried on the RL terms (<= 1: no search; "
                                  "every searched layer starts at the identity)", ge=0)
    search_batch: int = field("transitions per memory that the search of the searched layers is scored on",
                              ge=1)
    eval_every: int = field("updates between evaluations of Q_S(G_T(s)) on the target", ge=1)
    eval_at_start: bool = field("evaluate G_T once more right after the search (update 0), so that a "
                                "searched start that already undoes the target is kept")
    eval_games: int = field("games per evaluation", ge=1)
    eval_starts: bool = field("an evaluation plays one game from each start the target game can have "
                              "(frames: 29 no-op starts on the defaults) in place of eval_games games")
    eval_epsilon: float = field("probability of a random action in those games (0: greedy; evaluate.epsilon "
                                "plays them as the test games are played)", ge=0.0, le=1.0)
    eval_envs: int = field("environments that play them in parallel", ge=1)
    stop_fraction: float = field("stop at the first evaluation whose games average this fraction of "
                                 "Q_S's own score (only when that score is above 0); 0: learn for "
                                 "all the steps", ge=0.0, le=1.0)
    log_every: int = field("updates between loss-curve points", ge=1)
    bf16: bool = field("bfloat16 autocast on the device in use (CUDA or CPU)")
    seed_offset: int = field("added to the top-level seed for this stage alone: a seed sweep of the "
                             "correspondence that keeps Q_S, the memories and F_S (at most 1,000,000, "
                             "so that the selection games stay in their range, ktrl.seeds)",
                             ge=0, le=1_000_000)
    checkpoint_seconds: float = field("wall seconds between checkpoints", gt=0.0)


@dataclasses.dataclass(frozen=True)
class EvaluateConfig:
    """Stage evaluate: the transferred policy and its baselines, over many games."""

    games: int = field("games per policy (30 or more for a usable confidence interval)", ge=1)
    epsilon: float = field("exploration epsilon of every greedy policy evaluated", ge=0.0, le=0.05)
    num_envs: int = field("environments that play the games in parallel", ge=1)
    still_gate: bool = field("frames: Q_S plays through G_T's change only at the pixels that are the "
                             "same in every frame of the stack, and sees the target's own pixels "
                             "where anything moves (ktrl.still_gate; false: G_T as learnt)")


@dataclasses.dataclass(frozen=True)
class FinetuneConfig:
    """The finetune_* stages: learning the target task from Q_S∘C, and the baselines."""

    total_steps: int = field("agent steps of every arm (the same budget for all); at most the "
                             "10,000,000 seeds of a range (ktrl.seeds)", ge=1, le=10_000_000)
    eps_start: float = field("exploration epsilon of the pretrained arms at step 0 (scratch uses "
                             "source's schedule)", ge=0.0, le=1.0)
    lr_scale: float = field("the pretrained arms learn at the source's learning rate times this "
                            "(scratch at the source's)", gt=0.0, le=1.0)
    threshold: float | None = field("mean score of the last 20 games that counts as learned; null: "
                                    "env.game's own (ktrl.games)")
    stop_after_games: int = field("0: every arm plays its whole budget; N > 0: an arm stops once the mean "
                                  "of its last 20 games has held the threshold for N games in a row", ge=0)
    curve_every: int = field("agent steps between learning-curve points", ge=1)
    checkpoint_seconds: float = field("wall seconds between checkpoints", gt=0.0)


@dataclasses.dataclass(frozen=True)
class ReportConfig:
    """Stage report: the figures, the tables and the GIF of the transferred agent."""

    movie_steps: int = field("agent steps of the GIF of Q_S∘G_T playing the target task (0: none; "
                             "frame tasks only)", ge=0)


@dataclasses.dataclass(frozen=True)
class Params:
    """Every key of params.yaml."""

    seed: int = field("seed of python, numpy, torch and the environments", ge=0)
    device: Literal["auto", "cpu", "cuda"] = field("torch device; auto takes CUDA when present")
    lambda_cyc: float = field("weight of the cycle-consistency loss", ge=0.0)
    lambda_q: float = field("weight of the Q-loss", ge=0.0)
    lambda_m: float = field("weight of the model loss", ge=0.0)
    env: EnvConfig = field("the game and its preprocessing")
    source: SourceConfig = field("stage train_source")
    memory: MemoryConfig = field("the collect_*_memory stages")
    target: TargetConfig = field("the target task")
    env_model: EnvModelConfig = field("stage train_env_model")
    correspondence: CorrespondenceConfig = field("stage learn_correspondence")
    evaluate: EvaluateConfig = field("stage evaluate")
    finetune: FinetuneConfig = field("the finetune_* stages")
    report: ReportConfig = field("stage report")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_value(tp: Any, value: Any, where: str, meta: dict[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return parse(tp, value, where)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(f"{where}: must be one of {', '.join(map(str, choices))}, got {value!r}")
        return value
    if origin is tuple:
        kinds = typing.get_args(tp)
        if not isinstance(value, (list, tuple)) or len(value) != len(kinds):
            raise ConfigError(f"{where}: must be a list of {len(kinds)} values, got {value!r}")
        return tuple(_check_value(k, v, f"{where}: item {i}", meta)
                     for i, (k, v) in enumerate(zip(kinds, value, strict=True)))
    if origin in (typing.Union, types.UnionType):
        kinds = [k for k in typing.get_args(tp) if k is not type(None)]
        if len(kinds) != 1 or len(typing.get_args(tp)) != 2:
            raise TypeError(f"unsupported config type at {where}")
        return None if value is None else _check_value(kinds[0], value, where, meta)  # X | None
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: must be an integer, got {value!r}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: must be finite, got {value!r}")
    elif tp is str:
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{where}: must be a non-empty string, got {value!r}")
        return value
    else:
        raise TypeError(f"unsupported config type {_type_name(tp)} at {where}")
    for key, ok, word in (("gt", lambda v, b: v > b, ">"), ("ge", lambda v, b: v >= b, ">="),
                          ("lt", lambda v, b: v < b, "<"), ("le", lambda v, b: v <= b, "<=")):
        bound = meta.get(key)
        if bound is not None and not ok(value, bound):
            raise ConfigError(f"{where}: must be {word} {bound}, got {value!r}")
    return value


def _join(where: str, name: str) -> str:
    return f"{where}{name}" if where.endswith(" ") else f"{where}.{name}"


def parse(cls: type[T], data: Any, where: str) -> T:
    """Build the frozen dataclass `cls` from a mapping, refusing anything that does not fit."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{_join(where, unknown[0])}: unknown key (known: {', '.join(fields)})")
    values = {}
    for name, f in fields.items():
        if name not in data:
            raise ConfigError(f"{_join(where, name)}: missing key ({f.metadata.get('doc', '')})")
        values[name] = _check_value(hints[name], data[name], _join(where, name), dict(f.metadata))
    return cls(**values)


def lookup(data: Any, dotted: str) -> Any:
    """The value at a dotted key (`correspondence.steps`) of a params mapping; KeyError if absent."""
    node = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(dotted)
        node = node[part]
    return node


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file, with a one-line error for a missing or malformed file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: file not found")
    try:
        return yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        reason = getattr(e, "problem", None) or str(e).strip().splitlines()[0]
        raise ConfigError(f"{p}: not valid YAML{line}: {reason}") from None


def section_dict(cfg: Any) -> dict[str, Any]:
    """A config as plain data, for hashing and for recording in artifacts."""
    return dataclasses.asdict(cfg)
