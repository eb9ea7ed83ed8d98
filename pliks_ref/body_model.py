r"""``BodyModel``: an SMPL-format body model (the embedded open model, or a user's SMPL file).

.. code-block:: python

    from pliks_ref import BodyModel
    model = BodyModel.load()                      # the embedded open model (pliks_ref.resources)
    out = model(betas=torch.zeros(2, 10), pose=torch.zeros(2, 24, 3))
    out.verts.shape, out.joints.shape, out.T.shape  # [2, 6890, 3], [2, 24, 3], [2, 24, 4, 4]

Notation (paper Sec. 3.1): template :math:`\bar{x}_m` = ``v_template``, shape basis
:math:`\mathbf{B}` = ``shapedirs``, blend weights :math:`\mathcal{W}` = ``weights``, joint
regressor :math:`\mathcal{J}` = ``J_regressor``, segments :math:`s_k` = ``segments``
(vertex :math:`i` belongs to :math:`\arg\max_k \mathcal{W}_{ik}`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import smpl_io
from .lbs import lbs
from .resources import data_path
from .skeleton import JOINT_NAMES, PARENTS

__all__ = ["BodyModel", "BodyOutput", "DEFAULT_MODEL_PATH"]

#: the embedded open model: the installed package data, else the checkout's ``data_samples/``
#: (:func:`pliks_ref.resources.data_path`; this is where it would be when neither has it)
DEFAULT_MODEL_PATH = data_path("open_body_model.npz", required=False)


@dataclass
class BodyOutput:
    """Output of :meth:`BodyModel.forward`.

    Attributes:
        verts: ``[B, N, 3]`` posed vertices (metres).
        joints: ``[B, 24, 3]`` posed joints.
        T: ``[B, 24, 4, 4]`` posed joint (skinning) transforms: rest -> posed, ``transl`` included;
            ``T[..., :3, :3]`` are the world rotations the paper's ARE/PLIKS estimate.
        v_shaped: ``[B, N, 3]`` shaped rest-pose mesh.
        joints_rest: ``[B, 24, 3]`` rest-pose joints of the shaped mesh.
    """

    verts: torch.Tensor
    joints: torch.Tensor
    T: torch.Tensor
    v_shaped: torch.Tensor
    joints_rest: torch.Tensor


def _validate_arrays(d: dict[str, np.ndarray], src: str) -> None:
    """Check shapes/values of a model's arrays; raise ModelFileError naming the key."""
    def bad(key: str, want: str) -> None:
        got = list(np.shape(d[key])) if key in d else "missing"
        raise smpl_io.ModelFileError(f"{src}: key '{key}' must be {want}, got {got}")

    vt = np.asarray(d["v_template"])
    if vt.ndim != 2 or vt.shape[1] != 3 or vt.shape[0] < 1:
        bad("v_template", "[N, 3] with N >= 1")
    N = vt.shape[0]
    sd = np.asarray(d["shapedirs"])
    if sd.ndim != 3 or sd.shape[:2] != (N, 3) or sd.shape[2] < 1:
        bad("shapedirs", f"[{N}, 3, L] with L >= 1")
    pd = np.asarray(d["posedirs"])
    if pd.ndim != 3 or pd.shape != (N, 3, 207):
        bad("posedirs", f"[{N}, 3, 207]")
    if np.asarray(d["J_regressor"]).shape != (24, N):
        bad("J_regressor", f"[24, {N}]")
    if np.asarray(d["weights"]).shape != (N, 24):
        bad("weights", f"[{N}, 24]")
    kt = np.asarray(d["kintree_table"])
    if kt.shape != (2, 24):
        bad("kintree_table", "[2, 24]")
    f = np.asarray(d["f"])
    if (f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 1 or not np.issubdtype(f.dtype, np.integer)
            or f.min() < 0 or f.max() >= N):
        bad("f", f"[F, 3] (F >= 1) integer vertex indices in [0, {N})")
    if "kid_shapedir" in d and np.shape(d["kid_shapedir"]) != (N, 3):
        bad("kid_shapedir", f"[{N}, 3]")
    for key in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights") + (
            ("kid_shapedir",) if "kid_shapedir" in d else ()):
        if not np.all(np.isfinite(np.asarray(d[key], dtype=np.float64))):
            raise smpl_io.ModelFileError(f"{src}: key '{key}' contains NaN or inf")
    w = np.asarray(d["weights"], dtype=np.float64)
    if w.min() < 0:
        i, j = np.unravel_index(int(np.argmin(w)), w.shape)
        raise smpl_io.ModelFileError(f"{src}: key 'weights' must be non-negative skinning weights, got "
                                     f"{w[i, j]:.3g} at vertex {i}, joint {j}")
    if "mirror_index" in d:
        mi = np.asarray(d["mirror_index"])
        if (mi.shape != (N,) or not np.issubdtype(mi.dtype, np.integer) or mi.min() < 0 or mi.max() >= N
                or not np.array_equal(mi[mi], np.arange(N))):
            bad("mirror_index", f"[{N}] integer vertex indices in [0, {N}) forming an involution (m[m[i]] = i)")
    if "joint_names" in d:
        names = d["joint_names"]
        if isinstance(names, (str, bytes)) or np.ndim(names) != 1 or len(names) != 24 or not all(
                isinstance(n, (str, np.str_)) for n in names):
            bad("joint_names", "[24] strings")
    parents = [int(p) if int(p) < 24 else -1 for p in kt[0]]
    if parents != list(PARENTS):
        raise smpl_io.ModelFileError(f"{src}: key 'kintree_table' row 0 must be SMPL's parents {list(PARENTS)}, "
                                     f"got {parents}")


