"""Headless figures: a small painter's-algorithm mesh renderer for matplotlib, and segment colours.

matplotlib's 3D axes are slow and sort badly for 14k triangles; projecting the mesh ourselves,
sorting faces back to front and Lambert-shading them draws a body in a fraction of a second and
needs no OpenGL (pyvista is used in the notebooks where an interactive-quality render is wanted).
"""
from __future__ import annotations

import numpy as np
import torch

__all__ = ["segment_colors", "view_matrix", "draw_mesh"]


def segment_colors(n: int = 24) -> np.ndarray:
    """``[n, 3]`` distinct RGB colours in [0, 1] (tab20 + tab20b interleaved), one per body segment."""
    import matplotlib

    cols = [matplotlib.colormaps["tab20"](i)[:3] for i in range(20)]
    cols += [matplotlib.colormaps["tab20b"](i)[:3] for i in range(0, 20, 5)]
    return np.asarray(cols[:n])


def view_matrix(azimuth_deg: float = 0.0, elevation_deg: float = 0.0) -> np.ndarray:
    """``[3, 3]`` rotation taking model coordinates (Y up, +Z towards the viewer at azimuth 0) to view coordinates."""
    a, e = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]])
    return Rx @ Ry


def draw_mesh(ax, verts, faces, face_colors=None, vert_colors=None, azimuth: float = 0.0, elevation: float = 0.0,
              offset=(0.0, 0.0), light=(0.3, 0.5, 1.0)):
    """Draw a triangle mesh orthographically on a 2D matplotlib axis (x right, y up).

    Args:
        ax: matplotlib Axes.
        verts: ``[N, 3]`` vertices (numpy or torch), Y up.
        faces: ``[F, 3]`` integer faces.
        face_colors: optional ``[F, 3]`` RGB; or ``vert_colors`` ``[N, 3]`` (averaged per face).
        azimuth, elevation: view angles in degrees (0, 0 looks at the body's front, along -Z).
        offset: 2D shift of the drawing (to place several bodies side by side).
        light: light direction in view coordinates.

    Returns:
        the ``PolyCollection`` added to ``ax``.
    """
    from matplotlib.collections import PolyCollection

    v = verts.detach().cpu().double().numpy() if isinstance(verts, torch.Tensor) else np.asarray(verts, float)
    f = faces.cpu().numpy() if isinstance(faces, torch.Tensor) else np.asarray(faces)
    vv = v @ view_matrix(azimuth, elevation).T  # [N, 3] view coords, +z towards the viewer
    tri = vv[f]  # [F, 3 corners, 3]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    ldir = np.asarray(light, float) / np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(n @ ldir, 0, 1)  # [F]
    if face_colors is None:
        face_colors = (np.asarray(vert_colors)[f].mean(1) if vert_colors is not None
                       else np.tile([0.8, 0.7, 0.6], (len(f), 1)))
    rgb = np.clip(np.asarray(face_colors)[:, :3] * shade[:, None], 0, 1)
    order = np.argsort(tri[:, :, 2].mean(1))  # back to front
    polys = tri[order][:, :, :2] + np.asarray(offset)
    pc = PolyCollection(polys, facecolors=rgb[order], edgecolors="none", antialiased=False)
    ax.add_collection(pc)
    ax.set_aspect("equal")
    ax.autoscale_view()
    return pc
