"""The state format as a plug-in: everything in the pipeline that depends on what a state is.

Two formats, chosen by `env.game` alone:
    frames   an ALE game id (pong): (4,84,84) uint8 frame stacks, CNNs, frame transforms
    vectors  a gymnasium classic-control id (CartPole-v1): (d,) float32 states, MLPs, vector maps

Stages and learners ask the format for environments, networks and pictures; the losses, the
correspondence learner, PQN, the memories and the evaluation are shared by both formats.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.config import (
    CorrespondenceConfig,
    EnvConfig,
    EnvModelConfig,
    SourceConfig,
    TargetConfig,
    canonical_game,
    is_vector_game,
)
from ktrl.envs import Envs
from ktrl.errors import KtError
from ktrl.play import Transitions


class StateFormat(ABC):
    """What a state format provides; `Frames` and `Vectors` are the two."""

    name: str
    picture_transitions: int  # transitions shown in the environment model's picture
    env_model_rows: tuple[str, ...]  # the rows of `env_model_picture`, top to bottom
    mapping_rows: tuple[str, ...]  # the rows of `mapping_picture`
    mapping_scale: int  # its upscaling in the saved PNG (a labelled picture is drawn at full size)

    @abstractmethod
    def open_envs(self, env_cfg: EnvConfig, num_envs: int, seed: int,
                  target: TargetConfig | None = None) -> Envs:
        """The source task (target None) or the target task, as N environments."""
        ...

    @abstractmethod
    def q_network(self, n_actions: int, obs_shape: tuple[int, ...], cfg: SourceConfig) -> nn.Module:
        ...

    @abstractmethod
    def generator(self, cfg: CorrespondenceConfig, obs_shape: tuple[int, ...]) -> nn.Module:
        ...

    @abstractmethod
    def discriminator(self, cfg: CorrespondenceConfig, obs_shape: tuple[int, ...]) -> nn.Module:
        ...

    @abstractmethod
    def encode(self, states: torch.Tensor) -> np.ndarray:
        """Model-space states (a generator's output) -> observations as the environments give them."""
        ...

    def memory_attrs(self, envs: Any) -> dict[str, Any]:
        """What a memory records about its states, beside the common attributes."""
        return {"state_format": self.name}

    def target_expect(self, target: TargetConfig) -> dict[str, Any]:
        """Attributes the target memory must have for `target`."""
        return {"state_format": self.name, "transform": target.transform}

    @abstractmethod
    def train_env_model(self, data: Transitions, n_actions: int, cfg: EnvModelConfig,
                        device: torch.device, seed: int, ckpt: Checkpointer | None = None
                        ) -> tuple[nn.Module, dict[str, Any]]:
        """F_S fitted on M_S, and its metrics (val_l1 beside copy_baseline_val_l1 and more)."""
        ...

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

    def mapping_metrics(self, g_t: nn.Module, mem_t: Transitions, attrs_t: dict[str, Any],
                        device: torch.device) -> dict[str, Any]:
        """Figures of the learned G_T for correspondence.json beyond the rewards and losses."""
        return {}

    def prepare_generators(self, g_s: nn.Module, g_t: nn.Module, mem_s: Transitions,
                           mem_t: Transitions) -> None:
        """Set whatever the generators take from the memories before learning: nothing here."""
        return None


class Frames(StateFormat):
    name = "frames"
    picture_transitions = 6
    env_model_rows = ("s_t", "true s_t+1", "F_S(s_t, a_t)", "|error| x4")
    mapping_rows = ("target s", "G_T(s)")
    mapping_scale = 3

    def open_envs(self, env_cfg, num_envs, seed, target=None):
        from ktrl.envs import AtariEnvs

        return AtariEnvs(env_cfg, num_envs, seed, target.transform if target else "identity")

    def q_network(self, n_actions, obs_shape, cfg):
        from ktrl.networks import QNetwork

        return QNetwork(n_actions, cfg.width, cfg.layer_norm)

    def generator(self, cfg, obs_shape):
        from ktrl.correspondence import build_generator

        return build_generator(cfg.generator, cfg.filters, cfg.blocks, downsampling=cfg.downsampling,
                               framewise=cfg.framewise)

    def discriminator(self, cfg, obs_shape):
        from ktrl.gan_networks import PatchDiscriminator, init_weights

        d = PatchDiscriminator(4, cfg.disc_filters, cfg.disc_layers)
        init_weights(d)
        return d

    def encode(self, states):
        # Exact for the rotation generator, whose eval-mode output is the nearest input pixel.
        return (states.clamp(0.0, 1.0) * 255.0).round().to(torch.uint8).cpu().numpy()

    def train_env_model(self, data, n_actions, cfg, device, seed, ckpt=None):
        from ktrl.env_model import EnvModelSettings, train_env_model

        settings = EnvModelSettings(cfg.filters, cfg.blocks, cfg.epochs, cfg.batch_size, cfg.lr,
                                    cfg.val_fraction, cfg.change_weight, cfg.dead_zone, cfg.bf16)
        return train_env_model(data, n_actions, settings, device, seed, ckpt)

    def env_model_picture(self, model, data, idx, device):
        """Rows: the newest frame of s_t, of the real s_t+1, of F_S's prediction, and the absolute
        difference of the last two, 4x brighter and inverted (white: no error)."""
        from ktrl.images import frames_grid

        with torch.no_grad():
            pred = model.new_frame(torch.from_numpy(data.obs[idx]).to(device),
                                   torch.from_numpy(data.action[idx]).to(device))
        true = data.next_obs[idx][:, -1]
        pred = (pred[:, 0].float().cpu().numpy() * 255).round().astype(np.uint8)
        error = np.abs(pred.astype(np.int16) - true.astype(np.int16))
        return frames_grid([data.obs[idx][:, -1], true, pred,
                            (255 - np.minimum(255, 4 * error)).astype(np.uint8)])

    def mapping_picture(self, mem_t, attrs_t, device):
        from ktrl.correspondence import frames_strip
        from ktrl.networks import to_unit

        frames = to_unit(torch.from_numpy(mem_t.obs[np.linspace(0, len(mem_t.action) - 1, 4).astype(int)]))
        return lambda g_t: frames_strip(g_t, frames.to(device))


class Vectors(StateFormat):
    name = "vectors"
    picture_transitions = 48
    env_model_rows = ("true change", "F_S's change")
    mapping_rows = ()
    mapping_scale = 1

    def open_envs(self, env_cfg, num_envs, seed, target=None):
        from ktrl.vector_envs import ClassicEnvs

        if target is None:
            return ClassicEnvs(env_cfg.game, num_envs, seed)
        return ClassicEnvs(env_cfg.game, num_envs, seed, target.transform, target.map_seed)

    def q_network(self, n_actions, obs_shape, cfg):
        from ktrl.vector_networks import MLPQNetwork

        return MLPQNetwork(n_actions, obs_shape[0], cfg.mlp_hidden, cfg.layer_norm)

    def generator(self, cfg, obs_shape):
        from ktrl.correspondence import build_generator

        return build_generator(cfg.generator, cfg.filters, cfg.blocks, dim=obs_shape[0], hidden=cfg.hidden)

    def discriminator(self, cfg, obs_shape):
        from ktrl.vector_networks import MLPDiscriminator

        return MLPDiscriminator(obs_shape[0], cfg.disc_hidden)

    def encode(self, states):
        return states.float().cpu().numpy()

    def memory_attrs(self, envs):
        return {"state_format": self.name, "obs_dim": envs.dim, "map_seed": envs.map_seed,
                "target_map": envs.map.attrs()}

    def target_expect(self, target):
        return {**super().target_expect(target), "map_seed": target.map_seed}

    def train_env_model(self, data, n_actions, cfg, device, seed, ckpt=None):
        from ktrl.env_model import EnvModelSettings
        from ktrl.vector_env_model import train_vector_env_model

        settings = EnvModelSettings(cfg.filters, cfg.blocks, cfg.epochs, cfg.batch_size, cfg.lr,
                                    cfg.val_fraction, cfg.change_weight, cfg.dead_zone, False)
        return train_vector_env_model(data, n_actions, settings, cfg.hidden, device, seed, ckpt)

    def env_model_picture(self, model, data, idx, device):
        """One row per dimension: the real change s_t+1 - s_t over F_S's predicted change, each
        on its own scale (black lowest, white highest), one column per transition."""
        from ktrl.images import frames_grid

        with torch.no_grad():
            pred = model(torch.from_numpy(data.obs[idx]).to(device),
                         torch.from_numpy(data.action[idx]).to(device)).cpu().numpy()
        real, pred = data.next_obs[idx] - data.obs[idx], pred - data.obs[idx]
        lo, hi = real.min(0), real.max(0)
        scale = np.where(hi > lo, hi - lo, 1.0)

        def gray(x: np.ndarray) -> np.ndarray:
            g = np.round(np.clip((x - lo) / scale, 0, 1) * 255).astype(np.uint8)  # (n, d)
            return np.kron(g.T, np.ones((8, 8), np.uint8))[None]  # one (8d, 8n) image

        return frames_grid([gray(real), gray(pred)])

    def prepare_generators(self, g_s, g_t, mem_s, mem_t):
        g_s.fit_scales(mem_s.obs, mem_t.obs)
        g_t.fit_scales(mem_t.obs, mem_s.obs)

    def mapping_picture(self, mem_t, attrs_t, device):
        from ktrl.vector_envs import VectorMap
        from ktrl.vector_figures import composite_map, heatmap, mapping_sample

        sample, target_map = mapping_sample(mem_t.obs), VectorMap.from_attrs(attrs_t["target_map"])
        return lambda g_t: heatmap(composite_map(g_t, sample, target_map, device)[0])

    def mapping_metrics(self, g_t, mem_t, attrs_t, device):
        from ktrl.vector_envs import VectorMap
        from ktrl.vector_figures import composite_map, mapping_sample

        m, c, rms = composite_map(g_t, mapping_sample(mem_t.obs), VectorMap.from_attrs(attrs_t["target_map"]),
                                  device)
        return {"composite_max_abs_error": round(float(np.abs(m - np.eye(len(m))).max()), 4),
                "composite_offset_max_abs": round(float(np.abs(c).max()), 4),
                "composite_rms_residual": round(rms, 4)}


FRAMES, VECTORS = Frames(), Vectors()


def state_format(env_cfg: EnvConfig) -> StateFormat:
    """The format of `env.game`'s states."""
    return VECTORS if is_vector_game(env_cfg.game) else FRAMES


def format_named(name: str) -> StateFormat:
    return {"frames": FRAMES, "vectors": VECTORS}[name]


def check_model_fits(path: str, model: nn.Module, meta: dict[str, Any], env_cfg: EnvConfig) -> nn.Module:
    """Refuse a Q_S or F_S file made for another game, action count or state shape than env.game's,
    with one line naming the file, what it holds and what the params ask for."""
    trained = meta.get("game")
    if trained is not None:
        try:
            trained = canonical_game(str(trained))
        except KtError:
            pass
        if trained != env_cfg.game:
            raise KtError(f"{path}: made for env.game {meta['game']!r}, the params have {env_cfg.game!r}")
    with state_format(env_cfg).open_envs(env_cfg, 1, 0) as envs:
        n_actions, obs_shape = envs.n_actions, tuple(envs.obs_shape)
    arch = getattr(model, "arch", {})
    if arch.get("n_actions") is not None and arch["n_actions"] != n_actions:
        raise KtError(f"{path}: has {arch['n_actions']} actions, env.game {env_cfg.game!r} has {n_actions}")
    size = arch.get("in_channels", arch.get("dim"))
    if size is not None and size != obs_shape[0]:
        raise KtError(f"{path}: takes states of size {size} in their first axis, env.game "
                      f"{env_cfg.game!r} gives states of shape {obs_shape}")
    return model
