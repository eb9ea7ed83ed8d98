"""Safe loading and saving of SMPL-format model files (``.pkl`` and ``.npz``).

The official SMPL ``.pkl`` files (v1.0 with 10 betas, v1.1 with 300) were written with Python 2
and contain chumpy arrays and ``scipy.sparse`` matrices. A plain ``pickle.load`` would import
chumpy and, worse, execute whatever callable a tampered file names.
:class:`~pliks_ref.safe_pickle.RestrictedUnpickler` instead resolves only a short allow-list of
*data* constructors (numpy arrays and dtypes, and inert placeholders for chumpy arrays and scipy
sparse matrices whose state it reads back as plain numpy) and refuses everything else with :class:`UnsafePickleError` before anything runs. Pickle
protocols 0 to 5 are read; protocol 5's out-of-band buffers are not supplied, so a stream that
asks for one is refused as unreadable.

Limits (a model file is user input): every array the loader builds, from a pickle (numpy array,
chumpy array, scipy sparse matrix made dense) or from an ``.npz`` member, may declare at most
:data:`MAX_ARRAY_ELEMENTS` elements. The check is made on the declared shape, *before* anything is
allocated. Only the keys the loader needs (:data:`REQUIRED_KEYS` and :data:`OPTIONAL_KEYS`, or
those asked for) are converted; the other members of an ``.npz`` are never read. Any failure
while reading or converting a file is one :class:`ModelFileError` (a ``ValueError``) naming the
file and, where there is one, the key.
"""
from __future__ import annotations

import math
import os
import pickle
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .safe_pickle import (ModelFileError, RestrictedUnpickler, UnsafePickleError, _ArrayPlaceholder,
                          _ChumpyPlaceholder, _SparsePlaceholder)

__all__ = ["UnsafePickleError", "ModelFileError", "RestrictedUnpickler", "load_smpl_arrays", "save_smpl_pkl",
           "REQUIRED_KEYS", "OPTIONAL_KEYS", "MAX_ARRAY_ELEMENTS"]

REQUIRED_KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")
"""Keys every SMPL-format model file must have."""

OPTIONAL_KEYS = ("kid_shapedir", "mirror_index", "joint_names")
"""Keys :class:`~pliks_ref.body_model.BodyModel` uses when a file has them; other keys are not read."""

MAX_ARRAY_ELEMENTS = 160_000_000
"""Most elements (and longest dimension) any one array read from a model file may declare.

About 10x the largest member of any SMPL-family file: SMPL-X's ``posedirs`` is 10475 x 3 x 486 =
15.3 M elements, SMPL+H's 6890 x 3 x 459 = 9.5 M, SMPL v1.1's ``shapedirs`` 6890 x 3 x 300 = 6.2 M
(its ``posedirs`` 6890 x 3 x 207 = 4.3 M). As float64 the limit is 1.28 GB.
"""

_NUMERIC_KEYS = REQUIRED_KEYS + ("kid_shapedir", "mirror_index")
_EXPECTED_SHAPES = {"v_template": "[N, 3]", "shapedirs": "[N, 3, L]", "posedirs": "[N, 3, 207]",
                    "J_regressor": "[24, N]", "weights": "[N, 24]", "kintree_table": "[2, 24]", "f": "[F, 3]",
                    "kid_shapedir": "[N, 3]", "mirror_index": "[N]", "joint_names": "[24]"}
_MAX_DEPTH = 32  # nesting of chumpy / sparse / object-array / list values inside one key


