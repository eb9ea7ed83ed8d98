r"""Pinhole cameras: projection, crop-aware intrinsics, back-projection (paper Eq. 2).

Conventions: OpenCV camera frame (x right, y down, z forward, metres), pixel coordinates
``(u, v)`` with ``u`` to the right and ``v`` down, integer values at pixel centres (the
``cv2.warpAffine`` convention). Intrinsics ``K`` are ``[..., 3, 3]`` with last row ``[0, 0, 1]``:

.. math::
    K = \begin{bmatrix} f_x & s & c_x \\ 0 & f_y & c_y \\ 0 & 0 & 1 \end{bmatrix}, \qquad
    \begin{bmatrix} u \\ v \\ 1 \end{bmatrix} \simeq K X .

Which K: the *full-image* K is the camera's; the *crop* :math:`\hat K` (the paper's
:math:`\mathbf{\hat K}`, Sec. 3.2) is the full-image K composed with the crop's affine pixel
map :math:`H` (crop, rotate, resize): :math:`\hat K = H K`. For an axis-aligned crop
:math:`\hat K` is again upper triangular. For a *rotated* crop the top-left 2x2 block is no
longer triangular (:math:`\hat K_{10} \neq 0`); it is still an exact pinhole camera, and
:func:`split_inplane_rotation` factors it as :math:`\hat K = K' R_z(\varphi)` (an upper
triangular K' times a rotation about the optical axis), i.e. a rotated crop is the same
camera rolled about its z axis. :func:`project` and PLIKS' DLT rows use the general form, so
either :math:`\hat K` or ``(K', rotate the points by R_z)`` gives the same pixels.

Derived in ``notebooks/02_are_kabsch.ipynb`` §7 (crop intrinsics, rotated crops, Eq. 2).
"""
from __future__ import annotations

import math
from typing import Sequence

import torch

__all__ = [
    "check_intrinsics",
    "project",
    "backproject",
    "crop_matrix",
    "crop_intrinsics",
    "split_inplane_rotation",
    "intrinsics",
    "intrinsics_from_fov",
    "default_intrinsics",
    "FIXED_FOCAL_224",
    "fixed_intrinsics",
]


def _check_tensor(name: str, x: torch.Tensor, tail: tuple[int, ...]) -> None:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if not x.is_floating_point():
        raise TypeError(f"{name} must be a floating-point tensor, got {x.dtype}")
    if x.dim() < len(tail) or tuple(x.shape[x.dim() - len(tail):]) != tail:
        want = "[..., " + ", ".join(map(str, tail)) + "]"
        raise ValueError(f"{name} must have shape {want}, got {list(x.shape)}")
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or inf")


def check_intrinsics(K: torch.Tensor, name: str = "K", atol: float = 1e-6) -> None:
    """Raise a clear error unless ``K`` is a finite ``[..., 3, 3]`` tensor with last row ``[0, 0, 1]``.

    Args:
        K: ``[..., 3, 3]`` intrinsics.
        name: argument name used in the error message.
        atol: tolerance on the last row.
    """
    _check_tensor(name, K, (3, 3))
    last = K[..., 2, :]
    want = torch.tensor([0.0, 0.0, 1.0], dtype=K.dtype, device=K.device)
    if not torch.allclose(last, want.expand_as(last), atol=atol, rtol=0):
        raise ValueError(f"{name} must have last row [0, 0, 1] (an affine pixel map, no projective crop), "
                         f"got e.g. {last.reshape(-1, 3)[0].tolist()}")
    det = K[..., 0, 0] * K[..., 1, 1] - K[..., 0, 1] * K[..., 1, 0]
    if (det.abs() <= 0).any():
        raise ValueError(f"{name} is singular (top-left 2x2 block has zero determinant)")


def project(points: torch.Tensor, K: torch.Tensor, eps: float = 0.0) -> torch.Tensor:
    r"""Perspective projection of camera-frame points to pixels.

    .. math::
        \begin{bmatrix} u \\ v \end{bmatrix} = \frac{(K X)_{0:2}}{(K X)_2} = \frac{(K X)_{0:2}}{Z}

    Args:
        points: ``[..., N, 3]`` points in the camera frame (metres, z forward).
        K: ``[..., 3, 3]`` intrinsics with last row ``[0, 0, 1]`` (broadcast over ``N``).
        eps: if > 0, depths are clamped to ``>= eps`` (for plotting behind-camera points);
            the default 0 divides by the raw depth.

    Returns:
        ``[..., N, 2]`` pixel coordinates.
    """
    _check_tensor("points", points, (3,))
    if points.dim() < 2:
        raise ValueError(f"points must have shape [..., N, 3], got {list(points.shape)}")
    check_intrinsics(K)
    p = (K[..., None, :, :] @ points[..., None])[..., 0]  # [..., N, 3]
    z = p[..., 2:]
    if eps > 0:
        z = z.clamp_min(eps)
    return p[..., :2] / z


