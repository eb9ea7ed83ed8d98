"""The skinning structure of :mod:`pliks_ref.fast` ("plans"): which vertices touch which joints.

Built once per (model, vertex subset, linear model, dtype, device) and cached on the model: sparse
COO matrices of the skinning weights for the pure-torch path, CSR arrays and vertices grouped by
their set of joints for the numba kernels.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from ..system import J, model_arrays


def _np(t):
    return t.detach().contiguous().numpy()


def buffer(*shape: int, dtype: torch.dtype, zero: bool = False) -> torch.Tensor:
    """A CPU tensor of ``shape`` in numpy-allocated memory, uninitialised (``zero``: zeros), for the fused path's
    large outputs and scratch (the frames' normal matrices, the meshes, the moments).

    numpy asks the kernel for transparent huge pages on large allocations (``madvise``), so a fresh buffer's first
    write costs a fraction of a 4 KB page fault per page: measured for 165 MB on the 2-core benchmark machine, a
    fill of a fresh ``torch.empty`` 55-80 ms, of a fresh numpy buffer 15-20 ms (a refill 8-10 ms).
    """
    npd = _NP_DTYPES.get(dtype) or torch.empty(0, dtype=dtype).numpy().dtype
    return torch.from_numpy(np.zeros(shape, dtype=npd) if zero else np.empty(shape, dtype=npd))


_NP_DTYPES = {torch.float64: np.float64, torch.float32: np.float32}


def one_shape(beta: torch.Tensor) -> bool:
    """Whether the ``B > 1`` rows of ``beta [B, nb]`` are all the same (a stride-0 expand, or equal rows): then the
    kernels read one shape, or one rest mesh, for the whole batch."""
    return beta.shape[0] > 1 and (beta.stride(0) == 0 or bool((beta == beta[:1]).all()))


_PLANS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


@lru_cache(maxsize=None)
def _ident(n: int) -> np.ndarray:
    """``arange(n)``: the kernels' ``order`` for inputs already in group order."""
    return np.arange(n, dtype=np.int64)


@dataclass
class _Plan:
    """Skinning structure of the used vertices (cached per model, vertex subset, linear model, dtype, device).

    ``W_sp [n, 24]``, ``Wt_sp [24, n]`` and ``P_sp [n_pairs, n]`` (values :math:`W_{ij}W_{il}`, joint
    pairs ``pj <= pl``) are sparse COO; ``vptr/vj/vw`` (CSR of W's rows) and ``groups`` (vertices
    grouped by joint set, :func:`_groups`) are numpy arrays for the numba kernels.
    """

    tmpl: torch.Tensor
    sd: torch.Tensor
    W_sp: torch.Tensor
    Wt_sp: torch.Tensor
    P_sp: torch.Tensor
    pj: torch.Tensor
    pl: torch.Tensor
    vptr: np.ndarray
    vj: np.ndarray
    vw: np.ndarray
    groups: tuple = ()
    rest_joints: tuple = ()  # full plan: J_regressor @ template [24, 3], @ shape dirs [24, 3, nb], parents
    xg: tuple | None = None  # fused kernels: group-order template [3 n], shape dirs [nb, 3 n] (torch; :func:`_xg`)


def _groups(W: np.ndarray, pairs: np.ndarray, tmpl: np.ndarray, sd: np.ndarray) -> tuple:
    """Vertices grouped by their set of joints, for the fused ``moments`` kernel (see its docstring)."""
    nz = W != 0
    uniq, inv = np.unique(nz, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    order = np.argsort(inv, kind="stable")
    gptr = np.concatenate([[0], np.cumsum(np.bincount(inv, minlength=len(uniq)))])
    gjptr, gj, gpptr, gpid, gpa, gpb, woff, Wf = [0], [], [0], [], [], [], [], []
    for g in range(len(uniq)):
        js = np.nonzero(uniq[g])[0]
        gj += js.tolist()
        gjptr.append(len(gj))
        for a in range(len(js)):
            for a2 in range(a, len(js)):
                gpid.append(int(np.searchsorted(pairs, js[a] * J + js[a2]))), gpa.append(a), gpb.append(a2)
        gpptr.append(len(gpid))
        woff.append(sum(len(v) for v in Wf))
        Wf.append(W[order[gptr[g]:gptr[g + 1]]][:, js].T.ravel())  # [k, n_g]
    i64 = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
    return (np.ascontiguousarray(tmpl[order].T), np.ascontiguousarray(sd[order].transpose(1, 2, 0)), i64(order),
            i64(gptr), i64(gjptr), i64(gj), i64(gpptr), i64(gpid), i64(gpa), i64(gpb), i64(woff),
            np.concatenate(Wf) if Wf else np.zeros(0))


def _plan(model, vertex_ids, linear_model: str, dtype, weights: str = "model") -> _Plan:
    """The cached :class:`_Plan` (``weights="full"``: all vertices, blend weights, for posing)."""
    if weights == "full":
        vertex_ids, linear_model = None, "blended"
    # keyed on every model array the plan reads (storage and in-place version): editing one in place, or assigning
    # a new tensor, rebuilds the plan instead of silently using the old one (``.data`` edits bypass the version)
    arrays = tuple((t.data_ptr(), t._version, tuple(t.shape), str(t.device), t.dtype) for t in
                   (model.weights, model.v_template, model.shapedirs, model.J_regressor, model.segments))
    key = (weights, None if vertex_ids is None else tuple(vertex_ids.tolist()), linear_model, dtype, arrays)
    cache = _PLANS.setdefault(model, {})
    if key in cache:
        return cache[key]
    tmpl, sd, W = model_arrays(model, vertex_ids, linear_model, dtype)
    n, dev = W.shape[0], W.device
    vi, jj = W.nonzero(as_tuple=True)  # row-major: sorted by vertex, then joint
    wv = W[vi, jj]
    t_i, t_j, t_l, t_w = [], [], [], []
    for d in range(int(torch.bincount(vi, minlength=1).max()) if vi.numel() else 0):  # all pairs j <= l per vertex
        a = torch.arange(vi.numel() - d, device=dev)
        ok = vi[a] == vi[a + d]
        a = a[ok]
        t_i.append(vi[a]), t_j.append(jj[a]), t_l.append(jj[a + d]), t_w.append(wv[a] * wv[a + d])
    t_i, t_j, t_l, t_w = (torch.cat(v) if v else torch.zeros(0, dtype=torch.long, device=dev) for v in
                          (t_i, t_j, t_l, t_w))
    order = torch.argsort(t_i, stable=True)
    t_i, t_j, t_l, t_w = t_i[order], t_j[order], t_l[order], t_w[order].to(dtype)
    pairs, t_p = torch.unique(t_j * J + t_l, return_inverse=True)
    def coo(r, c, v, shape):
        return torch.sparse_coo_tensor(torch.stack([r, c]), v, shape, check_invariants=True).coalesce()

    def ptr(idx):  # CSR row pointer of sorted row indices
        return np.concatenate([[0], np.cumsum(np.bincount(idx.cpu().numpy(), minlength=n))]).astype(np.int64)

    plan = _Plan(tmpl=tmpl.contiguous(), sd=sd.contiguous(), W_sp=coo(vi, jj, wv, (n, J)),
                 Wt_sp=coo(jj, vi, wv, (J, n)),
                 P_sp=coo(t_p, t_i, t_w, (len(pairs), n)), pj=pairs // J, pl=pairs % J,
                 vptr=ptr(vi), vj=jj.cpu().numpy(), vw=wv.double().cpu().numpy(),
                 groups=_groups(W.double().cpu().numpy(), pairs.cpu().numpy(), tmpl.double().cpu().numpy(),
                                sd.double().cpu().numpy()) if weights == "model" else (),
                 rest_joints=() if weights == "model" else (
                     _np(model.J_regressor.double() @ model.v_template.double()),
                     _np(torch.einsum("kn,ncl->kcl", model.J_regressor.double(), model.shapedirs.double())),
                     np.asarray(model.parents, dtype=np.int64)))
    cache[key] = plan
    return plan


def _xg(plan, beta, template: bool = True, shared: bool = False):
    r"""Shapes :math:`\bar x + \mathbf B \beta` (``template=False``: :math:`\mathbf B \beta`), kernels' group order.

    One GEMM for the whole batch instead of 3 nb multiply-adds per vertex inside the kernels (one
    torch thread, as all the glue: MKL's single-thread GEMM measured 3.5x faster than a 2-thread numba loop).

    Args:
        plan: the model plan (its ``groups`` give the group order).
        beta: ``[B, nb]`` shape coefficients.
        template: add the template :math:`\bar x`.
        shared: for the ``moments`` and ``refine`` kernels, which take one shape for the whole batch: when every
            row of ``beta`` is the same (a sequence's shared shape, or ``betas_init`` = None), the ``[1, 3, n]``
            of one row.

    Returns:
        ``[B, 3, n]`` (or ``[1, 3, n]``) vertex positions (or shape offsets), coordinates first.
    """
    if plan.xg is None:  # group-order template [3 n] and shape dirs [nb, 3 n], in the plan's dtype
        tmplT, sdT = plan.groups[0], plan.groups[1]
        plan.xg = (torch.from_numpy(tmplT.reshape(-1)).to(plan.tmpl.dtype),
                   torch.from_numpy(np.ascontiguousarray(sdT.transpose(1, 0, 2)).reshape(sdT.shape[1], -1)).to(
                       plan.tmpl.dtype))
    t0, sdg = plan.xg
    beta = beta.detach()  # (the fused kernels' operand: no autograd)
    if shared and one_shape(beta):
        beta = beta[:1]
    B, n = beta.shape[0], t0.shape[0] // 3
    out = buffer(B, 3 * n, dtype=sdg.dtype)  # [B, 3 n]
    if template:
        torch.addmm(t0, beta, sdg, out=out)
    else:
        torch.mm(beta, sdg, out=out)
    return out.view(B, 3, n)  # [B, 3 n] -> [B, 3, n]
