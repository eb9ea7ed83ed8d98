r"""Generate, cache and load the synthetic image training set (rendered crops + ground truth).

One sample: a shaped (adult or child) body in a sampled pose, placed by
:func:`pliks_ref.synth.make_scenes` under a full-image perspective camera (presets ``narrow``,
``wide``, ``agora``, mixed per chunk), then cropped around its bounding box with jitter and
rendered *directly at crop size* (the crop is just another pinhole camera):

.. math::
    \hat K = \texttt{crop\_intrinsics}(K, c, b, S, \varphi), \qquad \hat K = K' R_z
    \;(\texttt{split\_inplane\_rotation}),

with box side :math:`b = s \cdot b_{tight}`, :math:`s \sim U(1.1, 1.5)`, centre
:math:`c = c_{tight} + U(-0.1, 0.1)^2 b_{tight}`, roll :math:`\varphi \sim U(\pm 30°)` with
p = 0.4 (``jitter=False``: :math:`s = 1.2`, no shift, no roll).

Ground truth is stored in the *rolled* camera frame so that ``K = K'`` is upper triangular:

.. math::
    X' = R_z X, \quad R'_{root} = R_z R_{root}, \quad t' = R_z (j_0 + t) - j_0,

where :math:`j_0` is the rest-pose root joint of the shape (then ``BodyModel(betas, pose', t')``
reproduces :math:`X'` exactly, with ``pose_blendshapes=False``, the simplified SMPL PLIKS uses,
which is also what is rendered).

Files in a dataset folder: ``images.npy`` (uint8 ``[n, S, S, 3]``, RGB), ``labels.npz`` (float32:
``pose [n,24,3]``, ``betas [n,11]`` (last = kid blend in [0, 1], 0 for adults), ``transl [n,3]``,
``K [n,3,3]``, ``joints [n,24,3]``, ``K_full [n,3,3]``, ``bbox_center [n,2]``, ``bbox_size [n]``,
``rotation [n]`` (radians), ``preset [n]`` (index into :data:`PRESET_NAMES`)), optionally ``masks.npy``
(bool ``[n, S, S]`` silhouettes, ``save_masks=True``), ``meta.json`` and a
``done`` marker (the arguments as JSON, plus the size and sha256 of every file) that makes the folder a cache.

Generation is safe to race: a set is rendered into a hidden temporary folder ``.<name>.tmp-<pid>`` beside
its target, under an exclusive lock on ``.<name>.lock``, and renamed into place only when complete; a
second process asking for the same set waits for the lock and then uses the finished set. A reader
therefore sees a complete set or none. A finished set is returned without the lock, so a read-only
cache works. The temporary folders of generators that died (killed mid-render) are removed by the
next generator of that folder. Opening a set checks its ``done`` record (file sizes always; sha256
with ``ImageDataset(path, verify=True)``); a damaged cache is re-rendered by :func:`generate`.

:func:`generate` only ever replaces what it wrote: the target must be absent, an empty folder, or a
folder holding a ``done`` marker and nothing but the set's file names; anything else raises
:class:`OutDirError` before rendering.
"""
from __future__ import annotations

import json
import math
import numbers
import os
import shutil
import time
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from ...camera import crop_intrinsics, split_inplane_rotation
from ...rotations import axis_angle_to_matrix, matrix_to_axis_angle
from ...synth import PRESETS, make_scenes
from .cache import (LABEL_KEYS, OutDirError, check_not_bootstrapping, file_records, lock, publish,
                    refuse_foreign, spawn_is_safe, sweep, sweep_if_idle, verify_set)
from .render import augment_image, clothing_colors, random_background, random_light, render_mesh

__all__ = ["VERSION", "PRESET_NAMES", "LABEL_KEYS", "OutDirError", "default_root", "dataset_name", "generate",
           "load_labels", "ImageDataset", "crop_jitter", "collate"]

VERSION = 2  # 2: hair and chest-print cues (front / back) in the clothing model
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)  # stable ids for the ``preset`` label
_MODEL = None  # per-process float64 body model (loaded lazily; workers load their own)
_MAX_SIZE = 4096  # crop side limit (pixels)


