r"""Rotations: axis-angle (Rodrigues) <-> matrix, skew matrices, quaternions.

Conventions (used throughout ``pliks_ref``):

* column vectors, right-handed frames, radians;
* an axis-angle vector :math:`\omega \in \mathbb{R}^3` has angle :math:`\theta = \|\omega\|`
  and axis :math:`\omega / \theta`;
* quaternions are ``(w, x, y, z)``, scalar first;
* shapes are written with ``...`` for any number of leading batch dimensions.

All functions are pure, batched, differentiable and stable at :math:`\theta = 0` and
:math:`\theta = \pi` (no NaN values or NaN gradients there).
"""
from __future__ import annotations

import math

import torch

__all__ = [
    "perturb_rotations",
    "skew",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "matrix_to_quaternion",
    "quaternion_to_axis_angle",
    "rotation_angle",
    "random_rotations",
]


def _check_last(name: str, x: torch.Tensor, shape: tuple[int, ...]) -> None:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if tuple(x.shape[len(x.shape) - len(shape):]) != shape or x.dim() < len(shape):
        want = "[..., " + ", ".join(map(str, shape)) + "]"
        raise ValueError(f"{name} must have shape {want}, got {list(x.shape)}")
    if not x.is_floating_point():
        raise TypeError(f"{name} must be a floating-point tensor, got {x.dtype}")


def skew(v: torch.Tensor) -> torch.Tensor:
    r"""Skew-symmetric cross-product matrix :math:`[v]_\times`, so that :math:`[v]_\times u = v \times u`.

    .. math::
        [v]_\times = \begin{bmatrix} 0 & -v_z & v_y \\ v_z & 0 & -v_x \\ -v_y & v_x & 0 \end{bmatrix}

    This is the linearised rotation of the paper (Sec. 3.2): :math:`\Delta R \approx I + [\omega]_\times`.

    Args:
        v: ``[..., 3]`` vectors.

    Returns:
        ``[..., 3, 3]`` skew matrices.
    """
    _check_last("v", v, (3,))
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(v.shape + (3,))  # [..., 3, 3]


def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    r"""Rodrigues' formula: axis-angle vectors to rotation matrices.

    .. math::
        R = I + \frac{\sin\theta}{\theta}[\omega]_\times + \frac{1-\cos\theta}{\theta^2}[\omega]_\times^2,
        \qquad \theta = \|\omega\|

    Both coefficients are evaluated by their Taylor series for :math:`\theta^2 < 10^{-6}`, so the
    function and its gradient are exact and finite at :math:`\omega = 0`.

    Args:
        aa: ``[..., 3]`` axis-angle vectors (radians).

    Returns:
        ``[..., 3, 3]`` rotation matrices.
    """
    _check_last("aa", aa, (3,))
    theta2 = (aa * aa).sum(-1)  # [...]
    small = theta2 < 1e-6
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    a = torch.where(small, 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0, (1.0 - torch.cos(theta)) / theta2_safe)
    K = skew(aa)  # [..., 3, 3]
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand_as(K)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    r"""Rotation matrices to unit quaternions ``(w, x, y, z)`` with :math:`w \ge 0`.

    Uses Shepperd's method: of the four algebraically equivalent formulas (pivoting on
    :math:`w, x, y` or :math:`z`), each batch element takes the one with the largest pivot, so
    the result is well conditioned for every rotation, including angles near :math:`\pi`.

    Args:
        R: ``[..., 3, 3]`` rotation matrices.

    Returns:
        ``[..., 4]`` unit quaternions, scalar first, sign chosen so that ``w >= 0``.
    """
    _check_last("R", R, (3, 3))
    m = R.reshape(R.shape[:-2] + (9,))
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m.unbind(-1)
    # 4 * q_i^2 for the four pivots; clamp keeps sqrt differentiable.
    piv = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], dim=-1
    )  # [..., 4]
    s = piv.clamp_min(1e-12).sqrt()  # [..., 4] = 2|q_i|
    cands = torch.stack(
        [
            torch.stack([s[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], -1) / (2 * s[..., 0:1]),
            torch.stack([m21 - m12, s[..., 1] ** 2, m10 + m01, m02 + m20], -1) / (2 * s[..., 1:2]),
            torch.stack([m02 - m20, m10 + m01, s[..., 2] ** 2, m12 + m21], -1) / (2 * s[..., 2:3]),
            torch.stack([m10 - m01, m20 + m02, m21 + m12, s[..., 3] ** 2], -1) / (2 * s[..., 3:4]),
        ],
        dim=-2,
    )  # [..., 4 candidates, 4]
    best = piv.argmax(-1)  # [...]
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)  # [..., 4]
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    r"""Unit quaternions ``(w, x, y, z)`` to axis-angle vectors with angle in :math:`[0, \pi]`.

    .. math::
        \omega = \frac{2\,\mathrm{atan2}(\|v\|, w)}{\|v\|}\, v, \qquad q = (w, v)

    The factor is replaced by its series :math:`2/w\,(1 - \|v\|^2/(3w^2))` near :math:`v = 0`.

    Args:
        q: ``[..., 4]`` unit quaternions (scalar first).

    Returns:
        ``[..., 3]`` axis-angle vectors.
    """
    _check_last("q", q, (4,))
    q = torch.where(q[..., :1] < 0, -q, q)
    w, v = q[..., 0], q[..., 1:]
    n2 = (v * v).sum(-1)
    small = n2 < 1e-8
    n = torch.where(small, torch.ones_like(n2), n2).sqrt()
    w_safe = torch.where(small, w.clamp_min(1e-6), w)
    factor = torch.where(small, 2.0 / w_safe * (1.0 - n2 / (3.0 * w_safe * w_safe)), 2.0 * torch.atan2(n, w) / n)
    return factor[..., None] * v


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    r"""Rotation matrices to axis-angle vectors (the inverse of :func:`axis_angle_to_matrix`).

    Goes through :func:`matrix_to_quaternion` (Shepperd) and :func:`quaternion_to_axis_angle`,
    which keeps it accurate and differentiable near :math:`\theta = 0` and :math:`\theta = \pi`
    (where the usual :math:`\arccos((\mathrm{tr}R - 1)/2)` formula loses all precision).

    Args:
        R: ``[..., 3, 3]`` rotation matrices.

    Returns:
        ``[..., 3]`` axis-angle vectors with :math:`\|\omega\| \in [0, \pi]`.
    """
    return quaternion_to_axis_angle(matrix_to_quaternion(R))


