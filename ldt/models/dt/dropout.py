"""Dropout whose keep mask costs one random draw per four elements.

Why not `nn.Dropout`: on a CPU, `bernoulli_` draws one number from the generator per element; in the DT's
training step (K=20, hidden 128, batch 64) its ten dropout masks took ~20% of the step's time (torch.profiler,
one thread). Here one 64-bit draw (`random_` on int64) gives four 15-bit uniforms, and an element is kept where
its uniform is at least round(p * 2^15): the drop probability is p to within 2^-16 (0.1 -> 0.100006), the
kept elements are scaled by the exact 1 / (1 - p'), and the mask is reproducible under `torch.manual_seed` like
nn.Dropout's (a different stream, so a run with this dropout is not bit-identical to one with nn.Dropout).
Parameter-free: swapping it for nn.Dropout leaves every checkpoint's state dict unchanged.
"""

from __future__ import annotations

import torch
import torch.nn as nn

_BITS = 15
_LEVELS = 1 << _BITS


def keep_mask(shape: torch.Size | tuple[int, ...], p: float, dtype: torch.dtype,
              device: torch.device | str = "cpu") -> torch.Tensor:
    """A (shape) tensor of 0 and 1/(1-p'): inverted-dropout's scaled keep mask, p' = round(p*2^15)/2^15."""
    n = 1
    for s in shape:
        n *= int(s)
    words = torch.empty((n + 3) // 4, dtype=torch.int64, device=device).random_()  # [0, 2^63): 63 random bits
    # the four int16 halves of each word: the low 15 bits of each are uniform (the top word's sign bit is 0)
    u = words.view(torch.int16)[:n].view(shape) & (_LEVELS - 1)
    threshold = round(p * _LEVELS)
    return (u >= threshold).to(dtype).mul_(_LEVELS / (_LEVELS - threshold))


def dropout(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """`F.dropout(x, p, training)` with the packed mask (`x * mask`: autograd keeps the mask for backward)."""
    if not training or p == 0.0:
        return x
    if p >= 1.0:
        return x * 0.0
    return x * keep_mask(x.shape, p, x.dtype, x.device)


class PackedDropout(nn.Module):
    """Drop-in for `nn.Dropout(p)` (same `p`, same train/eval behaviour), with the packed keep mask."""

    def __init__(self, p: float = 0.5):
        super().__init__()
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"dropout probability must be in [0, 1], got {p}")
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dropout(x, self.p, self.training)

    def extra_repr(self) -> str:
        return f"p={self.p}"


__all__ = ["PackedDropout", "dropout", "keep_mask"]
