"""Safe loading and saving of SMPL-format model files (``.pkl`` and ``.npz``).

The official SMPL ``.pkl`` files (v1.0 with 10 betas, v1.1 with 300) were written with Python 2
and contain chumpy arrays and ``scipy.sparse`` matrices. A plain ``pickle.load`` would import
chumpy and, worse, execute whatever callable a tampered file names. :class:`RestrictedUnpickler`
instead resolves only a short allow-list of *data* constructors (numpy arrays and dtypes, and
inert placeholders for chumpy arrays and scipy sparse matrices whose state it reads back as plain
numpy) and refuses everything else with :class:`UnsafePickleError` before anything runs.
"""
from __future__ import annotations

import io
import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["UnsafePickleError", "ModelFileError", "RestrictedUnpickler", "load_smpl_arrays", "save_smpl_pkl",
           "REQUIRED_KEYS"]

REQUIRED_KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f")


class UnsafePickleError(pickle.UnpicklingError):
    """Raised when a pickle asks for anything but numpy / scipy.sparse / chumpy array data."""


class ModelFileError(ValueError):
    """Raised for a missing, unreadable or malformed model file (names the file and the key)."""


class _Placeholder:
    """Inert stand-in for a chumpy array or scipy sparse matrix: it only records its pickled state."""

    kind = "object"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._args = args

    def __setstate__(self, state: Any) -> None:
        self._state = state

    def to_numpy(self) -> np.ndarray:
        raise NotImplementedError


class _ChumpyPlaceholder(_Placeholder):
    kind = "chumpy"

    def to_numpy(self) -> np.ndarray:
        state = getattr(self, "_state", None)
        if isinstance(state, dict) and "x" in state:
            return np.asarray(_to_numpy(state["x"]))
        if isinstance(state, dict) and "r" in state:
            return np.asarray(_to_numpy(state["r"]))
        raise UnsafePickleError("a chumpy object in the pickle has no array payload ('x'); only plain chumpy "
                                "arrays (Ch) are supported")


class _SparsePlaceholder(_Placeholder):
    kind = "sparse"
    fmt = "csc"

    def to_numpy(self) -> np.ndarray:
        s = getattr(self, "_state", None)
        if not isinstance(s, dict):
            raise UnsafePickleError("a scipy.sparse matrix in the pickle has no state")
        shape = tuple(int(v) for v in s.get("_shape", s.get("shape")))
        data = np.asarray(s["data"], dtype=np.float64)
        out = np.zeros(shape, dtype=np.float64)
        if self.fmt == "coo":
            row, col = np.asarray(s.get("row", s.get("coords", [None, None])[0])), np.asarray(
                s.get("col", s.get("coords", [None, None])[1]))
            np.add.at(out, (row, col), data)
            return out
        indices, indptr = np.asarray(s["indices"]), np.asarray(s["indptr"])
        for major in range(len(indptr) - 1):
            sl = slice(indptr[major], indptr[major + 1])
            if self.fmt == "csc":
                np.add.at(out[:, major], indices[sl], data[sl])
            else:
                np.add.at(out[major], indices[sl], data[sl])
        return out


def _sparse_class(fmt: str) -> type:
    return type(f"_Sparse_{fmt}", (_SparsePlaceholder,), {"fmt": fmt})


def _reconstructor(cls: type, base: type, state: Any) -> Any:
    """Safe version of ``copyreg._reconstructor`` restricted to our placeholders."""
    if not (isinstance(cls, type) and issubclass(cls, _Placeholder)) or base is not object or state is not None:
        raise UnsafePickleError(f"copyreg._reconstructor called with {cls!r}, {base!r}: refused")
    return cls.__new__(cls)


def _latin1_encode(text: Any, encoding: str = "utf-8") -> bytes:
    """Safe ``_codecs.encode`` (protocol-2 pickles store bytes as ``encode(str, 'latin1')``): str -> bytes only."""
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
        raise UnsafePickleError(f"_codecs.encode called with {type(text).__name__}, {encoding!r}: refused")
    return text.encode("latin1")