def rotation_angle(R1: torch.Tensor, R2: torch.Tensor | None = None) -> torch.Tensor:
    r"""Geodesic angle :math:`\angle(R_1, R_2) = \|\log(R_1^\top R_2)\|` in radians (of ``R1`` alone if ``R2`` is None).

    Args:
        R1: ``[..., 3, 3]`` rotation matrices.
        R2: optional ``[..., 3, 3]`` rotation matrices.

    Returns:
        ``[...]`` angles in :math:`[0, \pi]`.
    """
    Rd = R1 if R2 is None else R1.transpose(-1, -2) @ R2
    return matrix_to_axis_angle(Rd).norm(dim=-1)


def random_rotations(shape: tuple[int, ...], max_angle: float | None = None, *, generator: torch.Generator | None = None,
                     dtype: torch.dtype = torch.float64, device: str | torch.device = "cpu") -> torch.Tensor:
    r"""Random rotations: uniform on SO(3), or a uniform random axis with angle exactly ``max_angle``.

    Args:
        shape: batch shape ``(...)``.
        max_angle: None for Haar-uniform rotations; otherwise every rotation has this angle
            (radians) about a uniformly random axis (used to perturb rotations by a fixed amount).
        generator: optional ``torch.Generator`` for reproducibility.

    Returns:
        ``[..., 3, 3]`` rotation matrices.
    """
    if max_angle is None:
        q = torch.randn(tuple(shape) + (4,), generator=generator, dtype=dtype, device=device)
        q = q / q.norm(dim=-1, keepdim=True)
        w, x, y, z = q.unbind(-1)
        R = torch.stack([
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)
        return R.reshape(tuple(shape) + (3, 3))
    axis = torch.randn(tuple(shape) + (3,), generator=generator, dtype=dtype, device=device)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    return axis_angle_to_matrix(axis * max_angle)


def perturb_rotations(R: torch.Tensor, degrees: float, seed: int = 0) -> torch.Tensor:
    r"""Every rotation of ``R`` turned by exactly ``degrees`` about its own random axis (seeded, left-multiplied).

    .. math::
        R'_k = \mathrm{Rodrigues}(\theta\, a_k)\, R_k, \qquad \theta = \text{degrees} \cdot \pi / 180,\;
        a_k \sim \mathrm{Uniform}(S^2)

    so the angle between :math:`R'_k` and :math:`R_k` is exactly :math:`\theta` (a controlled init error for the
    solvers; the axes are drawn on the CPU and moved to ``R``'s device).

    Args:
        R: ``[..., 3, 3]`` rotations.
        degrees: the perturbation angle (degrees, >= 0).
        seed: seed of the axes.

    Returns:
        ``[..., 3, 3]`` rotations, ``R``'s dtype and device.
    """
    if not degrees >= 0:
        raise ValueError(f"degrees must be >= 0, got {degrees}")
    g = torch.Generator().manual_seed(seed)
    D = random_rotations(R.shape[:-2], math.radians(degrees), generator=g, dtype=R.dtype)
    return D.to(R.device) @ R