def backproject(uvd: torch.Tensor, K: torch.Tensor, depth_offset: torch.Tensor | float = 0.0) -> torch.Tensor:
    r"""Lift pixels with root-relative depth to camera-frame points (paper Eq. 2).

    .. math::
        X = K^{-1} \begin{bmatrix} u & v & 1 \end{bmatrix}^\top \cdot (d + c_d)

    Because K's last row is ``[0, 0, 1]``, the returned depth ``Z`` equals ``d + c_d`` exactly.

    Args:
        uvd: ``[..., N, 3]`` pixels ``(u, v)`` and root-relative depth ``d`` (metres).
        K: ``[..., 3, 3]`` intrinsics of the image the pixels live in (the crop's :math:`\hat K`
            for network outputs).
        depth_offset: the root depth :math:`c_d`: a float or a ``[...]`` tensor (one per batch element).

    Returns:
        ``[..., N, 3]`` camera-frame points.
    """
    _check_tensor("uvd", uvd, (3,))
    if uvd.dim() < 2:
        raise ValueError(f"uvd must have shape [..., N, 3], got {list(uvd.shape)}")
    check_intrinsics(K)
    c = torch.as_tensor(depth_offset, dtype=uvd.dtype, device=uvd.device)
    if not torch.isfinite(c).all():
        raise ValueError("depth_offset contains NaN or inf")
    uv1 = torch.cat([uvd[..., :2], torch.ones_like(uvd[..., :1])], dim=-1)  # [..., N, 3]
    rays = torch.linalg.solve(K[..., None, :, :], uv1[..., None])[..., 0]  # [..., N, 3], rays[..., 2] == 1
    return rays * (uvd[..., 2:] + c[..., None, None])


def _as_pair(x: torch.Tensor | float | Sequence[float], name: str, dtype, device) -> torch.Tensor:
    """A scalar / ``[...]`` -> ``[..., 2]`` (same value twice); a ``[..., 2]`` stays."""
    t = torch.as_tensor(x, dtype=dtype, device=device)
    if not torch.isfinite(t).all():
        raise ValueError(f"{name} contains NaN or inf")
    if (t <= 0).any():
        raise ValueError(f"{name} must be > 0, got min {t.min().item()}")
    return t[..., None].expand(t.shape + (2,)) if (t.dim() == 0 or t.shape[-1] != 2) else t


def crop_matrix(bbox_center: torch.Tensor, bbox_size: torch.Tensor | float, out_size: int | Sequence[int],
                rotation: torch.Tensor | float = 0.0) -> torch.Tensor:
    r"""The affine pixel map :math:`H` of a (rotated) crop + resize, as a ``[..., 3, 3]`` matrix.

    .. math::
        p' = S\, R(-\varphi)\,(p - c) + \tfrac{1}{2} o, \qquad
        S = \mathrm{diag}(o_w / b_w,\; o_h / b_h), \quad
        R(\varphi) = \begin{bmatrix} \cos\varphi & -\sin\varphi \\ \sin\varphi & \cos\varphi \end{bmatrix}

    The window of size ``bbox_size`` centred on ``bbox_center`` maps onto the ``out_size``
    output (its centre to the output's centre). ``rotation`` :math:`\varphi` follows OpenCV's
    ``getRotationMatrix2D``: positive = the *content* turns counter-clockwise on screen (the
    window turns clockwise). ``H[:2]`` is exactly the matrix to pass to ``cv2.warpAffine``
    for a square crop (``S`` isotropic).

    Args:
        bbox_center: ``[..., 2]`` window centre in full-image pixels.
        bbox_size: window side in pixels: a float, ``[...]`` (square, one per crop) or, with the
            same shape as ``bbox_center``, ``[..., 2]`` (width, height).
        out_size: output side ``int`` or ``(width, height)``.
        rotation: ``float`` or ``[...]`` radians.

    Returns:
        ``[..., 3, 3]`` matrix with last row ``[0, 0, 1]``.
    """
    _check_tensor("bbox_center", bbox_center, (2,))
    dtype, device = bbox_center.dtype, bbox_center.device
    size = torch.as_tensor(bbox_size, dtype=dtype, device=device)
    if size.dim() > 0 and size.shape == bbox_center.shape:
        pass  # [..., 2] (width, height) per crop
    elif size.dim() == 0 or size.shape == bbox_center.shape[:-1]:
        size = size[..., None].expand(size.shape + (2,))  # square crops, [..., 2]
    else:
        raise ValueError(f"bbox_size must be a float, [...] = {list(bbox_center.shape[:-1])} (square) or "
                         f"[..., 2] = {list(bbox_center.shape)} (width, height), got {list(size.shape)}")
    size = _as_pair(size, "bbox_size", dtype, device)  # [..., 2]
    out = _as_pair(out_size if isinstance(out_size, (int, float)) else list(out_size), "out_size", dtype, device)
    phi = torch.as_tensor(rotation, dtype=dtype, device=device)
    if not torch.isfinite(phi).all():
        raise ValueError("rotation contains NaN or inf")
    batch = torch.broadcast_shapes(bbox_center.shape[:-1], size.shape[:-1], out.shape[:-1], phi.shape)
    c, s = torch.cos(phi).expand(batch), torch.sin(phi).expand(batch)
    scale = (out / size).expand(batch + (2,))  # [..., 2]
    # R(-phi) = [[c, s], [-s, c]], rows scaled by S
    A = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], -2) * scale[..., :, None]  # [..., 2, 2]
    shift = 0.5 * out.expand(batch + (2,)) - (A @ bbox_center.expand(batch + (2,))[..., None])[..., 0]  # [..., 2]
    H = torch.zeros(batch + (3, 3), dtype=dtype, device=device)
    H[..., :2, :2] = A
    H[..., :2, 2] = shift
    H[..., 2, 2] = 1
    return H