# ----------------------------------------------------------------------------- bounded conversion
def _dims(shape: Any, what: str) -> tuple[int, ...]:
    """A declared shape as a tuple of ints; refuses a malformed one or one over :data:`MAX_ARRAY_ELEMENTS`."""
    if isinstance(shape, (int, np.integer)) and not isinstance(shape, bool):
        shape = (shape,)
    if not isinstance(shape, (tuple, list)) or not all(
            isinstance(d, (int, np.integer)) and not isinstance(d, bool) and d >= 0 for d in shape):
        raise ValueError(f"{what} has a malformed shape (expected a tuple of non-negative ints)")
    dims = [int(d) for d in shape]
    n = math.prod(dims)
    if n > MAX_ARRAY_ELEMENTS or any(d > MAX_ARRAY_ELEMENTS for d in dims):
        raise ValueError(f"{what} declares shape {dims} ({n} elements), over the limit of {MAX_ARRAY_ELEMENTS} "
                         f"elements per array (smpl_io.MAX_ARRAY_ELEMENTS)")
    return tuple(dims)


def _check_dtype(dtype: Any, what: str, allow_object: bool) -> np.dtype:
    if not isinstance(dtype, np.dtype):
        raise ValueError(f"{what} has no numpy dtype (got {type(dtype).__name__})")
    kinds = "biufcSUO" if allow_object else "biufcSU"
    if dtype.kind not in kinds or dtype.names is not None or dtype.shape != () or dtype.itemsize == 0:
        raise ValueError(f"{what} has dtype {dtype}: only plain numeric, bool or string arrays are allowed")
    return dtype


def _as_bytes(raw: Any) -> Any:
    if isinstance(raw, str):  # a Python 2 str read with encoding='latin1'
        return raw.encode("latin1")
    if isinstance(raw, (bytes, bytearray, memoryview)):
        return raw
    raise ValueError(f"array data is {type(raw).__name__}, expected bytes")


