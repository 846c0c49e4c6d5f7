"""Frames: an ALE game id (pong) gives (4,84,84) uint8 frame stacks, CNNs and frame transforms."""

from __future__ import annotations

import dataclasses
import difflib

import numpy as np
import torch

from ktrl.formats.base import ModelFiles, PictureLayout, StateFormat
from ktrl.formats.frames.env_model import FORMAT as ENV_MODEL_FORMAT
from ktrl.formats.frames.env_model import EnvModel, train_env_model
from ktrl.formats.frames.envs import AtariEnvs, ale_games, ale_name, start_seeds, target_game
from ktrl.formats.frames.figures import frames_strip, structured_figure, structured_metrics
from ktrl.formats.frames.frame_cache import FrameCache, single_frame_map
from ktrl.formats.frames.generators import (
    GENERATORS,
    PatchDiscriminator,
    build_generator,
    init_weights,
    rotation_of,
    set_fp32_output,
    structured_alone,
)
from ktrl.formats.frames.networks import QNetwork
from ktrl.formats.frames.transforms import (
    TRANSFORMS,
    FrameTransform,
    apply_transform,
    inverse_transform,
    unknown_part,
)
from ktrl.images import frames_grid
from ktrl.unit_range import to_unit


class Frames(StateFormat):
    name = "frames"
    kind_words = "frames"
    game_example = "an ALE ROM id such as pong"
    transforms = TRANSFORMS
    generators = GENERATORS
    files = ModelFiles(q=("ktrl.qnetwork/1", QNetwork), env_model=(ENV_MODEL_FORMAT, EnvModel))
    layout = PictureLayout(6, ("s_t", "true s_t+1", "F_S(s_t, a_t)", "|error| x4"), ("target s", "G_T(s)"), 3)
    pictured = True

    def canonical(self, game):
        ale = ale_name(game)
        return ale if ale in ale_games() else None

    def suggestions(self, game):
        return difflib.get_close_matches(ale_name(game), sorted(ale_games()), n=3)

    def unknown_transform(self, spec):
        """Any composition of the parts in `transforms` applies (rot90+invert)."""
        return unknown_part(spec)

    def open_envs(self, env_cfg, num_envs, seed, target=None):
        if target is None:
            return AtariEnvs(env_cfg, num_envs, seed)
        game = target_game(env_cfg.game, target.env)
        return AtariEnvs(dataclasses.replace(env_cfg, game=game), num_envs, seed, FrameTransform.of(target))

    def start_seeds(self, env_cfg, seed, target=None):
        game = env_cfg.game if target is None else target_game(env_cfg.game, target.env)
        return start_seeds(dataclasses.replace(env_cfg, game=game), seed)

    def memory_attrs(self, envs):
        params = envs.transform.params()
        return {"state_format": self.name, **({"transform_params": params} if params else {})}

    def target_expect(self, target):
        params = FrameTransform.of(target).params()
        return {**super().target_expect(target), **({"transform_params": params} if params else {})}

    def state_schema(self, attrs):
        return np.dtype(np.uint8), (4, 84, 84)

    def encode(self, states):
        # Exact for the rotation generator, whose eval-mode output is the nearest input pixel.
        return (states.clamp(0.0, 1.0) * 255.0).round().to(torch.uint8).cpu().numpy()

    def q_network(self, n_actions, obs_shape, cfg):
        return QNetwork(n_actions, cfg.width, cfg.layer_norm, norm=cfg.conv_norm, init=cfg.init)

    def generator(self, cfg, obs_shape):
        return build_generator(cfg.generator, cfg.filters, cfg.blocks, downsampling=cfg.downsampling,
                               framewise=cfg.framewise)

    def build_generator(self, kind, **arch):
        return build_generator(kind, **arch)

    def discriminator(self, cfg, obs_shape):
        d = PatchDiscriminator(4, cfg.disc_filters, cfg.disc_layers)
        init_weights(d)
        return d

    def angle_layer(self, g):
        return rotation_of(g)

    def searching(self, generators):
        return structured_alone(generators)

    def fp32_output(self, env_model):
        return set_fp32_output(env_model)

    def undo_target(self, states, transform):
        return apply_transform(states, inverse_transform(transform))

    def stream_map(self, g_t, device):
        """A generator that maps each frame alone maps only the newest frame of each step's stack
        (`FrameCache`); any other maps the whole stack."""
        frame_map = single_frame_map(g_t)
        if frame_map is None:
            return super().stream_map(g_t, device)
        return FrameCache(frame_map, device)

    def env_model(self, n_actions, obs_shape, cfg):
        return EnvModel(n_actions, cfg.filters, cfg.blocks, dead_zone=cfg.dead_zone)

    def train_env_model(self, data, split, n_actions, cfg, device, rng, ckpt=None):
        return train_env_model(data, split, n_actions, cfg, device, rng, ckpt)

    def env_model_picture(self, model, data, idx, device):
        """Rows: the newest frame of s_t, of the real s_t+1, of F_S's prediction, and the absolute
        difference of the last two, 4x brighter and inverted (white: no error)."""
        with torch.no_grad():
            pred = model.new_frame(torch.from_numpy(data.obs[idx]).to(device),
                                   torch.from_numpy(data.action[idx]).to(device))
        true = data.next_obs[idx][:, -1]
        pred = (pred[:, 0].float().cpu().numpy() * 255).round().astype(np.uint8)
        error = np.abs(pred.astype(np.int16) - true.astype(np.int16))
        return frames_grid([data.obs[idx][:, -1], true, pred,
                            (255 - np.minimum(255, 4 * error)).astype(np.uint8)])

    def state_picture(self, state):
        """The newest frame of a stack; a generator's float output in [0, 1] rounded to grey levels."""
        frame = state[-1]
        if isinstance(frame, torch.Tensor):
            return (frame.float().clamp(0, 1) * 255).round().byte().cpu().numpy()
        return np.asarray(frame)

    def mapping_metrics(self, g_t, mem_t, attrs_t, device):
        """The learned affine matrix and grey-level map, if G_T has them; and, where the target
        transform has an exact inverse, how far G_T of target frames is from that inverse (grey
        levels, 0-255). The truth is read from M_T's attributes for these figures only."""
        return structured_metrics(g_t, mem_t.obs[np.linspace(0, len(mem_t.action) - 1, 64).astype(int)],
                                  attrs_t.get("transform"), device)

    def mapping_figure(self, plt, metrics, target, title):
        return structured_figure(plt, metrics, FrameTransform.of(target), title)

    def mapping_picture(self, mem_t, attrs_t, device):
        frames = to_unit(torch.from_numpy(mem_t.obs[np.linspace(0, len(mem_t.action) - 1, 4).astype(int)]))
        return lambda g_t: frames_strip(g_t, frames.to(device))


FRAMES = Frames()