def default_root() -> Path:
    """The cache root: ``$PLIKS_CACHE/data`` (default ``~/.cache/pliks_ref/data``)."""
    return Path(os.environ.get("PLIKS_CACHE", Path.home() / ".cache" / "pliks_ref")) / "data"


def _args(n, seed, size, presets, kid_fraction, jitter, augment, chunk, save_masks=False, spread=0.5,
          max_heading=math.pi) -> dict:
    """The arguments that determine the dataset's files (stored in ``done``; ``spread`` and ``max_heading`` only
    when not the defaults, so the caches of the default distribution keep their names)."""
    a = dict(n=int(n), seed=int(seed), size=int(size), presets=list(presets), kid_fraction=float(kid_fraction),
             jitter=bool(jitter), augment=bool(augment), chunk=int(chunk), save_masks=bool(save_masks),
             version=VERSION)
    if float(spread) != 0.5:
        a["spread"] = float(spread)
    if float(max_heading) != math.pi:
        a["max_heading"] = float(max_heading)
    return a


def dataset_name(n: int, seed: int = 0, size: int = 128, presets: Sequence[str] = PRESET_NAMES,
                 kid_fraction: float = 0.2, jitter: bool = True, augment: bool | None = None,
                 chunk: int = 500, save_masks: bool = False, spread: float = 0.5, max_heading: float = math.pi) -> str:
    """A folder name encoding the arguments, e.g. ``n2000_s128_seed0_narrow-wide-agora_kid0.2_jit_aug_c500_v1``
    (``_spread0.3`` is added for a pose spread other than the default 0.5)."""
    augment = jitter if augment is None else augment
    return (f"n{n}_s{size}_seed{seed}_{'-'.join(presets)}_kid{kid_fraction:g}_{'jit' if jitter else 'nojit'}"
            f"_{'aug' if augment else 'noaug'}_c{chunk}{'_mask' if save_masks else ''}"
            f"{'' if float(spread) == 0.5 else f'_spread{float(spread):g}'}"
            f"{'' if float(max_heading) == math.pi else f'_head{float(max_heading):g}'}_v{VERSION}")