class _Converter:
    """Turns one key's unpickled value into numpy, bounded, refusing cycles and deep nesting."""

    def __init__(self) -> None:
        self.done: dict[int, Any] = {}
        self.active: set[int] = set()

    def __call__(self, value: Any, depth: int = 0) -> Any:
        if value is None or isinstance(value, (str, bytes, bool, int, float, complex, np.generic)):
            return value
        if depth > _MAX_DEPTH:
            raise ValueError(f"its value is nested more than {_MAX_DEPTH} levels deep")
        i = id(value)  # the unpickled objects stay alive while converting, so ids are unique
        if i in self.done:
            return self.done[i]
        if i in self.active:
            raise ValueError(f"its value refers to itself (a self-referencing {getattr(value, 'kind', 'object')})")
        self.active.add(i)
        try:
            out = self._convert(value, depth)
        finally:
            self.active.discard(i)
        self.done[i] = out
        return out

    def _stack(self, items: list, depth: int, what: str) -> np.ndarray:
        conv = [self(v, depth + 1) for v in items]
        total = sum(int(np.size(c)) for c in conv)
        if total > MAX_ARRAY_ELEMENTS:
            raise ValueError(f"{what} holds {total} elements, over the limit of {MAX_ARRAY_ELEMENTS} "
                             f"(smpl_io.MAX_ARRAY_ELEMENTS)")
        out = np.asarray(conv)
        if out.dtype == object:
            raise ValueError(f"{what} holds Python objects or ragged arrays, not a numeric array")
        return out

    def _convert(self, v: Any, depth: int) -> Any:
        if isinstance(v, _ArrayPlaceholder):
            return self._array(v, depth)
        if isinstance(v, _ChumpyPlaceholder):
            s = getattr(v, "_state", None)
            for field in ("x", "r"):
                if isinstance(s, dict) and field in s:
                    x = self(s[field], depth + 1)
                    if not isinstance(x, (np.ndarray, np.generic, int, float, bool)):
                        raise ValueError(f"its chumpy array's '{field}' is {type(x).__name__}, not an array")
                    return np.asarray(x)
            raise ValueError("it is a chumpy object with no array payload ('x'); only plain chumpy arrays (Ch) "
                             "are supported")
        if isinstance(v, _SparsePlaceholder):
            return self._sparse(v, depth)
        if isinstance(v, (list, tuple)):
            return self._stack(list(v), depth, f"a {type(v).__name__} of {len(v)} items")
        raise ValueError(f"its value is a {type(v).__name__}, not an array")

    def _array(self, ph: _ArrayPlaceholder, depth: int) -> np.ndarray:
        args = ph._args
        if args[0] == "frombuffer":
            _, buf, dtype, shape, order, axis_order = args
            shape = _dims(shape, "a numpy array")
            n = math.prod(shape)
            dtype = _check_dtype(dtype, "a numpy array", allow_object=False)
            buf = _as_bytes(buf)
            nbytes = memoryview(buf).nbytes
            if nbytes != n * dtype.itemsize:
                raise ValueError(f"a numpy array declares shape {list(shape)} of {dtype} ({n * dtype.itemsize} "
                                 f"bytes) but its buffer holds {nbytes} bytes")
            if order not in ("C", "F", "K"):
                raise ValueError(f"a numpy array has memory order {order!r}")
            arr = np.frombuffer(buf, dtype=dtype)
            if order == "K" and axis_order is not None:
                if not isinstance(axis_order, (tuple, list)) or sorted(axis_order) != list(range(len(shape))):
                    raise ValueError(f"a numpy array has axis order {axis_order!r}")
                arr = arr.reshape(shape, order="C").transpose(tuple(axis_order))
            else:
                arr = arr.reshape(shape, order="F" if order == "F" else "C")
            return arr if arr.flags.writeable else arr.copy()
        _, shape0, typecode = args
        state = getattr(ph, "_state", None)
        if state is None:  # no BUILD: the array _reconstruct made, empty in practice
            shape0 = _dims(shape0, "a numpy array")
            dt = np.dtype(bytes(_as_bytes(typecode)).decode("latin1"))
            dt = _check_dtype(dt, "a numpy array", allow_object=False)
            return np.zeros(shape0, dt)
        if not isinstance(state, tuple) or len(state) not in (4, 5):
            raise ValueError("a numpy array has a malformed pickled state")
        shape, dtype, fortran, raw = state[-4:]
        shape = _dims(shape, "a numpy array")
        n = math.prod(shape)
        dtype = _check_dtype(dtype, "a numpy array", allow_object=True)
        if dtype == object:
            if not isinstance(raw, list) or len(raw) != n:
                raise ValueError(f"an object array declares {n} elements but holds "
                                 f"{len(raw) if isinstance(raw, list) else type(raw).__name__}")
            out = self._stack(raw, depth, f"an object array of {n} elements") if n else np.zeros(0)
            return out.reshape(shape + out.shape[1:], order="F" if fortran else "C")
        raw = _as_bytes(raw)
        if len(raw) != n * dtype.itemsize:
            raise ValueError(f"a numpy array declares shape {list(shape)} of {dtype} ({n * dtype.itemsize} bytes) "
                             f"but holds {len(raw)} bytes")
        arr = np.ndarray.__new__(np.ndarray, (0,), np.uint8)
        arr.__setstate__((1, shape, dtype, bool(fortran), raw))
        return arr if arr.flags.writeable else arr.copy()

    def _index(self, s: dict, name: str, n: int | None, bound: int, depth: int) -> np.ndarray:
        if name not in s:
            raise ValueError(f"its scipy.sparse matrix has no '{name}'")
        a = np.asarray(self(s[name], depth + 1))
        if a.ndim != 1 or a.dtype.kind not in "iu" or (n is not None and len(a) != n):
            raise ValueError(f"its scipy.sparse matrix's '{name}' must be a 1-D integer array"
                             + (f" of length {n}" if n is not None else "") + f", got {a.dtype} {list(a.shape)}")
        if len(a) and (a.min() < 0 or a.max() >= bound):
            raise ValueError(f"its scipy.sparse matrix's '{name}' has entries outside [0, {bound})")
        return a.astype(np.int64)

    def _sparse(self, ph: _SparsePlaceholder, depth: int) -> np.ndarray:
        s = getattr(ph, "_state", None)
        if not isinstance(s, dict):
            raise ValueError("it is a scipy.sparse matrix without its pickled state")
        shape = s.get("_shape", s.get("shape"))
        if not isinstance(shape, tuple) or len(shape) != 2:
            raise ValueError(f"its scipy.sparse matrix has shape {shape!r}, expected (rows, cols)")
        rows, cols = _dims(shape, "its scipy.sparse matrix")
        if "data" not in s:
            raise ValueError("its scipy.sparse matrix has no 'data'")
        data = np.asarray(self(s["data"], depth + 1))
        if data.ndim != 1 or data.dtype.kind not in "biuf":
            raise ValueError(f"its scipy.sparse matrix's 'data' must be a 1-D numeric array, got {data.dtype} "
                             f"{list(data.shape)}")
        data = data.astype(np.float64)
        out = np.zeros((rows, cols), dtype=np.float64)
        if ph.fmt == "coo":
            if "coords" in s and isinstance(s["coords"], (tuple, list)) and len(s["coords"]) == 2:
                s = {**s, "row": s["coords"][0], "col": s["coords"][1]}
            row = self._index(s, "row", len(data), rows, depth)
            col = self._index(s, "col", len(data), cols, depth)
            np.add.at(out, (row, col), data)
            return out
        major, minor = (cols, rows) if ph.fmt == "csc" else (rows, cols)
        indices = self._index(s, "indices", len(data), minor, depth)
        indptr = self._index(s, "indptr", major + 1, len(data) + 1, depth)
        if indptr[0] != 0 or np.any(np.diff(indptr) < 0):
            raise ValueError("its scipy.sparse matrix's 'indptr' must start at 0 and not decrease")
        nnz = int(indptr[-1])
        major_idx = np.repeat(np.arange(major), np.diff(indptr))
        idx = (indices[:nnz], major_idx) if ph.fmt == "csc" else (major_idx, indices[:nnz])
        np.add.at(out, idx, data[:nnz])
        return out


