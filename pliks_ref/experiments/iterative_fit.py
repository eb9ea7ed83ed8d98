r"""Iterative baseline: fit pose, shape and translation to 2D vertex projections by gradient descent (SMPLify-style).

The objective is the one PLIKS solves in closed form per pass, written as a nonlinear least
squares problem over the simplified SMPL (no pose blend shapes) and minimised iteratively:

.. math::
    \min_{\theta, \beta, t}\ \frac{1}{n}\sum_i \big\|\pi\big(\hat K, X_i(\theta, \beta) + t\big) - u_i\big\|^2
    \;+\; \omega_\beta \|\beta\|^2 \;+\; \omega_{prior} E_{prior}(\theta)

(:math:`\pi` the perspective projection in the pixels of :math:`\hat K`, mean over the used vertices,
in px²). As strong as is fair:

* **staged** like SMPLify: ``stage1_iters`` iterations on the root orientation and translation
  only (the camera-facing problem), then everything;
* a **good depth init**: :func:`init_translation` solves for the translation that best fits the
  initial pose linearly (the DLT rows of PLIKS with the pose fixed), exact for the right pose;
* **L-BFGS** with a strong-Wolfe line search (``method="lbfgs"``, float64), or **Adam** with
  per-group step sizes (radians, betas, metres) decayed exponentially over ``max_iters``.

Used by ``pliks_ref.experiments.baselines`` and reusable by solver benchmarks.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch

from ..pose_prior import prior_energy

__all__ = ["IterativeFitResult", "init_translation", "fit_iterative"]


@dataclass
class IterativeFitResult:
    """Result of :func:`fit_iterative`.

    Attributes:
        pose: ``[B, 24, 3]`` relative axis-angle; betas: ``[B, nb]``; transl: ``[B, 3]``.
        verts: ``[B, N, 3]``, joints: ``[B, 24, 3]`` of the fitted simplified model.
        time_s: wall time of the optimisation (history evaluation excluded).
        iters: optimiser iterations; evals: objective evaluations (L-BFGS line search included).
        loss: final objective (px²).
        history: dicts ``{"iter", "time_s", "loss", "mpjpe"}`` every ``record_every`` iterations
            (``mpjpe`` in mm, root-aligned, only when ``gt_joints`` is given).
    """

    pose: torch.Tensor
    betas: torch.Tensor
    transl: torch.Tensor
    verts: torch.Tensor
    joints: torch.Tensor
    time_s: float
    iters: int
    evals: int
    loss: float
    history: list = field(default_factory=list)


def _proj(X: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    return (K[:, None, :2] @ X[..., None])[..., 0] / X[..., 2:]  # [B, n, 2]


def init_translation(model, uv: torch.Tensor, K: torch.Tensor, pose: torch.Tensor, betas: torch.Tensor,
                     vertex_ids: torch.Tensor | None = None) -> torch.Tensor:
    r"""Translation ``[B, 3]`` that best fits ``uv`` for a fixed pose and shape (linear least squares).

    .. math::
        (\hat K_r - u_{ir} e_3)^\top (X_i + t) = 0 \quad (r = 0, 1) \;\Rightarrow\; 2n \text{ rows, 3 unknowns}

    Args:
        model: body model; uv: ``[B, n, 2]``; K: ``[B, 3, 3]``; pose: ``[B, 24, 3]``; betas: ``[B, nb]``.
        vertex_ids: optional ``[n]`` indices of the vertices in ``uv``.
    """
    X = model(betas=betas, pose=pose, pose_blendshapes=False).verts
    X = X if vertex_ids is None else X[:, vertex_ids]
    e3 = torch.tensor([0.0, 0.0, 1.0], dtype=uv.dtype)
    q = (K[:, None, :2, :] - uv[..., None] * e3).reshape(uv.shape[0], -1, 3)  # [B, 2n, 3]
    b = -(q * X.repeat_interleave(2, dim=1)).sum(-1)  # [B, 2n]
    return torch.linalg.lstsq(q, b[..., None]).solution[..., 0]


def fit_iterative(model, uv: torch.Tensor, K: torch.Tensor, pose_init: torch.Tensor,
                  betas_init: torch.Tensor | None = None, transl_init: torch.Tensor | None = None,
                  method: str = "lbfgs", max_iters: int = 1000, stage1_iters: int = 20, lr: dict | None = None,
                  w_beta: float = 0.0, tol_loss: float = 1e-14, vertex_ids: torch.Tensor | None = None,
                  gt_joints: torch.Tensor | None = None, record_every: int = 10,
                  time_limit_s: float | None = None, history_size: int = 100, w_prior: float = 0.0,
                  pose_prior: torch.Tensor | None = None) -> IterativeFitResult:
    r"""Fit :math:`(\theta, \beta, t)` to 2D vertex projections iteratively (module docstring).

    For ``B > 1`` the objective is the batch sum (L-BFGS then couples the line searches: time one
    body per call to compare with a per-body solver).

    Args:
        model: body model (its dtype is used; float64 for sub-mm fits).
        uv: ``[B, n, 2]`` pixels of the used vertices in the image of ``K``.
        K: ``[B, 3, 3]`` intrinsics (the crop's :math:`\hat K`).
        pose_init: ``[B, 24, 3]`` initial relative axis-angle (e.g. ARE's, via ``world_to_relative``).
        betas_init: ``[B, nb]`` (default zeros); transl_init: ``[B, 3]`` (default :func:`init_translation`).
        method: ``"lbfgs"`` or ``"adam"``.
        max_iters: optimiser iterations in total (stage 1 included).
        stage1_iters: iterations on root orientation + translation only.
        lr: Adam step sizes ``{"pose": rad, "betas": ..., "transl": ...}`` (default 0.005 / 0.02 / 0.002,
            tuned on one body; "transl" is the step of the ray parameters ``(a, b, log z)``), decayed
            x0.01 over ``max_iters``; L-BFGS uses lr 1 with the line search.
        w_beta: shape prior weight (px² per unit β²).
        tol_loss: stop when the objective (px²) drops below it.
        vertex_ids: optional ``[n]`` vertex indices of ``uv`` (default all).
        gt_joints: ``[B, 24, 3]`` to record MPJPE in ``history`` (not timed).
        record_every: history interval (iterations).
        time_limit_s: stop after this much optimisation time.
        history_size: L-BFGS memory.
        w_prior: weight of the joint-range pose prior :func:`pliks_ref.pose_prior.prior_energy` (px² per unit, per
            body, as ``solve``'s ``w_prior`` in image units); pose_prior: ``[B, 24, 3]`` its target (None: zeros).

    Returns:
        :class:`IterativeFitResult`.
    """
    if method not in ("lbfgs", "adam"):
        raise ValueError(f"method must be 'lbfgs' or 'adam', got {method!r}")
    B, dt = uv.shape[0], model.dtype
    uv, K = uv.to(dt), K.to(dt)
    pose_init = pose_init.to(dt)
    betas0 = torch.zeros(B, model.num_betas, dtype=dt) if betas_init is None else betas_init.to(dt)
    with torch.no_grad():
        t0 = (init_translation(model, uv, K, pose_init, betas0, vertex_ids) if transl_init is None
              else transl_init.to(dt))
    root = pose_init[:, :1].clone().requires_grad_(True)
    body = pose_init[:, 1:].clone().requires_grad_(True)
    betas = betas0.clone().requires_grad_(True)
    # translation along the root's viewing ray: t = exp(s) * [a, b, 1] (moving s keeps the root's pixel fixed,
    # which decouples depth from image position; only the depth-vs-size valley is left)
    ab = (t0[:, :2] / t0[:, 2:]).clone().requires_grad_(True)
    logz = t0[:, 2:].log().clone().requires_grad_(True)
    idx = slice(None) if vertex_ids is None else vertex_ids

    def transl_of():
        return logz.exp() * torch.cat([ab, torch.ones_like(logz)], -1)  # [B, 3]

    def forward():
        return model(betas=betas, pose=torch.cat([root, body], 1), transl=transl_of(), pose_blendshapes=False)

    def objective():
        X = forward().verts[:, idx]
        loss = ((_proj(X, K) - uv) ** 2).sum(-1).mean(-1).sum()
        if w_prior > 0:
            loss = loss + w_prior * prior_energy(torch.cat([root, body], 1), pose_prior).sum()
        return loss + w_beta * (betas ** 2).sum() if w_beta > 0 else loss

    lr = {"pose": 0.005, "betas": 0.02, "transl": 0.002} | (lr or {})
    history, state = [], {"evals": 0, "iters": 0, "time": 0.0, "loss": float("inf")}

    def record():
        if gt_joints is None and not record_every:
            return
        with torch.no_grad():
            h = {"iter": state["iters"], "time_s": state["time"], "loss": state["loss"]}
            if gt_joints is not None:
                j = forward().joints
                h["mpjpe"] = ((j - j[:, :1]) - (gt_joints - gt_joints[:, :1])).norm(dim=-1).mean().item() * 1000
            history.append(h)

    def make_opt(params):
        if method == "lbfgs":
            return torch.optim.LBFGS(params, lr=1.0, max_iter=record_every, history_size=history_size,
                                     line_search_fn="strong_wolfe", tolerance_grad=1e-15, tolerance_change=1e-20)
        groups = [{"params": [p], "lr": lr[k]} for p, k in zip(params, _names(params))]
        return torch.optim.Adam(groups)

    def _names(params):
        return ["pose" if p is root or p is body else "betas" if p is betas else "transl" for p in params]

    gamma = 0.01 ** (1.0 / max(max_iters, 1))
    record()
    for stage, params in ((1, [root, ab, logz]), (2, [root, body, betas, ab, logz])):
        end = min(stage1_iters, max_iters) if stage == 1 else max_iters
        opt = make_opt(params)
        while state["iters"] < end and state["loss"] > tol_loss:
            if time_limit_s is not None and state["time"] > time_limit_s:
                break
            tic = time.perf_counter()
            if method == "lbfgs":
                def closure():
                    opt.zero_grad()
                    loss = objective()
                    loss.backward()
                    state["evals"] += 1
                    return loss
                opt.param_groups[0]["max_iter"] = min(record_every, end - state["iters"])
                n0 = opt.state[params[0]].get("n_iter", 0)
                loss = opt.step(closure)
                n1 = opt.state[params[0]].get("n_iter", 0)
                state["iters"] += max(n1 - n0, 1)
                state["loss"] = float(loss.detach())
                if n1 == n0:  # converged / no progress
                    state["time"] += time.perf_counter() - tic
                    break
            else:
                for _ in range(min(record_every, end - state["iters"])):
                    opt.zero_grad()
                    loss = objective()
                    loss.backward()
                    opt.step()
                    for g in opt.param_groups:
                        g["lr"] *= gamma
                    state["evals"] += 1
                    state["iters"] += 1
                state["loss"] = float(loss.detach())
            state["time"] += time.perf_counter() - tic
            record()
    with torch.no_grad():
        out = forward()
        final = float(objective())
    return IterativeFitResult(pose=torch.cat([root, body], 1).detach(), betas=betas.detach(),
                              transl=transl_of().detach(),
                              verts=out.verts.detach(), joints=out.joints.detach(), time_s=state["time"],
                              iters=state["iters"], evals=state["evals"], loss=final, history=history)