def crop_intrinsics(K: torch.Tensor, bbox_center: torch.Tensor, bbox_size: torch.Tensor | float,
                    out_size: int | Sequence[int], rotation: torch.Tensor | float = 0.0) -> torch.Tensor:
    r"""Intrinsics :math:`\hat K = H K` of a crop (+ resize, + in-plane rotation) of the full image.

    .. math::
        \hat K = H K, \qquad H = \texttt{crop\_matrix}(c, b, o, \varphi)

    All terms are kept (skew and the rotation's off-diagonal entries): the result is a full
    3x3 with last row ``[0, 0, 1]``. With ``rotation != 0``, :math:`\hat K_{10} \neq 0`; see
    :func:`split_inplane_rotation` to write it as an upper-triangular K times a roll about z.
    (The official PLIKS code keeps only ``f`` and ``c`` and is wrong for rotated crops.)

    Args:
        K: ``[..., 3, 3]`` full-image intrinsics.
        bbox_center, bbox_size, out_size, rotation: as in :func:`crop_matrix`.

    Returns:
        ``[..., 3, 3]`` crop intrinsics: ``project(X, crop_intrinsics(K, ...)) == H (project(X, K))``.
    """
    check_intrinsics(K)
    H = crop_matrix(bbox_center.to(K.dtype), bbox_size, out_size, rotation)
    return H @ K


