r"""A small z-buffer triangle rasteriser (numba) with Gouraud/Lambert shading, plus the cheap
appearance model of the synthetic training set: clothing colours, procedural backgrounds, and
mild photometric augmentation.

Camera and pixel conventions are :mod:`pliks_ref.camera`'s: OpenCV camera frame (x right, y down,
z forward), a pixel ``(x, y)`` is the unit square *centred* on the integer point ``(x, y)`` (the
``cv2.warpAffine`` convention), so a vertex projected by :func:`pliks_ref.camera.project` to
``(u, v)`` lands in pixel ``(round(u), round(v))``. The rasteriser samples each triangle at the
integer pixel centres, so the rendered silhouette and ``project(verts, K)`` agree.

Shading (per vertex, then interpolated across each triangle with perspective-correct barycentrics):

.. math::
    n_i = \frac{\sum_{f \ni i} (x_1 - x_0) \times (x_2 - x_0)}{\lVert \cdot \rVert}, \qquad
    c_i = a_i \left(\alpha + (1 - \alpha)\max(0,\, n_i \cdot \ell)\right)

with albedo :math:`a_i`, ambient :math:`\alpha` and unit light direction :math:`\ell` (camera
frame, pointing *from* the surface *towards* the light; the face normals are the right-handed
``(x1 - x0) x (x2 - x0)``, outward for SMPL-format meshes).
"""
from __future__ import annotations

import math

import cv2
import numba
import numpy as np
import torch

from ...mesh import as_numpy, check_mesh, vertex_normals

__all__ = ["vertex_normals", "shade_vertices", "render_mesh", "clothing_colors", "random_background",
           "augment_image", "random_light"]


# ---------------------------------------------------------------------------- numba kernels
@numba.njit(cache=True)
def _raster_kernel(verts, faces, K, colors, W, H, image, depth, mask):
    """Z-buffer rasterisation of ``faces`` into ``image [H, W, 3]`` (float), ``depth``, ``mask``.

    Pixels are sampled at integer centres; a pixel is covered when all three edge functions
    (signed twice-areas) have the triangle's sign (>= 0 after orienting). Colours are interpolated
    with perspective-correct barycentrics; the depth test uses the screen-linear 1/z.
    """
    N = verts.shape[0]
    uv = np.empty((N, 2))
    iz = np.empty(N)
    for i in range(N):
        x, y, z = verts[i, 0], verts[i, 1], verts[i, 2]
        if z > 1e-6:
            uv[i, 0] = (K[0, 0] * x + K[0, 1] * y + K[0, 2] * z) / z
            uv[i, 1] = (K[1, 0] * x + K[1, 1] * y + K[1, 2] * z) / z
            iz[i] = 1.0 / z
        else:
            iz[i] = -1.0  # marks a vertex at/behind the camera: its triangles are skipped
    invd = np.zeros((H, W))  # stored 1/z (0 = empty)
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        if iz[a] <= 0 or iz[b] <= 0 or iz[c] <= 0:
            continue
        x0, y0, x1, y1, x2, y2 = uv[a, 0], uv[a, 1], uv[b, 0], uv[b, 1], uv[c, 0], uv[c, 1]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if abs(area) < 1e-12:
            continue
        xmin = max(int(math.ceil(min(x0, x1, x2))), 0)
        xmax = min(int(math.floor(max(x0, x1, x2))), W - 1)
        ymin = max(int(math.ceil(min(y0, y1, y2))), 0)
        ymax = min(int(math.floor(max(y0, y1, y2))), H - 1)
        if xmin > xmax or ymin > ymax:
            continue
        inv_area = 1.0 / area
        for py in range(ymin, ymax + 1):
            for px in range(xmin, xmax + 1):
                w0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) * inv_area
                w1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) * inv_area
                w2 = 1.0 - w0 - w1
                if w0 < 0 or w1 < 0 or w2 < 0:
                    continue
                q = w0 * iz[a] + w1 * iz[b] + w2 * iz[c]  # 1/z is linear in screen space
                if q <= invd[py, px]:
                    continue
                invd[py, px] = q
                p0, p1, p2 = w0 * iz[a] / q, w1 * iz[b] / q, w2 * iz[c] / q  # perspective-correct
                for ch in range(3):
                    image[py, px, ch] = p0 * colors[a, ch] + p1 * colors[b, ch] + p2 * colors[c, ch]
                mask[py, px] = True
    for py in range(H):
        for px in range(W):
            if invd[py, px] > 0:
                depth[py, px] = 1.0 / invd[py, px]


