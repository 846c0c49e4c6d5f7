"""Vector states: a gymnasium classic-control id (CartPole-v1) gives (d,) float32 states, MLPs and
seeded linear maps of the state."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import torch

from ktrl.config import ConfigError
from ktrl.formats.base import ModelFiles, PictureLayout, StateFormat
from ktrl.formats.vectors.env_model import FORMAT as ENV_MODEL_FORMAT
from ktrl.formats.vectors.env_model import VectorEnvModel, train_vector_env_model
from ktrl.formats.vectors.envs import TRANSFORMS, ClassicEnvs, VectorMap
from ktrl.formats.vectors.figures import composite_map, heatmap, mapping_sample
from ktrl.formats.vectors.networks import GENERATORS, MLPDiscriminator, MLPQNetwork, build_generator
from ktrl.images import frames_grid
from ktrl.imports import is_import_path

# Keys of params.yaml that act on frames only, and why a vector state refuses each.
FRAME_ONLY = {
    "cycle_change_weight": (0.0, "weights the pixels that move within a frame stack; vector states have "
                                 "none (use 0)"),
    "cycle_quantize": (False, "rounds to the grey levels of a frame; vector states have none (use false)"),
    "framewise": (False, "maps the frames of a stack; vector states have none (use false)"),
}


class Vectors(StateFormat):
    name = "vectors"
    kind_words = "vector states"
    game_example = "a gymnasium id such as CartPole-v1"
    transforms = TRANSFORMS
    generators = GENERATORS
    files = ModelFiles(q=("ktrl.mlp_qnetwork/1", MLPQNetwork), env_model=(ENV_MODEL_FORMAT, VectorEnvModel))
    layout = PictureLayout(48, ("true change", "F_S's change"), (), 1)

    def canonical(self, game):
        if not re.search(r"-v\d+$", game) or game.startswith("ALE/"):
            return None
        try:
            gym.spec(game)
        except gym.error.Error:
            return None
        return game

    def check_params(self, params, where):
        for key, (off, why) in FRAME_ONLY.items():
            if getattr(params.correspondence, key) != off:
                raise ConfigError(f"{where}correspondence.{key}: {why}")
        if params.source.algo != "pqn":
            raise ConfigError(f"{where}source.algo: {params.source.algo!r} replays frame stacks; "
                              "vector states learn with pqn")

    def open_envs(self, env_cfg, num_envs, seed, target=None):
        if target is None:
            return ClassicEnvs(env_cfg.game, num_envs, seed)
        return ClassicEnvs(env_cfg.game, num_envs, seed, target.transform, target.map_seed, target.env)

    def state_schema(self, attrs):
        dim = attrs.get("obs_dim")
        if not isinstance(dim, int):
            raise ValueError(f"vector states need an integer 'obs_dim', got {dim!r}")
        return np.dtype(np.float32), (dim,)

    def memory_attrs(self, envs):
        return {"state_format": self.name, "obs_dim": envs.dim, "map_seed": envs.map_seed,
                "target_map": envs.map.attrs()}

    def target_expect(self, target):
        return {**super().target_expect(target), "map_seed": target.map_seed}

    def encode(self, states):
        return states.float().cpu().numpy()

    def q_network(self, n_actions, obs_shape, cfg):
        return MLPQNetwork(n_actions, obs_shape[0], cfg.mlp_hidden, cfg.layer_norm)

    def generator(self, cfg, obs_shape):
        return build_generator(cfg.generator, obs_shape[0], cfg.hidden, cfg.filters, cfg.blocks)

    def build_generator(self, kind, **arch):
        return build_generator(kind, **arch)

    def discriminator(self, cfg, obs_shape):
        return MLPDiscriminator(obs_shape[0], cfg.disc_hidden)

    def prepare_generators(self, g_s, g_t, mem_s, mem_t):
        g_s.fit_scales(mem_s.obs, mem_t.obs)
        g_t.fit_scales(mem_t.obs, mem_s.obs)

    def env_model(self, n_actions, obs_shape, cfg):
        return VectorEnvModel(n_actions, obs_shape[0], cfg.hidden)

    def train_env_model(self, data, split, n_actions, cfg, device, rng, ckpt=None):
        return train_vector_env_model(data, split, n_actions, cfg, device, rng, ckpt)

    def env_model_picture(self, model, data, idx, device):
        """One row per dimension: the real change s_t+1 - s_t over F_S's predicted change, each
        on its own scale (black lowest, white highest), one column per transition."""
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

    def unknown_transform(self, spec):
        """A seeded map in `transforms`, or one defined outside the project (an import path)."""
        return None if spec in self.transforms or is_import_path(spec) else spec

    def mapping_picture(self, mem_t, attrs_t, device):
        """G_T composed with the target map, fitted linearly; for a map with no matrix (defined
        outside the project), G_T alone, fitted linearly in the target's coordinates."""
        sample = mapping_sample(mem_t.obs)
        known = "matrix" in attrs_t["target_map"]
        target_map = VectorMap.from_attrs(attrs_t["target_map"]) if known else VectorMap(
            np.eye(mem_t.obs.shape[1]), np.zeros(mem_t.obs.shape[1]))
        return lambda g_t: heatmap(composite_map(g_t, sample, target_map, device)[0])

    def mapping_metrics(self, g_t, mem_t, attrs_t, device):
        if "matrix" not in attrs_t["target_map"]:
            return {}  # nothing to compare G_T with
        m, c, rms = composite_map(g_t, mapping_sample(mem_t.obs), VectorMap.from_attrs(attrs_t["target_map"]),
                                  device)
        return {"composite_max_abs_error": round(float(np.abs(m - np.eye(len(m))).max()), 4),
                "composite_offset_max_abs": round(float(np.abs(c).max()), 4),
                "composite_rms_residual": round(rms, 4)}


VECTORS = Vectors()
