"""The one burn-in unroll over a sequence, shared by actors and history encoders.

A recurrent network runs over frames ``[0, stop)`` from a zero memory in (at most) two windows:
``[0, grad_from)`` under ``torch.no_grad`` (R2D2's burn-in, Kapturowski et al. 2019) and
``[grad_from, stop)`` with gradient (if gradient is enabled at all); the memory at the end of
the first window is where the second starts.  :func:`unroll_images` counts the CNN images the
same windows cost, so the analytic counts cannot drift from what runs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import TypeVar

import torch

_Out = TypeVar("_Out")
_Carry = TypeVar("_Carry")


def windows(stop: int, grad_from: int, grad: bool) -> Iterator[tuple[int, int, bool]]:
    """The non-empty windows ``(start, end, with_grad)`` of an unroll over ``[0, stop)``."""
    for start, end, g in ((0, min(grad_from, stop), False), (grad_from, stop, grad)):
        if end > start:
            yield start, end, g


def unroll(
    run: Callable[[int, int, _Carry], tuple[_Out, _Carry]], carry: _Carry, stop: int, grad_from: int
) -> list[_Out]:
    """``run(start, end, carry) -> (out, carry)`` over the windows of ``[0, stop)``; the outputs in order.

    Frames before ``grad_from`` run without gradient; the rest with gradient if it is enabled.
    """
    outs: list[_Out] = []
    for start, end, g in windows(stop, grad_from, torch.is_grad_enabled()):
        with torch.set_grad_enabled(g):
            out, carry = run(start, end, carry)
        outs.append(out)
    return outs


def unroll_images(batch_size: int, stop: int, grad_from: int, grad: bool, buffered: int = 0) -> tuple[int, int]:
    """CNN images ``(forward_only, forward_backward)`` of an :func:`unroll` over ``batch_size`` sequences.

    Each window encodes its frames (with gradient in a gradient window) plus ``buffered`` frames
    per sequence without gradient (a frame-stack actor's buffer).
    """
    fwd = bwd = 0
    for start, end, g in windows(stop, grad_from, grad):
        if g:
            bwd += batch_size * (end - start)
        else:
            fwd += batch_size * (end - start)
        fwd += batch_size * buffered
    return fwd, bwd