def split_inplane_rotation(K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Factor a general affine intrinsics as :math:`K = K' R_z(\varphi)` with K' upper triangular.

    .. math::
        K = \begin{bmatrix} M & p \\ 0 & 1 \end{bmatrix}, \quad
        M = U\, R_2(\varphi), \quad \varphi = \mathrm{atan2}(K_{10}, K_{11}), \quad
        K' = \begin{bmatrix} U & p \\ 0 & 1 \end{bmatrix}, \quad
        R_z = \begin{bmatrix} R_2(\varphi) & 0 \\ 0 & 1 \end{bmatrix}

    So projecting ``X`` with ``K`` equals projecting ``R_z X`` with ``K'`` (the crop is the same
    camera rolled about its optical axis). ``K'`` has positive ``f_y``.

    Args:
        K: ``[..., 3, 3]`` intrinsics, last row ``[0, 0, 1]``.

    Returns:
        ``(K_upper [..., 3, 3], R_z [..., 3, 3])``.
    """
    check_intrinsics(K)
    phi = torch.atan2(K[..., 1, 0], K[..., 1, 1])  # [...]
    c, s = torch.cos(phi), torch.sin(phi)
    Rz = torch.zeros_like(K)
    Rz[..., 0, 0], Rz[..., 0, 1], Rz[..., 1, 0], Rz[..., 1, 1], Rz[..., 2, 2] = c, -s, s, c, 1
    Ku = K @ Rz.transpose(-1, -2)
    Ku = torch.cat([Ku[..., :1, :], torch.cat([torch.zeros_like(Ku[..., 1:2, :1]), Ku[..., 1:2, 1:]], -1),
                    Ku[..., 2:, :]], dim=-2)  # [..., 3, 3]; K'_10 is 0 up to round-off, set exactly
    return Ku, Rz


def intrinsics(fx, fy, cx, cy, skew: float = 0.0, *, dtype: torch.dtype = torch.float64,
               device: str | torch.device = "cpu") -> torch.Tensor:
    r"""Build :math:`K = [[f_x, s, c_x], [0, f_y, c_y], [0, 0, 1]]` from floats or ``[...]`` tensors.

    Returns:
        ``[..., 3, 3]`` intrinsics.
    """
    vals = [torch.as_tensor(v, dtype=dtype, device=device) for v in (fx, fy, cx, cy, skew)]
    shape = torch.broadcast_shapes(*[v.shape for v in vals])
    fx, fy, cx, cy, s = [v.expand(shape) for v in vals]
    K = torch.zeros(shape + (3, 3), dtype=dtype, device=device)
    K[..., 0, 0], K[..., 0, 1], K[..., 0, 2], K[..., 1, 1], K[..., 1, 2], K[..., 2, 2] = fx, s, cx, fy, cy, 1
    if not torch.isfinite(K).all() or (fx <= 0).any() or (fy <= 0).any():
        raise ValueError("intrinsics need finite values and fx, fy > 0")
    return K


def intrinsics_from_fov(width: int, height: int, fov: float, axis: str = "horizontal", *,
                        dtype: torch.dtype = torch.float64, device: str | torch.device = "cpu") -> torch.Tensor:
    r"""Full-image K from a field of view, principal point at the image centre.

    .. math::
        f = \frac{L/2}{\tan(\mathrm{fov}/2)}, \quad L = W \text{ (horizontal)}, H \text{ (vertical)}
        \text{ or } \sqrt{W^2 + H^2} \text{ (diagonal)}, \qquad c = \left(\tfrac{W}{2}, \tfrac{H}{2}\right)

    Args:
        width, height: image size in pixels.
        fov: field of view in radians, in ``(0, pi)``.
        axis: ``"horizontal"``, ``"vertical"`` or ``"diagonal"``.

    Returns:
        ``[3, 3]`` intrinsics (square pixels, no skew).
    """
    if not (0 < fov < math.pi):
        raise ValueError(f"fov must be in (0, pi) radians, got {fov}")
    if width <= 0 or height <= 0:
        raise ValueError(f"width and height must be > 0, got {width}x{height}")
    L = {"horizontal": width, "vertical": height, "diagonal": math.hypot(width, height)}.get(axis)
    if L is None:
        raise ValueError(f"axis must be 'horizontal', 'vertical' or 'diagonal', got {axis!r}")
    f = 0.5 * L / math.tan(0.5 * fov)
    return intrinsics(f, f, width / 2, height / 2, dtype=dtype, device=device)


def default_intrinsics(width: int, height: int, focal: float | None = None, *, dtype: torch.dtype = torch.float64,
                       device: str | torch.device = "cpu") -> torch.Tensor:
    r"""Full-image K when the camera is unknown: :math:`f = \sqrt{W^2 + H^2}` (CLIFF's heuristic,
    a diagonal FOV of about 53°) unless ``focal`` is given (the paper uses ``focal=1000``),
    principal point at the image centre.

    Returns:
        ``[3, 3]`` intrinsics.
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"width and height must be > 0, got {width}x{height}")
    f = math.hypot(width, height) if focal is None else float(focal)
    return intrinsics(f, f, width / 2, height / 2, dtype=dtype, device=device)


FIXED_FOCAL_224 = 1000.0  # paper Eq. 2: "an intrinsic matrix with fixed focal length of 1000" (224 px crops)


def fixed_intrinsics(size: int, focal_224: float = FIXED_FOCAL_224, batch: int | None = None, *,
                     dtype: torch.dtype = torch.float64, device: str | torch.device | None = None) -> torch.Tensor:
    r"""Eq. 2's fixed crop camera (focal 1000 on 224 px crops, scaled with the crop; principal point at the centre).

    .. math::
        K_f = \begin{bmatrix} f & 0 & S/2 \\ 0 & f & S/2 \\ 0 & 0 & 1 \end{bmatrix}, \qquad f = f_{224}\, S / 224

    Args:
        size: crop side :math:`S` in pixels, a positive int.
        focal_224: focal length for a 224 px crop (default 1000, Eq. 2).
        batch: if given, expand to ``[batch, 3, 3]``.

    Returns:
        ``[3, 3]`` (or ``[batch, 3, 3]``).
    """
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise ValueError(f"size must be a positive int (pixels), got {size!r}")
    f = focal_224 * size / 224.0
    K = torch.tensor([[f, 0.0, size / 2], [0.0, f, size / 2], [0.0, 0.0, 1.0]], dtype=dtype, device=device)
    return K if batch is None else K.expand(batch, 3, 3)
