"""The state format as a plug-in: everything in the pipeline that depends on what a state is.

A format is one folder under `formats/` with a `format.py` defining a `StateFormat`; the registry
(`formats/registry.py`) is the one module that names the formats. The stages, the losses, the
correspondence learner, PQN, the memories and the evaluation ask the format of `env.game` for
environments, networks, model files and pictures, and know nothing of which formats exist.
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.config import CorrespondenceConfig, EnvConfig, EnvModelConfig, Params, SourceConfig, TargetConfig
from ktrl.envs import Envs
from ktrl.errors import KtError
from ktrl.play import Transitions
from ktrl.unit_range import to_unit


class SearchedLayer:
    """A generator layer of a few parameters (`searched`: one tensor) that the correspondence learner
    starts at the best of some candidates scored on the data, then refines by gradient with
    correspondence.rotation_lr. `search_stages(offset, count)` gives the stages of the search, in
    order: each takes the current value and returns the candidates to score; `offset` in [0, 1) is
    drawn once per search, `count` is correspondence.angle_candidates."""

    # Scored for G_T on L_M relative to how much its output changes (`relative_model_loss`) plus
    # the distance of its mean frame to the source's, for a layer that can crop, zoom, shift or
    # flatten the picture; else on L_M itself.
    relative_search: bool = False
    # > 0: a stage's candidates are first ranked by the mean frame's distance alone (one mapped
    # image a candidate), and only the best `shortlist` of each group (`shortlist_group`) are scored
    # in full.
    shortlist: int = 0

    def shortlist_group(self, value: torch.Tensor) -> Hashable:
        """The group of a candidate whose best few are scored in full (with `shortlist`)."""
        return None

    @property
    def searched(self) -> nn.Parameter:
        raise NotImplementedError

    def search_stages(self, offset: float, count: int) -> list[Callable[[torch.Tensor], list[torch.Tensor]]]:
        raise NotImplementedError

    def coarse_candidates(self) -> list[torch.Tensor]:
        """A few values that, in a generator of several searched layers, are first scored in every
        combination with the other layers' (none: the layer joins only the per-layer stages)."""
        return []


class ModelFiles(NamedTuple):
    """The file format of each model a format trains, and the class that file rebuilds."""

    q: tuple[str, type[nn.Module]]  # Q_S
    env_model: tuple[str, type[nn.Module]]  # F_S


class PictureLayout(NamedTuple):
    """How a format's pictures are laid out."""

    transitions: int  # transitions shown in the environment model's picture
    env_model_rows: tuple[str, ...]  # the rows of `env_model_picture`, top to bottom
    mapping_rows: tuple[str, ...]  # the rows of `mapping_picture`
    mapping_scale: int  # its upscaling in the saved PNG (a labelled picture is drawn at full size)