def _finish(value: Any, key: str) -> Any:
    """Last check on a converted value: the keys that must be numeric are."""
    if key in _NUMERIC_KEYS:
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"it must be a numeric array, got dtype {arr.dtype}")
    return value


# ----------------------------------------------------------------------------- readers
def _read_pkl(path: Path, keys: tuple[str, ...]) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            data = RestrictedUnpickler(fh, encoding="latin1").load()
    except UnsafePickleError as exc:
        raise UnsafePickleError(f"{path}: {exc}") from None
    except Exception as exc:  # truncated / corrupt / out-of-band buffer / a declared size too big to allocate
        raise ModelFileError(f"{path}: not a readable SMPL .pkl file ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise ModelFileError(f"{path}: expected a pickled dict of arrays, got {type(data).__name__}")
    values = {str(k): v for k, v in data.items()}
    convert = _Converter()
    out = {}
    for key in keys:
        if key not in values:
            continue
        try:
            out[key] = _finish(convert(values[key]), key)
        except Exception as exc:  # incl. MemoryError / RecursionError / KeyError: never raw
            raise _key_error(path, key, exc) from None
    return out


def _key_error(path: Path, key: str, exc: BaseException) -> ModelFileError:
    """One ModelFileError (or UnsafePickleError) naming the file, the key and its expected shape."""
    where = f"{path}: key '{key}'" + (f" (expected {_EXPECTED_SHAPES[key]})" if key in _EXPECTED_SHAPES else "")
    if isinstance(exc, UnsafePickleError):
        return UnsafePickleError(f"{where}: {exc}")
    return ModelFileError(f"{where}: " + (str(exc) if type(exc) is ValueError else f"{type(exc).__name__}: {exc}"))


def _read_npy_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    """One ``.npy`` member of an ``.npz``: header checked (dtype, declared size vs the limit and the data) first."""
    with zf.open(info) as fp:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
        else:
            raise ValueError(f"unsupported .npy format version {version} (1.0 and 2.0 are read)")
        header_end = fp.tell()
    if dtype.hasobject:
        raise ValueError("it is an object array (needs pickle): not allowed in a model .npz")
    n = math.prod(_dims(shape, "it"))
    _check_dtype(dtype, "it", allow_object=False)
    need = header_end + n * dtype.itemsize
    if info.file_size < need:
        raise ValueError(f"it declares shape {list(shape)} of {dtype} ({n * dtype.itemsize} bytes) but the member "
                         f"holds {max(info.file_size - header_end, 0)} bytes of data (truncated)")
    with zf.open(info) as fp:
        return np.lib.format.read_array(fp, allow_pickle=False)


def _read_npz(path: Path, keys: tuple[str, ...]) -> dict[str, Any]:
    try:
        zf = zipfile.ZipFile(path)
    except Exception as exc:  # BadZipFile, OSError, EOFError, ...
        raise ModelFileError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from None
    out = {}
    with zf:
        names = set(zf.namelist())
        for key in keys:
            member = f"{key}.npy" if f"{key}.npy" in names else (key if key in names else None)
            if member is None:
                continue
            try:
                out[key] = _finish(_read_npy_member(zf, zf.getinfo(member)), key)
            except Exception as exc:  # incl. MemoryError, zlib / CRC errors: never raw
                raise _key_error(path, key, exc) from None
    return out


def load_smpl_arrays(path: str | os.PathLike, keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """Read an SMPL-format model file into a dict of numpy arrays, safely and with bounded memory.

    Args:
        path: an official SMPL ``.pkl`` (chumpy / scipy.sparse inside are fine; pickle protocols
            0-5), a plain-numpy ``.pkl`` (as written by :func:`save_smpl_pkl`) or an ``.npz`` with
            the same keys (read without pickle).
        keys: keys to read besides :data:`REQUIRED_KEYS` (default :data:`OPTIONAL_KEYS`, the ones
            :class:`~pliks_ref.body_model.BodyModel` uses). Other keys are not converted (``.pkl``)
            or not read at all (``.npz``).

    Returns:
        dict with :data:`REQUIRED_KEYS` and those of ``keys`` the file has; sparse matrices and
        chumpy arrays become dense ``np.ndarray``. Shapes are validated by ``BodyModel``.

    Raises:
        FileNotFoundError: the file does not exist.
        UnsafePickleError: the pickle references code or classes outside the allow-list (also a
            :class:`ModelFileError`).
        ModelFileError: unreadable file, a required key missing, or a key that cannot be converted
            (malformed, self-referencing, not numeric, or declaring more than
            :data:`MAX_ARRAY_ELEMENTS` elements); the message names the file and the key.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"SMPL model file not found: {path}")
    extra = OPTIONAL_KEYS if keys is None else ((keys,) if isinstance(keys, str) else tuple(keys))
    wanted = tuple(dict.fromkeys(REQUIRED_KEYS + tuple(extra)))
    if path.suffix == ".npz":
        data = _read_npz(path, wanted)
    elif path.suffix in (".pkl", ".pickle"):
        data = _read_pkl(path, wanted)
    else:
        raise ModelFileError(f"{path}: unknown model file type '{path.suffix}' (expected .pkl or .npz)")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise ModelFileError(f"{path}: missing required key(s) {missing}; an SMPL model file needs {list(REQUIRED_KEYS)}")
    return data


def save_smpl_pkl(arrays: dict[str, np.ndarray], path: str | os.PathLike) -> None:
    """Write SMPL's keys as a plain-numpy pickle (no chumpy, no scipy) that ``smplx.SMPL`` loads unchanged.

    Args:
        arrays: at least :data:`REQUIRED_KEYS` as numpy arrays.
        path: output ``.pkl`` path.
    """
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
        raise ModelFileError(f"save_smpl_pkl: missing key(s) {missing}")
    out = {k: np.ascontiguousarray(arrays[k]) for k in arrays}
    with open(path, "wb") as fh:
        pickle.dump(out, fh, protocol=4)