class BodyModel(nn.Module):
    r"""SMPL-format body model as a small ``nn.Module`` around :func:`pliks_ref.lbs.lbs`.

    Buffers: ``v_template [N,3]``, ``shapedirs [N,3,num_betas]``, ``posedirs [N,3,207]``,
    ``J_regressor [24,N]``, ``weights [N,24]``, ``faces [F,3]`` (long), ``segments [N]`` (long),
    ``kid_shapedir [N,3]`` (when the file has one), ``mirror_index [N]`` (when the file has one).
    Plain attributes: ``parents`` (list of 24 ints, root -1), ``joint_names``, ``num_betas``, ``kid``.
    """

    def __init__(self, arrays: dict[str, np.ndarray], num_betas: int = 10, kid: bool | None = None,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu", source: str = "arrays"):
        super().__init__()
        if isinstance(num_betas, bool) or not isinstance(num_betas, (int, np.integer)) or num_betas < 1:
            raise TypeError(f"num_betas must be a positive int, got {num_betas!r}")
        _validate_arrays(arrays, source)
        if dtype not in (torch.float32, torch.float64):
            raise TypeError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        sd = np.asarray(arrays["shapedirs"], dtype=np.float64)
        has_kid = "kid_shapedir" in arrays
        if kid is None:
            kid = has_kid and num_betas == min(sd.shape[2], 10) + 1
        if kid and not has_kid:
            raise ValueError(f"kid=True but {source} has no 'kid_shapedir' key")
        n_pca = num_betas - int(kid)
        if not isinstance(num_betas, int) or n_pca < 1 or n_pca > sd.shape[2]:
            raise ValueError(f"num_betas must be an int in [1{' + 1 (kid)' if kid else ''}, "
                             f"{sd.shape[2] + int(kid)}] for {source}, got {num_betas}")
        shapedirs = sd[:, :, :n_pca]
        if kid:
            shapedirs = np.concatenate([shapedirs, np.asarray(arrays["kid_shapedir"], np.float64)[:, :, None]], axis=2)
        weights = np.asarray(arrays["weights"], dtype=np.float64)

        def buf(name: str, value: np.ndarray, dt: torch.dtype = dtype) -> None:
            self.register_buffer(name, torch.as_tensor(np.asarray(value), dtype=dt, device=device))

        buf("v_template", np.asarray(arrays["v_template"], np.float64))
        buf("shapedirs", shapedirs)
        buf("posedirs", np.asarray(arrays["posedirs"], np.float64))
        buf("J_regressor", np.asarray(arrays["J_regressor"], np.float64))
        buf("weights", weights)
        buf("faces", np.asarray(arrays["f"], np.int64), torch.long)
        buf("segments", weights.argmax(axis=1), torch.long)
        if has_kid:
            buf("kid_shapedir", np.asarray(arrays["kid_shapedir"], np.float64))
        if "mirror_index" in arrays:
            buf("mirror_index", np.asarray(arrays["mirror_index"], np.int64), torch.long)
        self.parents: list[int] = list(PARENTS)
        names = arrays.get("joint_names")
        self.joint_names: list[str] = [str(n) for n in names] if names is not None else list(JOINT_NAMES)
        self.num_betas = num_betas
        self.kid = bool(kid)
        self.source = source

    # ------------------------------------------------------------------ loading / saving
    @classmethod
    def load(cls, path: str | os.PathLike | None = None, num_betas: int = 10, dtype: torch.dtype = torch.float32,
             device: str | torch.device = "cpu", kid: bool | None = None) -> "BodyModel":
        """Load the embedded open model (``path=None``) or a user's SMPL file.

        Args:
            path: None for the embedded open model (``open_body_model.npz``, installed or in the checkout's
                ``data_samples/``: :func:`pliks_ref.resources.data_path`); else an official SMPL ``.pkl``
                (v1.0/v1.1; read with a restricted unpickler, no chumpy needed, no code run), a
                plain-numpy ``.pkl`` or an ``.npz`` with SMPL's keys.
            num_betas: number of shape coefficients. With ``kid`` the last one is the kid blend
                direction (AGORA-style 11th component): ``num_betas=11`` on the open model
                switches it on automatically.
            dtype: ``torch.float32`` or ``torch.float64``.
            device: torch device for the buffers.
            kid: force the kid direction on/off (None: automatic, see ``num_betas``).
        """
        if path is None:  # missing from both places: data_path's error says where it looked and what to do
            p = DEFAULT_MODEL_PATH if DEFAULT_MODEL_PATH.is_file() else data_path("open_body_model.npz")
        else:
            p = Path(path)
        arrays = smpl_io.load_smpl_arrays(p)
        return cls(arrays, num_betas=num_betas, kid=kid, dtype=dtype, device=device, source=str(p))

    def save_smpl_pkl(self, path: str | os.PathLike) -> None:
        """Write this model's PCA shape space as a plain-numpy SMPL ``.pkl`` that ``smplx.SMPL`` loads.

        Keys: ``f``, ``kintree_table``, ``v_template``, ``shapedirs`` (the ``num_betas`` PCA
        components, without the kid direction), ``posedirs``, ``J_regressor``, ``weights``.
        """
        n_pca = self.num_betas - int(self.kid)
        kt = np.stack([np.array([p if p >= 0 else 4294967295 for p in self.parents], np.int64), np.arange(24)])
        arrays = {
            "f": self.faces.cpu().numpy().astype(np.uint32),
            "kintree_table": kt,
            "v_template": self.v_template.detach().cpu().double().numpy(),
            "shapedirs": self.shapedirs[:, :, :n_pca].detach().cpu().double().numpy(),
            "posedirs": self.posedirs.detach().cpu().double().numpy(),
            "J_regressor": self.J_regressor.detach().cpu().double().numpy(),
            "weights": self.weights.detach().cpu().double().numpy(),
        }
        smpl_io.save_smpl_pkl(arrays, path)

    # ------------------------------------------------------------------ properties
    @property
    def num_verts(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_joints(self) -> int:
        return 24

    @property
    def dtype(self) -> torch.dtype:
        return self.v_template.dtype

    @property
    def device(self) -> torch.device:
        return self.v_template.device

    # ------------------------------------------------------------------ forward
    def _check_input(self, name: str, x: torch.Tensor | None, tail: tuple[int, ...], B: int | None) -> None:
        if x is None:
            return
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
        want = f"[B, {', '.join(map(str, tail))}]"
        if x.dim() != len(tail) + 1 or tuple(x.shape[1:]) != tail:
            raise ValueError(f"{name} must have shape {want}, got {list(x.shape)}")
        if B is not None and x.shape[0] != B:
            raise ValueError(f"{name} has batch size {x.shape[0]} but another input has {B}")
        if x.dtype != self.dtype:
            raise TypeError(f"{name} must have dtype {self.dtype} (the model's), got {x.dtype}")
        if not torch.isfinite(x).all():
            raise ValueError(f"{name} contains NaN or inf")

    def forward(self, betas: torch.Tensor | None = None, pose: torch.Tensor | None = None,
                transl: torch.Tensor | None = None, pose_blendshapes: bool = True) -> BodyOutput:
        """Pose and shape the body (SMPL's formulation exactly; see :mod:`pliks_ref.lbs`).

        Args:
            betas: ``[B, num_betas]`` shape coefficients (default zeros).
            pose: ``[B, 24, 3]`` relative axis-angle rotations in SMPL order (root first), or
                ``[B, 24, 3, 3]`` relative rotation matrices (default: the rest T-pose).
            transl: ``[B, 3]`` global translation, added last (default zeros).
            pose_blendshapes: False drops :math:`B_P(\\theta)`: the paper's simplified SMPL.

        Returns:
            :class:`BodyOutput` with ``verts [B,N,3]``, ``joints [B,24,3]``, ``T [B,24,4,4]``.
        """
        B = next((x.shape[0] for x in (betas, pose, transl) if isinstance(x, torch.Tensor) and x.dim() > 0), 1)
        self._check_input("betas", betas, (self.num_betas,), B)
        if pose is not None and isinstance(pose, torch.Tensor) and pose.dim() == 4:
            self._check_input("pose", pose, (24, 3, 3), B)
        else:
            self._check_input("pose", pose, (24, 3), B)
        self._check_input("transl", transl, (3,), B)
        if B == 0:  # an empty batch: empty outputs of the right shapes
            e = lambda *s: torch.zeros((0,) + s, dtype=self.dtype, device=self.device)  # noqa: E731
            return BodyOutput(verts=e(self.num_verts, 3), joints=e(24, 3), T=e(24, 4, 4), v_shaped=e(self.num_verts, 3),
                              joints_rest=e(24, 3))
        if betas is None:
            betas = torch.zeros(B, self.num_betas, dtype=self.dtype, device=self.device)
        if pose is None:
            pose = torch.zeros(B, 24, 3, dtype=self.dtype, device=self.device)
        out = lbs(betas, pose, self.v_template, self.shapedirs, self.posedirs if pose_blendshapes else None,
                  self.J_regressor, self.parents, self.weights, transl)
        return BodyOutput(verts=out.verts, joints=out.joints, T=out.T, v_shaped=out.v_shaped,
                          joints_rest=out.joints_rest)

    def extra_repr(self) -> str:
        """The sizes, dtype and the model file's *name* (not its absolute path: a printed model, e.g. in a committed
        notebook, must not show the machine's directory layout; ``self.source`` keeps the full path)."""
        return (f"num_verts={self.num_verts}, num_joints=24, num_betas={self.num_betas}, kid={self.kid}, "
                f"dtype={self.dtype}, source='{Path(self.source).name}'")
