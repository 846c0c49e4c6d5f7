"""Throughput benchmark: `python -m ktrl.benchmark [--params params.yaml] [--seconds 20] [--out FILE]`.

Prints, for the params' environment and networks, the environment-only ceiling (random actions,
no network), the agent steps/s of each learning algorithm while it learns (PQN's as a fraction of
that ceiling, with the share of its time in each phase of the loop), in one run, and the
updates/s of the correspondence learner for each generator, and the agent steps/s of playing through
G_T with and without FrameCache.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import math
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

import numpy as np
import torch

from ktrl.checkpoint import Checkpointer
from ktrl.config import Params
from ktrl.correspondence import transfer_policy
from ktrl.cyclegan import LossSettings, make_models, make_optimizers, sample_batch, update
from ktrl.dqn import train_dqn
from ktrl.finetune import MappedEnvs
from ktrl.formats.registry import state_format
from ktrl.image_pool import ImagePool
from ktrl.io import atomic_path
from ktrl.params import load_params
from ktrl.play import Transitions
from ktrl.pqn import train_pqn
from ktrl.presets import FRAMEWISE_RESNET, preset_params
from ktrl.q_views import PreciseQ
from ktrl.runtime import bf16_autocast, make_rngs, native_bf16
from ktrl.unit_range import to_unit


def per_second(step: Callable[[], int], seconds: float, warmup: int = 0) -> float:
    """Units per second of `step()` (it returns how many units it did: agent steps, updates) over
    about `seconds`, after `warmup` calls that are not timed."""
    for _ in range(warmup):
        step()
    units, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        units += step()
    return units / (time.perf_counter() - start)


def env_steps_per_second(params: Params, num_envs: int, seconds: float) -> float:
    rng = np.random.default_rng(0)
    with state_format(params.env).open_envs(params.env, num_envs, 0) as envs:
        envs.reset()

        def step() -> int:
            envs.step(rng.integers(0, envs.n_actions, num_envs))
            return num_envs

        return per_second(step, seconds)


@dataclasses.dataclass(frozen=True)
class LearningRate:
    """Agent steps/s while learning, and how the learning loop's time splits between its phases
    (env: the environments' steps, a correspondence's mapping included; act: choosing and
    recording actions; learn: updating Q), over the longest of the runs measured."""

    steps_per_second: float
    shares: dict[str, float]

    def split(self) -> str:
        return ", ".join(f"{name} {share:.0%}" for name, share in self.shares.items())


def learning_steps_per_second(params: Params, algo: str, seconds: float, wrap_envs=None) -> LearningRate:
    """Agent steps/s while learning, over about `seconds` of steady state (set-up excluded);
    `wrap_envs` puts a correspondence between the environments and the agent, as fine-tuning does."""
    cfg = params.source
    if algo == "pqn":
        probe = cfg.pqn.num_envs * cfg.pqn.rollout_steps * 4
        run = dataclasses.replace(cfg, algo="pqn", total_steps=probe, checkpoint_seconds=1e9)
        train = train_pqn
    else:
        probe = 4000
        dqn = dataclasses.replace(cfg.dqn, learning_starts=1)
        run = dataclasses.replace(cfg, algo="dqn", total_steps=probe, checkpoint_seconds=1e9, dqn=dqn)
        train = train_dqn
    with tempfile.TemporaryDirectory() as tmp:
        def timed(steps: int) -> tuple[float, dict[str, float]]:
            start = time.perf_counter()
            ckpt = Checkpointer("bench", {"s": steps, "t": time.time()}, root=tmp)
            result = train(dataclasses.replace(run, total_steps=steps), params.env, 0, make_rngs(0),
                           torch.device("cpu"), ckpt, progress=False, wrap_envs=wrap_envs)
            return time.perf_counter() - start, result.log.phase_seconds

        # Two run lengths, so that the fixed set-up (64 emulators start in about 10 s) cancels out.
        t_short, _ = timed(probe)
        t_long, _ = timed(2 * probe)
        # The difference of two short runs can be near 0 (noise): at most 64 probes more.
        extra = min(64 * probe, max(probe, int(probe * seconds / max(t_long - t_short, 1e-3))))
        t_longer, phases = timed(2 * probe + extra)
        loop = sum(phases.get(name, 0.0) for name in ("env", "act", "learn"))
        shares = {name: phases.get(name, 0.0) / loop for name in ("env", "act", "learn")}
        return LearningRate(extra / (t_longer - t_long), shares)


def update_milliseconds(params: Params, channels_last: bool, bf16: bool, seconds: float) -> float:
    """Milliseconds of one PQN minibatch update alone (forward, backward, Adam) of the params'
    Q-network on random frames, in the given memory layout and precision."""
    cfg = params.source
    fmt = state_format(params.env)
    with fmt.open_envs(params.env, 1, 0) as probe:
        n_actions, shape = probe.n_actions, tuple(probe.obs_shape)
    torch.manual_seed(0)
    net = fmt.q_network(n_actions, shape, cfg)
    if channels_last:
        net = net.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.pqn.lr, eps=1e-5)
    batch = max(1, cfg.pqn.num_envs * cfg.pqn.rollout_steps // cfg.pqn.minibatches)
    frames = len(shape) == 3
    obs = torch.randint(0, 256, (batch, *shape), dtype=torch.uint8) if frames else torch.randn(batch, *shape)
    if channels_last and frames:
        obs = obs.contiguous(memory_format=torch.channels_last)
    actions, returns = torch.randint(0, n_actions, (batch,)), torch.randn(batch)

    def step() -> int:
        with bf16_autocast(obs.device, bf16):
            q = net(obs)
        loss = 0.5 * (q.gather(1, actions[:, None]).squeeze(1) - returns).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return 1

    return 1000.0 / per_second(step, seconds, warmup=3)


def correspondence_steps_per_second(params: Params, generator: str, seconds: float) -> float:
    """Updates/s of the correspondence learner (G and D steps, no evaluation) at the params'
    sizes, on random frames: the cost does not depend on what the frames show."""
    cfg = dataclasses.replace(params.correspondence, generator=generator)
    device = torch.device("cpu")
    rng = np.random.default_rng(0)
    n = 256
    fmt = state_format(params.env)
    with fmt.open_envs(params.env, 1, 0) as envs:
        n_actions, shape, dtype = envs.n_actions, tuple(envs.obs_shape), envs.reset().dtype
    obs = (rng.integers(0, 256, (n, *shape), dtype=np.uint8) if dtype == np.uint8
           else rng.standard_normal((n, *shape)).astype(dtype))
    q_net = fmt.q_network(n_actions, shape, params.source)
    f = fmt.env_model(n_actions, shape, params.env_model)
    q_net, f = q_net.eval().requires_grad_(False), f.eval().requires_grad_(False)
    q_net = PreciseQ(q_net)
    mem = Transitions(obs, rng.integers(0, n_actions, n), np.zeros(n, np.float32), obs, np.zeros(n, bool),
                      np.zeros(n, bool))
    models = make_models(cfg, device, fmt, obs.shape[1:])
    opts = make_optimizers(models, cfg)
    pools = (ImagePool(cfg.pool_size, rng), ImagePool(cfg.pool_size, rng))
    loss = LossSettings.of(dataclasses.replace(params, correspondence=cfg))

    def one() -> int:
        update(models, opts, pools, sample_batch(mem, mem, cfg.batch_size, rng, device), q_net, f, loss, cfg)
        return 1

    return per_second(one, seconds, warmup=2)


# (label, generator, correspondence keys changed from the params) of each correspondence line.
# The ResNet-family settings of the experiments exp1-fw and exp2-rr-fw (ktrl.presets).
TRANSFER_SETTINGS = {k.split(".", 1)[1]: v for k, v in FRAMEWISE_RESNET.items()
                     if k.startswith("correspondence.")}
CORRESPONDENCE_SETTINGS: list[tuple[str, str, dict]] = [
    ("rotation", "rotation", {}),
    ("resnet", "resnet", {}),
    ("resnet_rotation", "resnet_rotation", {}),
    ("resnet, 84x84 inside (downsampling 0)", "resnet", {"downsampling": 0}),
    ("resnet, frame-wise", "resnet", {"framewise": True}),
    ("resnet_rotation, frame-wise", "resnet_rotation", {"framewise": True}),
    ("resnet, downsampling 0, quantised cycle", "resnet", {"downsampling": 0, "cycle_quantize": True,
                                                           "cycle_noise": 0.01}),
    ("resnet, the transfer settings (*)", "resnet", TRANSFER_SETTINGS),
    ("resnet_rotation, the transfer settings (*)", "resnet_rotation", TRANSFER_SETTINGS),
]


def play_steps_per_second(params: Params, generator: str, changes: dict, cached: bool,
                          seconds: float) -> float:
    """Agent steps/s of argmax_a Q_S(G_T(s), a) playing the target task with `evaluate.num_envs`
    environments, G_T with its frames mapped once (FrameCache) or every stack mapped whole."""
    c = dataclasses.replace(params.correspondence, generator=generator, **changes)
    fmt = state_format(params.env)
    n = params.evaluate.num_envs
    envs = fmt.open_envs(params.env, n, 0, params.target)
    g = fmt.generator(c, tuple(envs.obs_shape)).eval()
    q_net = fmt.q_network(envs.n_actions, tuple(envs.obs_shape), params.source).eval()
    device = torch.device("cpu")
    if cached:
        policy = transfer_policy(q_net, g, device, fmt)
    else:
        def policy(obs: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return q_net(g(to_unit(torch.from_numpy(obs)))).argmax(1).numpy()
    with envs:
        obs = envs.reset()

        def step() -> int:
            nonlocal obs
            obs = envs.step(policy(obs)).obs
            return n

        return per_second(step, seconds, warmup=3)


def machine() -> str:
    """The processor's architecture, its cores and torch's version."""
    return f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}"


def cpu_bf16() -> str:
    """Whether this CPU computes bf16 natively or torch emulates it."""
    native = native_bf16()
    return f"native ({native})" if native else "emulated (no amx_bf16 or avx512_bf16)"


def correspondence_lines(params: Params, seconds: float) -> None:
    c = params.correspondence
    print(f"correspondence, batch {c.batch_size}, ResNet {c.filters}x{c.blocks}, "
          f"PatchGAN {c.disc_filters}x{c.disc_layers} (updates/s, bf16 autocast | fp32):")
    for label, generator, changes in CORRESPONDENCE_SETTINGS:
        setting = dataclasses.replace(params, correspondence=dataclasses.replace(c, **changes))
        rates = [correspondence_steps_per_second(
            dataclasses.replace(setting, correspondence=dataclasses.replace(setting.correspondence, bf16=b)),
            generator, seconds / 4) for b in (True, False)]
        print(f"  {label:44s}: {rates[0]:6.2f} | {rates[1]:6.2f}")
    print("  (*) frame-wise ResNet 8x3 at 84x84, batch 8, PatchGAN 16, feature_weight 10, quantised "
          "cycle with noise 0.02, cycle_change_weight 10")


def play_lines(params: Params, seconds: float) -> None:
    if not {"rotation", "resnet_rotation"} <= set(state_format(params.env).generators):
        return
    print(f"playing through G_T ({params.evaluate.num_envs} envs, agent steps/s, each frame mapped once "
          f"| every stack mapped whole):")
    for label, generator, changes in (("rotation", "rotation", {}),
                                      ("resnet_rotation, the transfer settings (*)", "resnet_rotation",
                                       TRANSFER_SETTINGS)):
        rates = [play_steps_per_second(params, generator, changes, cached, seconds / 4)
                 for cached in (True, False)]
        print(f"  {label:44s}: {rates[0]:6.0f} | {rates[1]:6.0f}")
    print("  (*) G_T a frame-wise ResNet 8x3 at 84x84, then the rotation layer; Q_S at the params' width")


def learning_lines(params: Params, seconds: float) -> None:
    """The env-only ceiling and the learners' agent steps/s (PQN's in both memory layouts, with and
    without acting for one half of the environments while the other steps, and through a rotation
    G_T, with their phases), for the params' game."""
    cfg = params.source
    ceiling = {}
    for n in sorted({1, cfg.pqn.num_envs}):
        ceiling[n] = env_steps_per_second(params, n, seconds / 2)
        print(f"env only, {n:3d} envs, random actions : {ceiling[n]:8.0f} agent steps/s")

    def of_ceiling(rate: LearningRate) -> str:
        n = cfg.pqn.num_envs
        return (f"{rate.steps_per_second:8.0f} agent steps/s, {rate.steps_per_second / ceiling[n]:.2f} "
                f"of the {n}-env ceiling ({rate.split()})")

    batch = max(1, cfg.pqn.num_envs * cfg.pqn.rollout_steps // cfg.pqn.minibatches)
    print(f"pqn update, minibatch of {batch} (ms, default layout | channels_last):")
    for bf16 in (False, True):
        times = [update_milliseconds(params, cl, bf16, seconds / 4) for cl in (False, True)]
        print(f"  {'bf16 autocast' if bf16 else 'fp32':13s}                         : "
              f"{times[0]:6.1f} | {times[1]:6.1f}")
    print(f"pqn learning ({cfg.pqn.num_envs} envs)          : "
          f"{of_ceiling(learning_steps_per_second(params, 'pqn', seconds))}")
    other = not cfg.pqn.channels_last  # the other memory layout, for comparison in the same run
    flipped = dataclasses.replace(params, source=dataclasses.replace(
        cfg, pqn=dataclasses.replace(cfg.pqn, channels_last=other)))
    print(f"pqn learning, channels_last {str(other):5s}  : "
          f"{of_ceiling(learning_steps_per_second(flipped, 'pqn', seconds))}")
    stepped = dataclasses.replace(params, source=dataclasses.replace(
        cfg, pqn=dataclasses.replace(cfg.pqn, overlap=not cfg.pqn.overlap)))
    print(f"pqn learning, overlap {str(not cfg.pqn.overlap):5s}        : "
          f"{of_ceiling(learning_steps_per_second(stepped, 'pqn', seconds))}")
    fmt = state_format(params.env)
    if "rotation" in fmt.generators:
        with fmt.open_envs(params.env, 1, 0) as probe:
            shape = tuple(probe.obs_shape)
        rotation = fmt.generator(dataclasses.replace(params.correspondence, generator="rotation"), shape)
        fmt.angle_layer(rotation).angle.data.fill_(math.radians(-90.0))

        def through_g(envs):
            return MappedEnvs(envs, rotation, torch.device("cpu"), fmt)

        print(f"pqn fine-tuning through G_T (rotation)  : "
              f"{of_ceiling(learning_steps_per_second(params, 'pqn', seconds, through_g))}")
    print(f"dqn learning (1 env, update every {cfg.dqn.train_every})  : "
          f"{learning_steps_per_second(params, 'dqn', seconds).steps_per_second:8.0f} agent steps/s")


def run(args: argparse.Namespace) -> None:
    """Print the lines `args.only` asks for."""
    params = load_params(args.params)
    torch.set_num_threads(os.cpu_count() or 1)
    cfg = params.source
    print(f"machine: {machine()}, game {params.env.game}, network width {cfg.width}, bf16 {cfg.bf16}, "
          f"channels_last {cfg.pqn.channels_last}, overlap {cfg.pqn.overlap}; CPU bf16 {cpu_bf16()}")
    if args.only == "correspondence":
        correspondence_lines(params, args.seconds)
        return
    if args.only == "play":
        play_lines(params, args.seconds)
        return
    learning_lines(params, args.seconds)
    if args.only == "learning":
        return
    correspondence_lines(params, args.seconds)
    play_lines(params, args.seconds)
    vec = preset_params("cartpole", args.params)
    v, vc = vec.source, vec.correspondence
    print(f"vector states ({vec.env.game}, preset cartpole, MLP {v.mlp_hidden}x2):")
    print(f"  pqn learning ({v.pqn.num_envs} envs)        : "
          f"{learning_steps_per_second(vec, 'pqn', args.seconds).steps_per_second:8.0f} agent steps/s")
    for generator in ("linear", "mlp"):
        rate = correspondence_steps_per_second(vec, generator, args.seconds / 2)
        print(f"  correspondence, {generator:6s}, batch {vc.batch_size}: {rate:8.2f} updates/s")


class _Tee(io.TextIOBase):
    """A stream that writes to the terminal and keeps a copy."""

    def __init__(self, out: TextIO) -> None:
        self.out, self.copy = out, io.StringIO()

    def write(self, text: str) -> int:
        self.out.write(text)
        self.out.flush()
        return self.copy.write(text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds per measurement")
    parser.add_argument("--only", choices=["all", "learning", "correspondence", "play"], default="all",
                        help="learning: the env-only ceiling and the learners' lines alone; correspondence: "
                             "the correspondence learner's lines alone; play: playing through G_T alone")
    parser.add_argument("--out", type=Path, help="also write the command and every line it printed to this "
                                                 "file (a record, such as metrics/benchmark/*.txt)")
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    if args.out is None:
        run(args)
        return
    start, tee = time.perf_counter(), _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee):
        run(args)
        print(f"({time.perf_counter() - start:.0f} s in all)")
    with atomic_path(args.out) as tmp:
        tmp.write_text(f"$ python -m ktrl.benchmark {' '.join(argv)}\n{tee.copy.getvalue()}")


if __name__ == "__main__":
    main()