class StateFormat(ABC):
    """What a state format provides."""

    name: str  # as recorded in a memory's attributes (state_format)
    kind_words: str  # how an error message names its states ("frames", "vector states")
    game_example: str  # for an error on an unknown game ("an ALE ROM id such as pong")
    transforms: tuple[str, ...]  # the values of target.transform (frames: its parts), "identity" first
    generators: tuple[str, ...]  # the values of correspondence.generator
    files: ModelFiles
    layout: PictureLayout
    pictured: bool = False  # whether one state is a picture (`state_picture`), as for a movie

    # --- games and params ---
    @abstractmethod
    def canonical(self, game: str) -> str | None:
        """`game` in the one spelling the stages use, if it names a task of this format, else None."""
        ...

    def suggestions(self, game: str) -> list[str]:
        """Games of this format close to an unknown `game`, for its error message."""
        return []

    def unknown_transform(self, spec: str) -> str | None:
        """The part of target.transform `spec` that does not apply to this format, or None."""
        return None if spec in self.transforms else spec

    def check_params(self, params: Params, where: str) -> None:
        """Refuse, with a ConfigError naming the key, a param that does not apply to this format
        (target.transform and correspondence.generator are checked by the registry)."""
        return None

    # --- environments and memories ---
    @abstractmethod
    def open_envs(self, env_cfg: EnvConfig, num_envs: int, seed: int,
                  target: TargetConfig | None = None) -> Envs:
        """The source task (target None) or the target task, as N environments."""
        ...

    def start_seeds(self, env_cfg: EnvConfig, seed: int, target: TargetConfig | None = None) -> list[int]:
        """One seed from `seed` on for each start a game of the task can have, where they are few."""
        raise KtError(f"correspondence.eval_starts: the {self.name} format's games have no finite set "
                      "of starts")

    @abstractmethod
    def state_schema(self, attrs: dict[str, Any]) -> tuple[np.dtype, tuple[int, ...]]:
        """dtype and shape of one state of a memory with these attributes."""
        ...

    def memory_attrs(self, envs: Any) -> dict[str, Any]:
        """What a memory records about its states, beside the common attributes."""
        return {"state_format": self.name}

    def target_expect(self, target: TargetConfig) -> dict[str, Any]:
        """Attributes the target memory must have for `target`."""
        return {"state_format": self.name, "transform": target.transform,
                **({"target_env": target.env} if target.env else {})}

    @abstractmethod
    def encode(self, states: torch.Tensor) -> np.ndarray:
        """Model-space states (a generator's output) -> observations as the environments give them."""
        ...

    # --- networks ---
    @abstractmethod
    def q_network(self, n_actions: int, obs_shape: tuple[int, ...], cfg: SourceConfig) -> nn.Module:
        ...

    @abstractmethod
    def generator(self, cfg: CorrespondenceConfig, obs_shape: tuple[int, ...]) -> nn.Module:
        """A fresh generator of kind cfg.generator, its constructor arguments in `.arch`."""
        ...

    @abstractmethod
    def build_generator(self, kind: str, **arch: Any) -> nn.Module:
        """The generator a G_T file's recorded `arch` describes (kind one of `generators`)."""
        ...

    @abstractmethod
    def discriminator(self, cfg: CorrespondenceConfig, obs_shape: tuple[int, ...]) -> nn.Module:
        ...

    def prepare_generators(self, g_s: nn.Module, g_t: nn.Module, mem_s: Transitions,
                           mem_t: Transitions) -> None:
        """Set whatever the generators take from the memories before learning: nothing here."""
        return None

    def angle_layer(self, g: nn.Module) -> Any | None:
        """A generator's rotation layer (with `.angle` in radians and `.degrees`), if it has one:
        its angle is logged as the learner runs."""
        return None

    def search_layers(self, g: nn.Module) -> list[SearchedLayer]:
        """A generator's searched layers, in the order the search visits them."""
        return [m for m in g.modules() if isinstance(m, SearchedLayer)]

    def searching(self, generators: list[nn.Module]) -> contextlib.AbstractContextManager[None]:
        """Within: the generators as the search of their layers scores them."""
        return contextlib.nullcontext()

    def fp32_output(self, env_model: nn.Module) -> nn.Module:
        """F_S with its output layer in fp32 under bf16 autocast, where that differs."""
        return env_model

    def undo_target(self, states: np.ndarray, transform: str) -> np.ndarray:
        """Target states with the target transform undone exactly (a perfect G_T, for a diagnosis
        only); a one-line error where the format knows no exact inverse of `transform`."""
        raise KtError(f"target.transform: {self.kind_words} know no exact inverse of {transform!r}")

    def stream_map(self, g_t: nn.Module, device: torch.device) -> Callable[[np.ndarray], torch.Tensor]:
        """obs -> G_T(obs) for consecutive steps of the same environments (one call per step)."""
        def mapped(obs: np.ndarray) -> torch.Tensor:
            return g_t(to_unit(torch.from_numpy(obs).to(device)))

        return mapped

    # --- the environment model ---
    @abstractmethod
    def env_model(self, n_actions: int, obs_shape: tuple[int, ...], cfg: EnvModelConfig) -> nn.Module:
        """A fresh F_S (untrained), as `train_env_model` starts it."""
        ...

    @abstractmethod
    def train_env_model(self, data: Transitions, split: tuple[np.ndarray, np.ndarray], n_actions: int,
                        cfg: EnvModelConfig, device: torch.device, rng: np.random.Generator,
                        ckpt: Checkpointer | None = None) -> tuple[nn.Module, dict[str, Any]]:
        """F_S fitted on the training rows of M_S (split = training rows, held-out rows; batches
        drawn from `rng`), and its metrics (val_l1 beside copy_baseline_val_l1 and more)."""
        ...

    # --- pictures ---
    @abstractmethod
    def env_model_picture(self, model: nn.Module, data: Transitions, idx: np.ndarray,
                          device: torch.device) -> np.ndarray:
        """A uint8 image of F_S's predictions beside the real next states on `idx`."""
        ...

    @abstractmethod
    def mapping_picture(self, mem_t: Transitions, attrs_t: dict[str, Any],
                        device: torch.device) -> Callable[[nn.Module], np.ndarray]:
        """A function G_T -> uint8 image of what G_T does to target states."""
        ...

    def state_picture(self, state: np.ndarray | torch.Tensor) -> np.ndarray:
        """One state as a uint8 picture (H,W), where `pictured`."""
        raise NotImplementedError(f"{self.kind_words} are not pictures")

    def mapping_figure(self, plt: Any, metrics: dict[str, Any], target: TargetConfig,
                       title: str) -> Any | None:
        """A matplotlib figure of what G_T learned (from its correspondence.json `metrics`) beside
        what would undo `target` exactly, or None (the report draws it)."""
        return None

    def mapping_metrics(self, g_t: nn.Module, mem_t: Transitions, attrs_t: dict[str, Any],
                        device: torch.device) -> dict[str, Any]:
        """Figures of the learned G_T for correspondence.json beyond the rewards and losses."""
        return {}