# ---------------------------------------------------------------------------- validation helpers
def _unit(light_dir) -> np.ndarray:
    """Validate and normalise a ``[3]`` direction."""
    d = as_numpy(light_dir)
    if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) <= 0:
        raise ValueError(f"light_dir must be a finite non-zero vector of shape [3], got {d.tolist()}")
    return d / np.linalg.norm(d)


# ---------------------------------------------------------------------------- public API
def shade_vertices(verts, faces, albedo, light_dir=(0.0, 0.0, -1.0), ambient: float = 0.35) -> np.ndarray:
    r"""Lambert + ambient vertex colours :math:`c_i = a_i(\alpha + (1-\alpha)\max(0, n_i\cdot\ell))`.

    Args:
        verts: ``[N, 3]`` camera-frame vertices.
        faces: ``[F, 3]`` integer indices.
        albedo: ``[N, 3]`` base colours in [0, 1].
        light_dir: ``[3]`` direction towards the light (camera frame; normalised here).
        ambient: :math:`\alpha \in [0, 1]`.

    Returns:
        ``[N, 3]`` float64 shaded colours in [0, 1].
    """
    v, f = check_mesh(verts, faces)
    a = as_numpy(albedo)
    if a.shape != v.shape:
        raise ValueError(f"albedo must have shape [N, 3] = {list(v.shape)}, got {list(a.shape)}")
    if not (0.0 <= ambient <= 1.0):
        raise ValueError(f"ambient must be in [0, 1], got {ambient}")
    n = vertex_normals(v, f)
    lam = np.clip(n @ _unit(light_dir), 0.0, None)  # [N]
    return np.clip(a * (ambient + (1.0 - ambient) * lam)[:, None], 0.0, 1.0)