def crop_jitter(rng: np.random.Generator, m: int, jitter: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Draw the crop jitter of ``m`` samples.

    Args:
        rng: numpy generator.
        m: number of samples.
        jitter: False gives scale 1.2, no shift, no roll.

    Returns:
        ``(scale [m], shift [m, 2] (fraction of the tight box), rotation [m] radians)``.
    """
    if not jitter:
        return np.full(m, 1.2), np.zeros((m, 2)), np.zeros(m)
    scale = rng.uniform(1.1, 1.5, m)
    shift = rng.uniform(-0.1, 0.1, (m, 2))
    rot = np.where(rng.random(m) < 0.4, rng.uniform(-math.radians(30), math.radians(30), m), 0.0)
    return scale, shift, rot


def _model():
    """The process's float64 training body model (``num_betas=11, kid=True``), loaded once."""
    global _MODEL
    if _MODEL is None:
        from ...body_model import BodyModel
        _MODEL = BodyModel.load(num_betas=11, kid=True, dtype=torch.float64)
    return _MODEL


def _chunk_seed(seed: int, c: int, p: int) -> int:
    """A make_scenes seed for chunk ``c``, preset slot ``p`` (derived from ``seed``)."""
    return int(np.random.SeedSequence([seed, c, p]).generate_state(1)[0] % (2 ** 31 - 2))


def _render_chunk(task: tuple) -> tuple[int, dict]:
    """Render samples ``[start, start + m)`` into ``images.npy`` and return their labels.

    Args:
        task: ``(images_path, start, m, c, args)`` with ``c`` the chunk index and ``args`` from :func:`_args`.

    Returns:
        ``(start, labels)``: labels as in the module docstring, float32 ``[m, ...]``.
    """
    images_path, start, m, c, a = task
    torch.set_num_threads(1)
    model = _model()
    rng = np.random.default_rng(np.random.SeedSequence([a["seed"], c, 999]))
    size = a["size"]
    pid = rng.integers(len(a["presets"]), size=m)  # preset slot per sample
    betas = torch.zeros(m, 11, dtype=torch.float64)
    betas[:, :10] = torch.from_numpy(rng.standard_normal((m, 10)))
    kid = rng.random(m) < a["kid_fraction"]
    betas[:, 10] = torch.from_numpy(np.where(kid, 1.0 - rng.random(m), 0.0))  # kid blend in (0, 1], else 0
    keys = ("betas", "pose", "transl", "verts", "joints", "K", "bbox_center", "bbox_size")
    parts = {k: torch.zeros((m,) + s, dtype=torch.float64) for k, s in
             (("betas", (11,)), ("pose", (24, 3)), ("transl", (3,)), ("verts", (model.num_verts, 3)),
              ("joints", (24, 3)), ("K", (3, 3)), ("bbox_center", (2,)), ("bbox_size", ()))}
    for p, name in enumerate(a["presets"]):
        idx = torch.from_numpy(np.nonzero(pid == p)[0])
        if len(idx) == 0:
            continue
        sc = make_scenes(model, len(idx), seed=_chunk_seed(a["seed"], c, p), preset=name, betas=betas[idx],
                         crop_size=size, bbox_scale=1.0, spread=a.get("spread", 0.5),
                         max_heading=a.get("max_heading", math.pi))
        for k in keys:
            parts[k][idx] = getattr(sc, k)
    scale, shift, rot = crop_jitter(rng, m, a["jitter"])
    tight = parts["bbox_size"]  # [m]
    center = parts["bbox_center"] + torch.from_numpy(shift) * tight[:, None]  # [m, 2]
    box = tight * torch.from_numpy(scale)  # [m]
    rotation = torch.from_numpy(rot)
    K_crop = crop_intrinsics(parts["K"], center, box, size, rotation)  # [m, 3, 3]
    K_up, Rz = split_inplane_rotation(K_crop)  # K_crop = K_up @ Rz
    j0 = parts["joints"][:, 0] - parts["transl"]  # rest-pose root joint (the root joint only translates)
    verts = parts["verts"] @ Rz.transpose(1, 2)  # [m, N, 3] rolled camera frame
    joints = parts["joints"] @ Rz.transpose(1, 2)  # [m, 24, 3]
    pose = parts["pose"].clone()
    pose[:, 0] = matrix_to_axis_angle(Rz @ axis_angle_to_matrix(pose[:, 0]))
    transl = ((j0 + parts["transl"])[:, None] @ Rz.transpose(1, 2))[:, 0] - j0  # [m, 3]

    images = np.load(images_path, mmap_mode="r+")
    masks = np.load(Path(images_path).with_name("masks.npy"), mmap_mode="r+") if a["save_masks"] else None
    faces = model.faces.numpy().astype(np.int64)
    segments = model.segments.numpy()
    template = model.v_template.numpy()
    v_np, K_np = verts.numpy(), K_up.numpy()
    for i in range(m):
        bg = random_background(rng, size)
        img, mask, _ = render_mesh(v_np[i], faces, K_np[i], (size, size), clothing_colors(segments, rng, template), bg,
                                light_dir=random_light(rng), ambient=float(rng.uniform(0.25, 0.5)))
        images[start + i] = augment_image(img, rng) if a["augment"] else img
        if masks is not None:
            masks[start + i] = mask
    images.flush()
    if masks is not None:
        masks.flush()
    del images, masks
    preset_id = np.array([PRESET_NAMES.index(a["presets"][p]) for p in pid])
    labels = dict(pose=pose, betas=parts["betas"], transl=transl, K=K_up, joints=joints, K_full=parts["K"],
                  bbox_center=center, bbox_size=box, rotation=rotation, preset=torch.from_numpy(preset_id))
    return start, {k: np.asarray(v, dtype=np.float32) for k, v in labels.items()}


def generate(out_dir: str | os.PathLike | None = None, n: int = 20000, seed: int = 0, size: int = 128,
             presets: Sequence[str] = PRESET_NAMES, kid_fraction: float = 0.2, jitter: bool = True,
             augment: bool | None = None, workers: int = 1, progress: bool = True, chunk: int = 500,
             save_masks: bool = False, spread: float = 0.5, max_heading: float = math.pi) -> Path:
    """Render ``n`` training samples (images + labels) into ``out_dir``; a cache on the arguments.

    Samples are made in chunks of ``chunk``: each chunk draws its presets, shapes (kids with
    probability ``kid_fraction``), scenes, crop jitter and appearance from seeds derived from
    ``(seed, chunk index)``, so the bytes do not depend on ``workers``. A second call with the same
    arguments returns at once (the ``done`` marker, file sizes verified); different arguments or a
    damaged set regenerate. Concurrent calls for the same folder are serialised by a lock and the set
    appears atomically (module docstring).

    Args:
        out_dir: target folder (default ``default_root() / dataset_name(...)``).
        n: number of samples (> 0).
        seed: base seed.
        size: crop side in pixels (>= 16).
        presets: non-empty subset of :data:`PRESET_NAMES` (mixed uniformly per sample).
        kid_fraction: probability of a child shape, in [0, 1].
        jitter: crop scale / shift / roll jitter (False: the held-out evaluation crops).
        augment: photometric augmentation (default: same as ``jitter``).
        workers: processes (1 or more; use at most the number of cores).
        progress: show a tqdm progress bar.
        chunk: samples per chunk (> 0).
        save_masks: also write ``masks.npy`` (bool ``[n, S, S]``, the body's silhouette).
        spread: the pose sampler's spread (:func:`pliks_ref.poses.sample_poses`; 0.5 = the default
            distribution of every training and test set; smaller = poses nearer the T-pose).
        max_heading: the bodies' heading half-range, radians in [0, π] (π, the default: every direction).

    Returns:
        The dataset folder.

    Raises:
        ValueError: an argument is out of range or of the wrong type (the message names it).
        OutDirError: ``out_dir`` is a file, a symbolic link, or a folder with contents that are not a data set
            written here (nothing is rendered, nothing is removed).
        RuntimeError: called while a spawned worker process re-imports the calling script (a script that calls
            ``generate`` at top level outside ``if __name__ == "__main__":``, re-run by a worker).
    """
    check_not_bootstrapping()
    _check_generate_args(out_dir, n, seed, size, presets, kid_fraction, jitter, augment, workers, progress, chunk,
                         save_masks, spread, max_heading)
    presets = tuple(presets) if not isinstance(presets, str) else (presets,)
    augment = jitter if augment is None else augment
    a = _args(n, seed, size, presets, kid_fraction, jitter, augment, chunk, save_masks, spread, max_heading)
    out = Path(out_dir) if out_dir is not None else default_root() / dataset_name(
        n, seed, size, presets, kid_fraction, jitter, augment, chunk, save_masks, spread, max_heading)
    if verify_set(out, a, checksum=False) is None:  # a finished set is read without the lock (read-only caches)
        sweep_if_idle(out)
        return out
    refuse_foreign(out)
    with lock(out):  # one generator per folder; a second one waits here, then finds the finished set
        if verify_set(out, a, checksum=False) is None:
            return out
        refuse_foreign(out)
        sweep(out)
        tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        try:
            _render_into(tmp, a, workers if spawn_is_safe() else 1, progress, out.name)
            publish(tmp, out)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
    return out


def _check_generate_args(out_dir, n, seed, size, presets, kid_fraction, jitter, augment, workers, progress, chunk,
                         save_masks, spread, max_heading) -> None:
    """Check every argument of :func:`generate` before anything is written.

    Raises:
        ValueError: naming the first bad argument and its value.
    """
    def is_int(v):
        return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))

    def is_real(v):
        return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)

    if out_dir is not None and not isinstance(out_dir, (str, os.PathLike)):
        raise ValueError(f"out_dir must be a path (str or os.PathLike) or None, got {type(out_dir).__name__}")
    if not is_int(n) or n <= 0:
        raise ValueError(f"n must be a positive int, got {n!r}")
    if not is_int(seed) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if not is_int(size) or not 16 <= size <= _MAX_SIZE:
        raise ValueError(f"size must be an int in [16, {_MAX_SIZE}], got {size!r}")
    names = (presets,) if isinstance(presets, str) else presets
    try:
        names = tuple(names)
    except TypeError:
        raise ValueError(f"presets must be a non-empty subset of {list(PRESET_NAMES)}, got {presets!r}") from None
    if not names or any(not isinstance(p, str) or p not in PRESET_NAMES for p in names):
        raise ValueError(f"presets must be a non-empty subset of {list(PRESET_NAMES)}, got {list(names)}")
    if not is_real(kid_fraction) or not 0.0 <= kid_fraction <= 1.0:
        raise ValueError(f"kid_fraction must be a number in [0, 1], got {kid_fraction!r}")
    def is_flag(v):
        return isinstance(v, (bool, np.bool_)) or (is_int(v) and v in (0, 1))

    for name, v in (("jitter", jitter), ("progress", progress), ("save_masks", save_masks)):
        if not is_flag(v):
            raise ValueError(f"{name} must be a bool, got {v!r}")
    if augment is not None and not is_flag(augment):
        raise ValueError(f"augment must be a bool or None, got {augment!r}")
    if not is_int(workers) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    if not is_int(chunk) or chunk < 1:
        raise ValueError(f"chunk must be a positive int, got {chunk!r}")
    if not is_real(spread) or not 0.0 <= spread <= 2.0:
        raise ValueError(f"spread must be a number in [0, 2], got {spread!r}")
    if not is_real(max_heading) or not 0.0 <= max_heading <= math.pi:
        raise ValueError(f"max_heading must be a number in [0, pi], got {max_heading!r}")


