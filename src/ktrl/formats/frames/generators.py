"""Frame networks of the correspondence learner and the environment model, and their builder.

All take and give frame stacks as float32 in [0, 1] (the value range shared with the Q-network):
    (structured.py)     (B,C,H,W) -> (B,C,H,W)   rotation, affine and intensity layers
    ResnetGenerator     (B,C,H,W) -> (B,C',H,W)  the CycleGAN ResNet generator, optionally fed a
                                                 one-hot action at one residual block (F_S), or
                                                 added to its input (`skip`), optionally fed
                                                 each pixel's row and column (`coords`)
    FramewiseGenerator  (B,C,H,W) -> (B,C,H,W)   one single-frame ResNet applied to each frame alike
    PatchDiscriminator  (B,C,H,W) -> (B,1,h,w)   PatchGAN logits, one per image patch

Precision under bf16 autocast: whatever reaches a discriminator or a loss takes one numeric path
for real and generated states. A correspondence generator's last layer and sigmoid run in fp32
(`out_fp32`), so that it can give any fp32 value a real frame has, and the discriminator maps its
input to [-1, 1] in fp32 before the first convolution rounds real and fake alike. With a bf16
sigmoid, a fake background pixel could only be -0.316406 or -0.320312 at the first conv where a
real one is -0.318359: most of a fake's pixels would lie off the value set of real frames.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import torch
import torch.nn.functional as F
from torch import nn

from ktrl.formats.frames.structured import AffineGenerator, Chain, IntensityGenerator, RotationGenerator


def _norm(kind: str, c: int) -> nn.Module:
    return nn.InstanceNorm2d(c, affine=True) if kind == "instance" else nn.BatchNorm2d(c)


class _ResBlock(nn.Module):
    def __init__(self, c: int, norm: str, extra_in: int = 0):
        super().__init__()
        self.body = nn.Sequential(
            nn.ReflectionPad2d(1), nn.Conv2d(c + extra_in, c, 3), _norm(norm, c), nn.ReLU(True),
            nn.ReflectionPad2d(1), nn.Conv2d(c, c, 3), _norm(norm, c))

    def forward(self, x: torch.Tensor, extra: torch.Tensor | None = None) -> torch.Tensor:
        inp = x if extra is None else torch.cat([x, extra], 1)
        return x + self.body(inp)


class ResnetGenerator(nn.Module):
    """c7s1-f, d2f, d4f, R4f x blocks, u2f, uf, c7s1-out, then (if `squash`) a sigmoid to [0, 1].

    The paper's setting is filters=64, blocks=9 (about 10.8 GFLOP per 4x84x84 frame stack);
    3 blocks of 16 filters fit a CPU. `downsampling` is the number of stride-2 layers before the
    residual blocks (and of transposed ones after): CycleGAN's 2 (84 -> 21), or fewer, which keeps
    a residual block's cost (channels double as each side halves) but not its receptive field.
    With `n_actions` > 0 the residual block `action_block` also receives the one-hot action as
    constant planes (the paper's environment model F). With `skip` the output is the input plus the
    network's last layer, clipped to [0, 1], in place of the sigmoid: a change of the frame rather
    than a new frame. Its last layer starts at zero (`zero_last_layer`), so the map starts as the
    identity, and what the target does not change (a ball, a paddle) stays exact unless learned away.
    In use (eval mode) a skip generator's change smaller than `dead_zone` is snapped to zero, as F_S's
    is: the faint haze that a learnt change leaves over the whole frame. Learning sees the raw change,
    so that the zero start still gets a gradient. With `coords` the first layer also receives two
    constant planes, each pixel's row and column scaled to [-1, 1] (CoordConv, Liu et al. 2018): the
    convolutions alone map a patch alike wherever it is on the screen, and a change can then depend
    on where it is (a mark drawn at one place, a ball that passes there).
    """

    def __init__(self, in_channels: int = 4, out_channels: int = 4, filters: int = 16,
                 blocks: int = 3, norm: str = "instance", n_actions: int = 0, action_block: int = -1,
                 squash: bool = True, downsampling: int = 2, out_fp32: bool = False, skip: bool = False,
                 dead_zone: float = 0.0, coords: bool = False):
        super().__init__()
        if skip and in_channels != out_channels:
            raise ValueError(f"skip: a generator of {in_channels} channels in gives {out_channels} out")
        if dead_zone and not skip:
            raise ValueError(f"dead_zone: {dead_zone} applies to a skip generator's change only")
        self.arch = {"in_channels": in_channels, "out_channels": out_channels, "filters": filters,
                     "blocks": blocks, "norm": norm, "n_actions": n_actions, "action_block": action_block,
                     "squash": squash, "downsampling": downsampling, "out_fp32": out_fp32,
                     **({"skip": True} if skip else {}), **({"dead_zone": dead_zone} if dead_zone else {}),
                     **({"coords": True} if coords else {})}
        self.squash = squash
        self.skip = skip
        self.dead_zone = dead_zone
        self.out_fp32 = out_fp32
        self.coords = coords
        f = filters
        self.n_actions = n_actions
        self.action_block = action_block % blocks if n_actions else -1
        down: list[nn.Module] = [nn.ReflectionPad2d(3), nn.Conv2d(in_channels + 2 * coords, f, 7),
                                 _norm(norm, f),
                                 nn.ReLU(True)]
        for i in range(downsampling):
            c = f * 2 ** i
            down += [nn.Conv2d(c, 2 * c, 3, stride=2, padding=1), _norm(norm, 2 * c), nn.ReLU(True)]
        self.down = nn.Sequential(*down)
        inner = f * 2 ** downsampling
        self.blocks = nn.ModuleList(
            _ResBlock(inner, norm, n_actions if i == self.action_block else 0) for i in range(blocks))
        up: list[nn.Module] = []
        for i in reversed(range(downsampling)):
            c = f * 2 ** i
            up += [nn.ConvTranspose2d(2 * c, c, 3, stride=2, padding=1, output_padding=1),
                   _norm(norm, c), nn.ReLU(True)]
        self.up = nn.Sequential(*up, nn.ReflectionPad2d(3), nn.Conv2d(f, out_channels, 7))

    def forward(self, x: torch.Tensor, action: torch.Tensor | None = None) -> torch.Tensor:
        h = self.down(torch.cat([x, coord_planes(x)], 1) if self.coords else x)
        planes = None
        if self.n_actions:
            if action is None:
                raise ValueError("this generator needs an action")
            onehot = F.one_hot(action.long(), self.n_actions).to(h.dtype)
            planes = onehot[:, :, None, None].expand(-1, -1, *h.shape[2:])
        for i, block in enumerate(self.blocks):
            h = block(h, planes if i == self.action_block else None)
        if self.out_fp32:
            h = self.up[:-1](h)
            with torch.autocast(h.device.type, enabled=False):
                out = self.up[-1](h.float())
        else:
            out = self.up(h)
        # The decoder's padding makes 84 -> 21 -> 84 exact; other sizes are cropped back.
        out = out[..., : x.shape[-2], : x.shape[-1]]
        if self.skip:
            with torch.autocast(out.device.type, enabled=False):
                y = (x.float() + out.float()).clamp(0.0, 1.0)
                if not self.training and self.dead_zone > 0:
                    y = x.float() + F.hardshrink(y - x.float(), self.dead_zone)
                return y
        if not self.squash:
            return out
        if self.out_fp32:
            with torch.autocast(out.device.type, enabled=False):
                return torch.sigmoid(out.float())
        return torch.sigmoid(out)


def coord_planes(x: torch.Tensor) -> torch.Tensor:
    """(B,2,H,W) of x's dtype and device: each pixel's row, then its column, scaled to [-1, 1]."""
    b, _, h, w = x.shape
    rows = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)[:, None].expand(h, w)
    cols = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)[None, :].expand(h, w)
    return torch.stack([rows, cols])[None].expand(b, -1, -1, -1)


class FramewiseGenerator(nn.Module):
    """One single-frame ResNet generator applied to every frame of a stack alike.

    The authors' code tiles a stack's frames into one image and maps it with one set of filters;
    a 4-channel first layer instead mixes the frames, and a moving paddle then leaves a ghost of
    its earlier position in the newest frame. Here the frames never mix: (B,C,H,W) is mapped as
    (B*C,1,H,W). Per frame stack it costs C single-frame passes.
    """

    def __init__(self, filters: int = 16, blocks: int = 3, norm: str = "instance", downsampling: int = 2,
                 out_fp32: bool = True, skip: bool = False, dead_zone: float = 0.0, coords: bool = False):
        super().__init__()
        self.frame = ResnetGenerator(1, 1, filters, blocks, norm, downsampling=downsampling,
                                     out_fp32=out_fp32, skip=skip, dead_zone=dead_zone, coords=coords)

    def frame_map(self) -> Callable[[torch.Tensor], torch.Tensor]:
        return self.frame

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        return self.frame(x.reshape(b * c, 1, h, w)).reshape(b, c, h, w)


def _resnet(channels: int, filters: int, blocks: int, norm: str, downsampling: int, framewise: bool,
            out_fp32: bool) -> nn.Module:
    return (FramewiseGenerator(filters, blocks, norm, downsampling, out_fp32) if framewise else
            ResnetGenerator(channels, channels, filters, blocks, norm, downsampling=downsampling,
                            out_fp32=out_fp32))


class ResnetRotationGenerator(Chain):
    """A ResNet generator (frame-wise or not) followed by the rotation layer."""

    def __init__(self, channels: int = 4, filters: int = 16, blocks: int = 3, norm: str = "instance",
                 downsampling: int = 2, framewise: bool = False, out_fp32: bool = False):
        super().__init__(resnet=_resnet(channels, filters, blocks, norm, downsampling, framewise, out_fp32),
                         rotation=RotationGenerator())


class ResnetAffineGenerator(Chain):
    """A ResNet generator (frame-wise or not) followed by the affine layer: for what a structured
    map alone cannot express, with the geometry left to the affine layer."""

    def __init__(self, channels: int = 4, filters: int = 16, blocks: int = 3, norm: str = "instance",
                 downsampling: int = 2, framewise: bool = False, out_fp32: bool = False):
        super().__init__(resnet=_resnet(channels, filters, blocks, norm, downsampling, framewise, out_fp32),
                         affine=AffineGenerator())


class AffineIntensityGenerator(Chain):
    """The intensity layer, then the affine layer (the grey levels are mapped where they are exact)."""

    def __init__(self):
        super().__init__(intensity=IntensityGenerator(), affine=AffineGenerator())


class PatchDiscriminator(nn.Module):
    """PatchGAN: C(f), C(2f), ..., 4x4 convs with LeakyReLU(0.2), then a 1-channel conv.

    (B,C,84,84) float32 in [0,1] -> (B,1,h,w) logits. The paper's setting is filters=64, layers=3
    (C64-C128-C256-C512).
    """

    def __init__(self, in_channels: int = 4, filters: int = 32, layers: int = 3, norm: str = "instance"):
        super().__init__()
        mods: list[nn.Module] = [nn.Conv2d(in_channels, filters, 4, 2, 1), nn.LeakyReLU(0.2, True)]
        c = filters
        for i in range(1, layers + 1):
            nc = filters * min(2 ** i, 8)
            stride = 2 if i < layers else 1
            mods += [nn.Conv2d(c, nc, 4, stride, 1), _norm(norm, nc), nn.LeakyReLU(0.2, True)]
            c = nc
        mods.append(nn.Conv2d(c, 1, 4, 1, 1))
        self.net = nn.Sequential(*mods)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(to_signed(x))


def to_signed(x: torch.Tensor) -> torch.Tensor:
    """[0, 1] -> [-1, 1] in fp32 whatever the input dtype or autocast: a real frame and a generated
    one with the same values give bit-identical results, rounded only by the first convolution."""
    with torch.autocast(x.device.type, enabled=False):
        return x.float() * 2.0 - 1.0


def set_fp32_output(module: nn.Module) -> nn.Module:
    """Run the last layer of every ResNet generator inside `module` in fp32 (weights unchanged):
    a loaded F_S then gives L_M an fp32 prediction under bf16 autocast."""
    for m in module.modules():
        if isinstance(m, ResnetGenerator):
            m.out_fp32 = True
    return module


def zero_last_layer(module: nn.Module) -> None:
    """Zero the last convolution of every skip ResNet inside `module`: each then starts as the identity."""
    for m in module.modules():
        if isinstance(m, ResnetGenerator) and m.skip:
            nn.init.zeros_(m.up[-1].weight)
            nn.init.zeros_(m.up[-1].bias)


def init_weights(module: nn.Module, std: float = 0.02) -> None:
    """N(0, 0.02) for conv weights, N(1, 0.02) for norm scales (CycleGAN's and the paper's)."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)):
            nn.init.normal_(m.weight, 0.0, std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, (nn.BatchNorm2d, nn.InstanceNorm2d)) and m.weight is not None:
            nn.init.normal_(m.weight, 1.0, std)
            nn.init.zeros_(m.bias)


GENERATORS = ("rotation", "resnet", "resnet_skip", "resnet_rotation", "affine", "intensity",
              "affine+intensity", "resnet+affine")
STRUCTURED = ("rotation", "affine", "intensity", "affine+intensity")  # no ResNet in them


def build_generator(kind: str, filters: int, blocks: int, downsampling: int = 2,
                    framewise: bool = False, dead_zone: float = 0.0, coords: bool = False) -> nn.Module:
    """A frame generator of `kind`; nothing in it is set from the target transform. A ResNet's
    last layer runs in fp32 (see above). `dead_zone` applies to resnet_skip alone, `coords` to resnet
    and resnet_skip."""
    g: nn.Module
    if dead_zone and kind != "resnet_skip":
        raise ValueError(f"dead_zone: {dead_zone} applies to resnet_skip, not {kind!r}")
    if coords and kind not in ("resnet", "resnet_skip"):
        raise ValueError(f"coords: applies to resnet and resnet_skip, not {kind!r}")
    if kind == "rotation":
        g = RotationGenerator()
    elif kind == "affine":
        g = AffineGenerator()
    elif kind == "intensity":
        g = IntensityGenerator()
    elif kind == "affine+intensity":
        g = AffineIntensityGenerator()
    elif kind in ("resnet", "resnet_skip"):
        skip = kind == "resnet_skip"
        g = (FramewiseGenerator(filters, blocks, downsampling=downsampling, out_fp32=True, skip=skip,
                                dead_zone=dead_zone, coords=coords)
             if framewise else
             ResnetGenerator(4, 4, filters, blocks, downsampling=downsampling, out_fp32=True, skip=skip,
                             dead_zone=dead_zone, coords=coords))
        init_weights(g)
        zero_last_layer(g)
    elif kind in ("resnet_rotation", "resnet+affine"):
        cls = ResnetRotationGenerator if kind == "resnet_rotation" else ResnetAffineGenerator
        g = cls(4, filters, blocks, downsampling=downsampling, framewise=framewise, out_fp32=True)
        init_weights(g.resnet)
    else:
        raise ValueError(f"unknown frame generator {kind!r}")
    g.arch = {"kind": kind, "filters": filters, "blocks": blocks}
    if kind not in STRUCTURED:
        g.arch.update(downsampling=downsampling, framewise=framewise)
    if dead_zone:
        g.arch["dead_zone"] = dead_zone
    if coords:
        g.arch["coords"] = True
    return g


def rotation_of(g: nn.Module) -> RotationGenerator | None:
    """The rotation layer of a generator, if it has one."""
    return next((m for m in g.modules() if isinstance(m, RotationGenerator)), None)


@contextlib.contextmanager
def structured_alone(generators: list[nn.Module]) -> Iterator[None]:
    """Within: a ResNet-then-structured generator is its structured layer alone (its ResNet part
    skipped), so that the search scores the structured layer's candidates, not what an untrained
    ResNet makes of the frames (scored through the untrained ResNet, the angle search on rot90
    chose a wrong angle: docs/correspondence.md)."""
    parts = [(g, g.resnet) for g in generators if isinstance(g, Chain) and hasattr(g, "resnet")]
    try:
        for g, _ in parts:
            g.resnet = nn.Identity()
        yield
    finally:
        for g, resnet in parts:
            g.resnet = resnet