def render_mesh(verts, faces, K, size, vertex_colors, background=None, light_dir=None,
                ambient: float = 0.35) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Rasterise a camera-frame mesh with a z-buffer, Gouraud-shaded, over a background.

    Pixel ``(x, y)`` (integer centre) is covered by a triangle when its projection
    :math:`\pi(K X)` contains the point; the nearest surface (largest :math:`1/z`) wins.
    Triangles with any vertex at :math:`z \le 10^{-6}` are skipped (no near-plane clipping).

    Args:
        verts: ``[N, 3]`` camera-frame vertices (metres, z forward).
        faces: ``[F, 3]`` integer vertex indices.
        K: ``[3, 3]`` intrinsics, last row ``[0, 0, 1]`` (skew / rolled crops allowed).
        size: ``(W, H)`` output size in pixels.
        vertex_colors: ``[N, 3]`` colours in [0, 1]: the albedo when ``light_dir`` is given,
            else used as final (already shaded) colours.
        background: optional ``[H, W, 3]`` uint8 image (default black).
        light_dir: optional ``[3]`` direction towards the light: shade with :func:`shade_vertices`.
        ambient: ambient term for the shading, in [0, 1].

    Returns:
        ``(image [H, W, 3] uint8, mask [H, W] bool, depth [H, W] float32)``; depth is the camera
        z of the visible surface, ``inf`` where the mask is False.
    """
    v, f = check_mesh(verts, faces)
    Kn = as_numpy(K)
    if Kn.shape != (3, 3) or not np.isfinite(Kn).all() or not np.allclose(Kn[2], [0, 0, 1], atol=1e-6):
        raise ValueError(f"K must be a finite [3, 3] intrinsics with last row [0, 0, 1], got {Kn.tolist()}")
    if (len(size) != 2 or any(int(s) != s or int(s) <= 0 for s in size)):
        raise ValueError(f"size must be (W, H) positive integers, got {size}")
    W, H = int(size[0]), int(size[1])
    col = as_numpy(vertex_colors)
    if col.shape != v.shape:
        raise ValueError(f"vertex_colors must have shape [N, 3] = {list(v.shape)}, got {list(col.shape)}")
    if not np.isfinite(col).all() or col.min() < 0 or col.max() > 1:
        raise ValueError("vertex_colors must be finite and in [0, 1]")
    if light_dir is not None:
        col = shade_vertices(v, f, col, light_dir, ambient)
    if background is None:
        img = np.zeros((H, W, 3), np.float64)
    else:
        bg = np.asarray(background)
        if bg.shape != (H, W, 3) or bg.dtype != np.uint8:
            raise ValueError(f"background must be a uint8 array of shape [H, W, 3] = [{H}, {W}, 3], "
                             f"got {list(bg.shape)} {bg.dtype}")
        img = bg.astype(np.float64) / 255.0
    depth = np.full((H, W), np.inf)
    mask = np.zeros((H, W), np.bool_)
    _raster_kernel(v, f, Kn, col, W, H, img, depth, mask)
    return (np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8), mask, depth.astype(np.float32))


# ---------------------------------------------------------------------------- appearance
#: SMPL joint index -> body part of the clothing model (0 shirt, 1 trousers, 2 skin, 3 shoes,
#: 4 forearm: skin or shirt (sleeve length), 5 shin: skin or trousers (shorts)).
_PART = np.array([1, 1, 1, 0, 5, 5, 0, 3, 3, 0, 3, 3, 2, 0, 0, 2, 0, 0, 4, 4, 2, 2, 2, 2])
_SKIN = np.array([[0.95, 0.80, 0.69], [0.88, 0.69, 0.55], [0.76, 0.57, 0.42], [0.55, 0.38, 0.26],
                  [0.36, 0.24, 0.16]])


_HAIR = np.array([[0.05, 0.04, 0.03], [0.25, 0.15, 0.07], [0.45, 0.30, 0.15], [0.80, 0.65, 0.35],
                  [0.55, 0.25, 0.10], [0.60, 0.60, 0.60]])


def clothing_colors(segments, rng: np.random.Generator, template=None) -> np.ndarray:
    """Random per-vertex albedo from a per-segment clothing model.

    Shirt on torso / upper arms, trousers on hips / thighs, shoes on feet, skin on head, neck and
    hands; forearms are sleeves (p = 0.5) or skin, shins trousers (p = 0.75) or skin (shorts).
    Shirt and trousers are random colours, skin one of five tones with a small jitter; a small
    per-vertex noise gives texture. With ``template`` (the rest-pose mesh, model frame: Y up, +Z
    forward) two front/back cues are added, as real people have them: hair on the back and top of
    the head (one of six colours; p = 0.9) and a print on the chest of the shirt (p = 0.6). Without
    them an untextured body looks almost the same from the front and the back.

    Args:
        segments: ``[N]`` SMPL joint index (0..23) of each vertex (``BodyModel.segments``).
        rng: numpy random generator.
        template: optional ``[N, 3]`` rest-pose vertices (for the hair and print regions).

    Returns:
        ``[N, 3]`` float64 albedo in [0, 1].
    """
    seg = as_numpy(segments, np.int64)
    if seg.ndim != 1 or seg.min() < 0 or seg.max() > 23:
        raise ValueError(f"segments must be a [N] array of joint indices in [0, 23], got shape {list(seg.shape)}")
    if template is not None:
        template = as_numpy(template)
        if template.shape != (seg.shape[0], 3):
            raise ValueError(f"template must have shape [N, 3] = [{seg.shape[0]}, 3], got {list(template.shape)}")
    shirt, trousers = rng.uniform(0.05, 0.95, 3), rng.uniform(0.05, 0.9, 3)
    skin = np.clip(_SKIN[rng.integers(len(_SKIN))] * rng.uniform(0.9, 1.1, 3), 0, 1)
    shoes = rng.uniform(0.02, 0.5) * np.ones(3) + rng.uniform(0, 0.2, 3)
    forearm = shirt if rng.random() < 0.5 else skin
    shin = trousers if rng.random() < 0.75 else skin
    table = np.stack([shirt, trousers, skin, shoes, forearm, shin])  # [6, 3]
    albedo = table[_PART[seg]]  # [N, 3]
    if template is not None:
        head = seg == 15
        hz, hy = template[head, 2], template[head, 1]
        zc, ytop = 0.5 * (hz.min() + hz.max()), hy.max()
        if rng.random() < 0.9:  # hair: back half of the head, and the top
            hair = head & ((template[:, 2] < zc + 0.01) | (template[:, 1] > ytop - 0.045))
            albedo[hair] = np.clip(_HAIR[rng.integers(len(_HAIR))] * rng.uniform(0.85, 1.15, 3), 0, 1)
        if rng.random() < 0.6:  # a print on the shirt's chest
            chest = np.isin(seg, (6, 9)) & (template[:, 2] > np.median(template[np.isin(seg, (6, 9)), 2])) \
                & (np.abs(template[:, 0]) < rng.uniform(0.05, 0.1))
            albedo[chest] = rng.uniform(0.0, 1.0, 3)
    return np.clip(albedo + rng.normal(0, 0.015, albedo.shape), 0.0, 1.0)


def random_light(rng: np.random.Generator) -> np.ndarray:
    """A random unit light direction on the camera's side (``z < 0``: towards the camera), ``[3]``."""
    d = np.array([rng.uniform(-1, 1), rng.uniform(-1, 0.6), -rng.uniform(0.4, 1.2)])
    return d / np.linalg.norm(d)