def _render_into(folder: Path, a: dict, workers: int, progress: bool, name: str) -> None:
    """Render the set of arguments ``a`` into the empty ``folder``: arrays, labels, meta, then the ``done`` record.

    With ``workers > 1`` the chunks go to spawned processes; when one dies (killed, or unable to import the
    main script) the chunks not yet received are rendered in this process (the same bytes), with a warning.
    """
    n, size, chunk, save_masks = a["n"], a["size"], a["chunk"], a["save_masks"]
    t0 = time.perf_counter()
    images_path = folder / "images.npy"
    np.lib.format.open_memmap(images_path, mode="w+", dtype=np.uint8, shape=(n, size, size, 3)).flush()
    if save_masks:
        np.lib.format.open_memmap(folder / "masks.npy", mode="w+", dtype=np.bool_, shape=(n, size, size)).flush()
    tasks = [(str(images_path), s, min(chunk, n - s), c, a) for c, s in enumerate(range(0, n, chunk))]
    labels = {}
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=n, unit="img", desc=f"rendering {name}")

    def collect(results):
        for start, lab in results:
            labels[start] = lab
            if bar is not None:
                bar.update(len(lab["pose"]))

    if workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        pool = ProcessPoolExecutor(min(workers, len(tasks)), mp_context=mp.get_context("spawn"))
        try:
            collect(f.result() for f in as_completed([pool.submit(_render_chunk, t) for t in tasks]))
        except BrokenProcessPool as e:
            warnings.warn(f"a rendering worker process died ({e}); rendering the remaining chunks in this process",
                          RuntimeWarning, stacklevel=3)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    left = [t for t in tasks if t[1] not in labels]
    if left:
        threads = torch.get_num_threads()
        try:
            collect(map(_render_chunk, left))
        finally:
            torch.set_num_threads(threads)
    if bar is not None:
        bar.close()
    order = sorted(labels)
    np.savez(folder / "labels.npz", **{k: np.concatenate([labels[s][k] for s in order]) for k in LABEL_KEYS})
    meta = dict(a, presets_all=list(PRESET_NAMES), seconds=round(time.perf_counter() - t0, 2), workers=int(workers),
                image="uint8 [n, size, size, 3] RGB", pose_blendshapes=False)
    (folder / "meta.json").write_text(json.dumps(meta, indent=1))
    names = ["images.npy", "labels.npz"] + (["masks.npy"] if save_masks else [])
    (folder / "done").write_text(json.dumps(dict(a, files=file_records(folder, names))))


