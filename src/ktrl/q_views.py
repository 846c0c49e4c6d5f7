"""Q_S as the correspondence learner sees it: Q values whose dense layers run in fp32, and the
features behind them. Both Q-networks (the CNN of frames, the MLP of vector states) are a body
followed by one linear head; nothing here changes their weights.

Under bf16 autocast the head's output is rounded to bf16, which resolves Q values of order 1 only
to 0.004-0.008; L_Q compares two such values, and an error below half a step has no gradient. The
convolutions stay in bf16 (their cost is most of the network's), the dense layers after them run in
fp32.
"""

from __future__ import annotations

import torch
from torch import nn

from ktrl.unit_range import to_unit


def body_and_head(q_net: nn.Module) -> tuple[nn.Sequential, nn.Module]:
    """A Q-network's body and its last linear layer (every format's Q-network has `body_and_head`)."""
    split = getattr(q_net, "body_and_head", None)
    if split is None:
        raise TypeError(f"no body and head known for {type(q_net).__name__}")
    return split()


class PreciseQ(nn.Module):
    """Q_S(s) with everything after its convolutions in fp32 (for an MLP: its head); `features(s)`
    is what that part sees: the last convolution's maps of a CNN, the last hidden layer of an MLP.

    (B,...) float32 in [0, 1] or uint8 -> (B,A) float32, differentiable in a float input.
    `fp32_head` False leaves everything to the ambient autocast (for comparison only)."""

    def __init__(self, q_net: nn.Module, fp32_head: bool = True):
        super().__init__()
        self.fp32_head = fp32_head
        body, head = body_and_head(q_net)
        flat = [i for i, m in enumerate(body) if isinstance(m, nn.Flatten)]
        cut = flat[0] if flat else len(body)
        self.phi, self.top = body[:cut], nn.Sequential(*body[cut:], head)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = self.phi(to_unit(obs))
        if not self.fp32_head:
            return self.top(h).float()
        with torch.autocast(h.device.type, enabled=False):
            return self.top(h.float())

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        return self.phi(to_unit(obs)).float()
