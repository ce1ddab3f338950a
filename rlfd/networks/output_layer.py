"""The critics' output layer ``torch.baddbmm(b, h, w)`` (heads x batch x 100 into one unit per head, eq. 38)
through a small C kernel (``rlfd/c/output_layer.c``), where it gives baddbmm's bits.

On these shapes MKL's batched gemm sums each row in the order of k from the bias with every product
rounded on its own, and takes 3-7x the time the arithmetic needs: about 5 % of a TD3 or SGAC update
twice over (the target's and the critic's forward, docs/benchmarks.md). The kernel sums in that same
order. That is a property of MKL on a machine, not a promise, so each shape (heads, rows, width) is
checked once per process against ``torch.baddbmm`` bit for bit on random data before the kernel is
used for it (a local generator: torch's global one, and so training, is untouched); a mismatch, a
machine without a C compiler, or inputs of another layout keep ``torch.baddbmm``, silently (the
numbers are the same either way). The library is built once per machine and cached like MPBE's rollout.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import torch

SOURCE = Path(__file__).parent.parent / "c" / "output_layer.c"
KERNEL_FLAGS = ("-O3",)  # no -march: a cached library runs on any CPU of its platform
CHECKS = 4  # random cases per shape compared bit for bit before the kernel is used for it

_library: Any = None  # the loaded library, False when it cannot be built
_verified: dict[tuple[int, int, int, int], bool] = {}  # (heads, rows, width, torch threads)


def _lib() -> Any:
    global _library
    if _library is None:
        try:
            from fmu.fmi.build import cached_library

            lib = cached_library("output_layer", SOURCE, "the critics' output layer", KERNEL_FLAGS)
            p, i = ctypes.c_void_p, ctypes.c_int
            lib.output_layer.argtypes = [i, i, i, p, p, p, p]
            lib.output_layer.restype = None
            _library = lib
        except Exception:  # no compiler, a failed build: torch.baddbmm, with the same numbers
            _library = False
    return _library


def _kernel(b: torch.Tensor, h: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    heads, rows, width = h.shape
    q = torch.empty(heads, rows, 1)
    _library.output_layer(heads, rows, width, h.data_ptr(), w.data_ptr(), b.data_ptr(), q.data_ptr())
    return q


def _bits(t: torch.Tensor) -> torch.Tensor:
    return t.contiguous().view(-1).view(torch.int32)


def _agrees(shape: tuple[int, int, int, int]) -> bool:
    """The kernel gives ``torch.baddbmm``'s bits for ``shape`` (and torch's thread count) on random cases,
    exact zeros among them."""
    if not _lib():
        return False
    heads, rows, width, _ = shape
    gen = torch.Generator().manual_seed(0)
    for case in range(CHECKS):
        h = torch.relu(torch.randn(heads, rows, width, generator=gen)) * 10.0 ** (2 - 3 * case)
        w = torch.randn(heads, width, 1, generator=gen)
        b = torch.randn(heads, 1, 1, generator=gen)
        w[0, 0, 0] = -0.0
        if not torch.equal(_bits(_kernel(b, h, w)), _bits(torch.baddbmm(b, h, w))):
            return False
    return True


def output_layer(b: torch.Tensor, h: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """``torch.baddbmm(b, h, w)`` for b (n, 1, 1), h (n, B, width), w (n, width, 1), bit for bit; call it
    under torch.no_grad() (the kernel records no autograd history)."""
    usable = (h.dtype == w.dtype == b.dtype == torch.float32 and h.dim() == 3 and w.shape == (h.shape[0], h.shape[2], 1)
              and b.shape == (h.shape[0], 1, 1) and h.is_contiguous() and w.is_contiguous() and b.is_contiguous()
              and not torch.is_grad_enabled())
    if usable:
        ok = _verified.get((h.shape[0], h.shape[1], h.shape[2], torch.get_num_threads()))
        if ok is None:
            ok = in_use(h.shape[0], h.shape[1], h.shape[2])
        if ok:
            return _kernel(b, h, w)
    return torch.baddbmm(b, h, w)


def in_use(heads: int, rows: int, width: int) -> bool:
    """Whether the kernel runs for that shape on this machine at torch's thread count (checked now if it was not yet)."""
    shape = (int(heads), int(rows), int(width), torch.get_num_threads())
    if shape not in _verified:
        _verified[shape] = _agrees(shape)
    return _verified[shape]