def random_background(rng: np.random.Generator, size: int | tuple[int, int]) -> np.ndarray:
    """A procedural background: a gradient and/or low-frequency noise, plus random shapes.

    The base is a linear colour gradient in a random direction, a smooth noise image (a small
    random grid upsampled with ``cv2.resize``), or a blend of both; then 0-7 random filled
    rectangles / circles / lines are drawn on it.

    Args:
        rng: numpy random generator.
        size: ``S`` or ``(W, H)`` pixels.

    Returns:
        ``[H, W, 3]`` uint8 image.
    """
    W, H = (size, size) if isinstance(size, (int, np.integer)) else (int(size[0]), int(size[1]))
    if W <= 0 or H <= 0:
        raise ValueError(f"size must be positive, got {size}")
    kind = rng.integers(3)
    if kind != 1:  # gradient
        ang = rng.uniform(0, 2 * np.pi)
        xs, ys = np.meshgrid(np.linspace(-1, 1, W), np.linspace(-1, 1, H))
        t = (np.cos(ang) * xs + np.sin(ang) * ys) * 0.5 + 0.5  # [H, W] in [0, 1]
        c0, c1 = rng.uniform(0, 255, 3), rng.uniform(0, 255, 3)
        grad = c0 + t[..., None] * (c1 - c0)  # [H, W, 3]
    if kind != 0:  # low-frequency noise
        g = int(rng.integers(2, 9))
        small = rng.uniform(0, 255, (g, g, 3)).astype(np.float32)
        noise = cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC).astype(np.float64)
    img = grad if kind == 0 else noise if kind == 1 else 0.5 * (grad + noise)
    img = np.ascontiguousarray(np.clip(img, 0, 255).astype(np.uint8))
    for _ in range(int(rng.integers(0, 8))):
        color = tuple(int(c) for c in rng.integers(0, 256, 3))
        shape = rng.integers(3)
        p = (int(rng.integers(-W // 4, W)), int(rng.integers(-H // 4, H)))
        if shape == 0:
            q = (p[0] + int(rng.integers(4, W // 2 + 5)), p[1] + int(rng.integers(4, H // 2 + 5)))
            cv2.rectangle(img, p, q, color, -1)
        elif shape == 1:
            cv2.circle(img, p, int(rng.integers(3, max(W, H) // 4 + 4)), color, -1)
        else:
            q = (int(rng.integers(0, W)), int(rng.integers(0, H)))
            cv2.line(img, p, q, color, int(rng.integers(1, 5)))
    return img


def augment_image(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Mild photometric augmentation: colour jitter, optional slight blur, Gaussian noise.

    Per-channel gains in [0.85, 1.15] and a brightness offset in [-20, 20]; a 3x3 Gaussian blur
    with p = 0.3; additive noise with std uniform in [0, 6] (8-bit units).

    Args:
        image: ``[H, W, 3]`` uint8.
        rng: numpy random generator.

    Returns:
        ``[H, W, 3]`` uint8 augmented image.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be a uint8 array [H, W, 3], got {list(image.shape)} {image.dtype}")
    x = image.astype(np.float32) * rng.uniform(0.85, 1.15, 3).astype(np.float32) + np.float32(rng.uniform(-20, 20))
    if rng.random() < 0.3:
        x = cv2.GaussianBlur(x, (3, 3), float(rng.uniform(0.3, 0.9)))
    x += rng.normal(0, rng.uniform(0, 6), x.shape).astype(np.float32)
    return np.clip(x + 0.5, 0, 255).astype(np.uint8)