# Inert data constructors that chumpy / scipy states contain; none can run code.
_SAFE_BUILTINS = {"object": object, "set": set, "frozenset": frozenset, "complex": complex, "bytearray": bytearray,
                  "slice": slice}

_NUMPY_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
}


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler that rebuilds only numpy / scipy.sparse / chumpy-array data and refuses anything else.

    Allowed: ``numpy.ndarray``, ``numpy.dtype``, numpy's ``_reconstruct`` and ``scalar``,
    ``copyreg._reconstructor`` (only for the placeholders below), inert builtins (``set``,
    ``frozenset``, ``complex``, ``bytearray``, ``slice``, ``object``), ``_codecs.encode`` (str -> latin-1 bytes only), ``chumpy.*`` classes (as inert
    placeholders whose ``x`` array is read back), and ``scipy.sparse`` csc/csr/coo matrices (as
    placeholders converted to dense numpy). Any other global (``os.system``, ``builtins.eval``,
    ``subprocess.Popen``, ...) raises :class:`UnsafePickleError` naming it, before it is called.
    """

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _NUMPY_ALLOWED:
            if module.startswith("numpy.core.") and hasattr(np, "_core"):
                module = "numpy._core." + module[len("numpy.core."):]  # numpy 2 moved it; avoid the shim's warning
            mod = __import__(module, fromlist=[name])
            return getattr(mod, name)
        if module in ("copyreg", "copy_reg") and name == "_reconstructor":
            return _reconstructor
        if module in ("__builtin__", "builtins") and name in _SAFE_BUILTINS:
            return _SAFE_BUILTINS[name]
        if module == "_codecs" and name == "encode":
            return _latin1_encode
        if module == "chumpy" or module.startswith("chumpy."):
            return type(f"_Chumpy_{name}", (_ChumpyPlaceholder,), {})
        if module == "scipy.sparse" or module.startswith("scipy.sparse."):
            for fmt in ("csc", "csr", "coo"):
                if name in (f"{fmt}_matrix", f"{fmt}_array"):
                    return _sparse_class(fmt)
        raise UnsafePickleError(
            f"refusing to load global '{module}.{name}' from the pickle: only numpy, scipy.sparse and chumpy "
            f"array data are allowed in an SMPL model file")


def _to_numpy(value: Any) -> Any:
    if isinstance(value, _Placeholder):
        return value.to_numpy()
    if isinstance(value, np.ndarray) and value.dtype == object:
        return np.asarray([_to_numpy(v) for v in value.ravel()]).reshape(value.shape)
    return value


def _read_pkl(path: Path) -> dict[str, Any]:
    with open(path, "rb") as fh:
        raw = fh.read()
    try:
        data = RestrictedUnpickler(io.BytesIO(raw), encoding="latin1").load()
    except UnsafePickleError:
        raise
    except Exception as exc:  # truncated / corrupt
        raise ModelFileError(f"{path}: not a readable SMPL .pkl file ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise ModelFileError(f"{path}: expected a pickled dict of arrays, got {type(data).__name__}")
    return {str(k): _to_numpy(v) for k, v in data.items()}


def _read_npz(path: Path) -> dict[str, Any]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise ModelFileError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from None
    except ValueError as exc:  # object arrays need pickle: refused
        raise ModelFileError(f"{path}: {exc} (object arrays are not allowed in a model .npz)") from None


def load_smpl_arrays(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read an SMPL-format model file into a dict of numpy arrays, safely.

    Args:
        path: an official SMPL ``.pkl`` (chumpy / scipy.sparse inside are fine), a plain-numpy
            ``.pkl`` (as written by :func:`save_smpl_pkl`) or an ``.npz`` with the same keys.

    Returns:
        dict with at least :data:`REQUIRED_KEYS`; sparse matrices and chumpy arrays become dense
        ``np.ndarray``. Shapes are validated by ``BodyModel``.

    Raises:
        FileNotFoundError: the file does not exist.
        UnsafePickleError: the pickle references code or classes outside the allow-list.
        ModelFileError: unreadable file, or a required key is missing.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"SMPL model file not found: {path}")
    if path.suffix == ".npz":
        data = _read_npz(path)
    elif path.suffix in (".pkl", ".pickle"):
        data = _read_pkl(path)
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