def load_labels(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Load ``labels.npz`` of a dataset folder.

    Args:
        path: the dataset folder (or the ``labels.npz`` file).

    Returns:
        dict of float32 arrays (see the module docstring): ``pose [n,24,3]``, ``betas [n,11]``, ...
    """
    p = Path(path)
    p = p / "labels.npz" if p.is_dir() else p
    if not p.exists():
        raise FileNotFoundError(f"no labels at {p} (run pliks_ref.learn.data.generate first)")
    with np.load(p) as z:
        return {k: z[k] for k in z.files}


class ImageDataset(Dataset):
    """A generated dataset folder as a torch ``Dataset``.

    Each item is a dict: ``image`` float32 ``[3, H, W]`` RGB in [0, 1] (not mean/std normalised),
    ``pose [24, 3]``, ``betas [11]``, ``transl [3]``, ``K [3, 3]`` (the crop's upper-triangular
    intrinsics), ``joints [24, 3]`` (camera frame), ``K_full [3, 3]``, ``bbox_center [2]``, ``bbox_size []``,
    ``rotation []`` (the crop's roll, radians), all float32 tensors, ``index`` (int), and
    ``mask`` (bool ``[H, W]``) when the folder has ``masks.npy``.
    Vertices are not stored: compute them batched with ``BodyModel(betas, pose, transl,
    pose_blendshapes=False)`` (the training model, ``num_betas=11, kid=True``).

    Args:
        path: a folder written by :func:`generate`.
        verify: also check every file's sha256 against the ``done`` record (reads the whole set once;
            the sizes are always checked).
    """

    def __init__(self, path: str | os.PathLike, verify: bool = False):
        """Load the labels (small) and check the ``done`` record; images are memory-mapped lazily."""
        self.path = Path(path)
        why = verify_set(self.path, checksum=verify)
        if why is not None:
            raise FileNotFoundError(f"{why}; run pliks_ref.learn.data.generate with the set's arguments again "
                                    f"(it re-renders a damaged or unfinished set)")
        self.labels = {k: torch.from_numpy(v) for k, v in load_labels(self.path).items()}
        self._images = None  # opened lazily (one memmap per DataLoader worker)
        self._masks = None
        self.has_masks = (self.path / "masks.npy").exists()
        self.n = int(self.labels["pose"].shape[0])

    def __len__(self) -> int:
        """Number of samples ``n``."""
        return self.n

    def __getstate__(self) -> dict:
        """Pickle without the open memmaps (each DataLoader worker reopens its own)."""
        return dict(self.__dict__, _images=None, _masks=None)

    @property
    def images(self) -> np.ndarray:
        """The ``[n, H, W, 3]`` uint8 memmap."""
        if self._images is None:
            self._images = np.load(self.path / "images.npy", mmap_mode="r")
        return self._images

    def __getitem__(self, i: int) -> dict:
        """Sample ``i`` as the dict described in the class docstring (image ``[3, H, W]`` in [0, 1])."""
        if not -self.n <= i < self.n:
            raise IndexError(f"index {i} out of range for a dataset of {self.n}")
        i = int(i) % self.n
        img = torch.from_numpy(np.array(self.images[i])).permute(2, 0, 1).float() / 255.0  # [3, H, W]
        item = {k: self.labels[k][i] for k in ("pose", "betas", "transl", "K", "joints", "K_full", "bbox_center",
                                              "bbox_size", "rotation")}
        item["image"] = img
        item["index"] = i
        if self.has_masks:
            if self._masks is None:
                self._masks = np.load(self.path / "masks.npy", mmap_mode="r")
            item["mask"] = torch.from_numpy(np.array(self._masks[i]))
        return item


def collate(ds: Dataset, idx) -> dict[str, torch.Tensor]:
    """Samples ``idx`` (any iterable of ints) of an :class:`ImageDataset` as one batch: its tensor fields stacked.

    Returns:
        dict of ``[len(idx), ...]`` tensors (``image [B, 3, S, S]``, ``pose [B, 24, 3]``, ...), as a DataLoader
        with ``batch_size = len(idx)`` would give them.
    """
    items = [ds[int(i)] for i in idx]
    if not items:
        raise ValueError("idx must name at least one sample")
    return {k: torch.stack([it[k] for it in items]) for k in items[0] if isinstance(items[0][k], torch.Tensor)}
