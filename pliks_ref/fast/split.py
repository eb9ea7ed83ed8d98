"""The fused path's batch split: contiguous parts of a batch solved on a thread pool, one thread each.

Between the parallel kernels the fused path has torch glue (GEMMs of the shapes, small ops) that runs on one thread
while the other cores wait; with one part per core every step keeps all cores busy (measured on 2 cores, batch 64:
~15-40 % more fits/s than one batch over 2 threads). The numba kernels release the GIL; torch ops do too.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import fields

import torch

__all__ = ["cut", "cat", "pool", "split_workers", "solve_split"]


def cut(a, sl: slice):
    """Rows ``sl`` of a per-body argument (tensors with a batch dimension); anything else as it is."""
    return a[sl] if isinstance(a, torch.Tensor) and a.dim() >= 1 else a


def _joined(ts: list) -> torch.Tensor:
    """``torch.cat(ts)``, or, when the pieces are consecutive contiguous rows of one tensor (a preallocated output
    written part by part), the view of them all: no copy."""
    a = ts[0]
    if len(ts) > 1 and a.dim() and all(t.is_contiguous() and t.shape[1:] == a.shape[1:] and t.dtype == a.dtype
                                       and t.untyped_storage().data_ptr() == a.untyped_storage().data_ptr() for t in ts):
        row, ptr = a[0:1].numel() * a.element_size(), a.data_ptr()
        for t in ts:
            if t.data_ptr() != ptr:
                return torch.cat(ts)
            ptr += t.shape[0] * row
        return a.as_strided((sum(t.shape[0] for t in ts),) + tuple(a.shape[1:]), a.stride())
    return torch.cat(ts)


def cat(parts: list):
    """:meth:`~pliks_ref.system.PliksResult.cat` of consecutive parts, without copying a field that the parts wrote
    into one preallocated tensor (the fused path's ``verts``)."""
    return type(parts[0])(**{f.name: _joined([getattr(p, f.name) for p in parts]) for f in fields(parts[0])})



_POOL: list = []  # [ThreadPoolExecutor, pid], created on first use
_POOL_LOCK = threading.Lock()


def pool(workers: int) -> ThreadPoolExecutor:
    """The fused path's thread pool, with at least ``workers`` threads (a new one after a fork: the parent's threads
    do not exist in the child)."""
    with _POOL_LOCK:
        if not _POOL or _POOL[1] != os.getpid() or _POOL[0]._max_workers < workers:
            _POOL[:] = [ThreadPoolExecutor(workers, thread_name_prefix="pliks-split"), os.getpid()]
        return _POOL[0]


def split_workers() -> int:
    """Threads for :func:`solve_split`: numba's thread count, if its threading layer allows concurrent launches
    (``omp``, ``tbb``; not ``workqueue``), else 1."""
    import numba
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel has run yet: the layer is not chosen
        return 1
    return numba.get_num_threads() if layer in ("omp", "tbb") else 1


def _solve_part(loop, model, inputs: dict, rest: dict):
    import numba
    numba.set_num_threads(1)  # thread-local: this part's kernels run on its own thread
    return loop(model, **inputs, **rest)


def solve_split(loop, model, inputs: dict, rest: dict):
    """``loop`` (``solver._solve_loop``, fused) on contiguous parts of the batch, one thread each, every step
    single-threaded.

    ``inputs``: the loop's per-body tensors, cut per part (and the options', ``SolveOptions.rows``); ``rest``: its
    other keywords. Same numbers as the unsplit path up to rounding (MKL may block a GEMM differently for another
    batch size; tested to 1e-12). Returns None when a part raises ``ValueError`` (the caller then re-runs the whole
    batch, so that the error names the right batch elements). The first fused call of a process is never split
    (numba's threading layer is chosen by the first parallel kernel).
    """
    B = inputs["uv"].shape[0]
    W = split_workers()
    ex, opts = pool(W), rest["options"]
    bounds = [B * i // W for i in range(W + 1)]
    futs = [ex.submit(_solve_part, loop, model, {k: cut(v, slice(s0, s1)) for k, v in inputs.items()},
                            dict(rest, options=opts.rows(slice(s0, s1))))
            for s0, s1 in zip(bounds[:-1], bounds[1:])]
    parts, failed = [], False
    for f in futs:
        try:
            parts.append(f.result())
        except ValueError:
            failed = True
    return None if failed else cat(parts)
