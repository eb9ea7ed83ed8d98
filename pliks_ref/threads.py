"""Torch thread control around the solvers' small batched factorisations and their numba kernels."""
from __future__ import annotations

from contextlib import contextmanager

import torch

__all__ = ["one_torch_thread", "few_threads"]


@contextmanager
def one_torch_thread(active: bool = True):
    """Run the block with one torch intra-op thread (restored after); a no-op when not ``active``.

    Used around the small batched P x P factorisations on CPU (measured here, torch 2.13 + MKL, 2 cores:
    ``cholesky_ex`` of ``[64, 154, 154]`` takes 0.48 s with 2 threads and 0.009 s with 1: thread
    oversubscription in the batched LAPACK path), and by :mod:`pliks_ref.fast` around the torch glue between its numba
    kernels, which bring their own threads (a 2-thread op on a ``[64, 6890, 2]`` tensor there measured ~100x slower
    than on one: barrier waits with the numba pool).
    """
    n = torch.get_num_threads()
    if not active or n == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def few_threads(A: torch.Tensor):
    """:func:`one_torch_thread` for a factorisation of ``A`` (CPU tensors only)."""
    return one_torch_thread(A.device.type == "cpu")
