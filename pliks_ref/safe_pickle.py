r"""The restricted unpickler for SMPL-format ``.pkl`` files: data constructors only, nothing runs.

:class:`RestrictedUnpickler` resolves a short allow-list of *data* constructors (numpy arrays and
dtypes, and inert placeholders for chumpy arrays and scipy sparse matrices) and refuses every other
global with :class:`UnsafePickleError` before anything runs. numpy's reconstructors only *record*
their call on a placeholder; :mod:`pliks_ref.smpl_io` builds the arrays afterwards, with their
declared sizes bounded (:data:`pliks_ref.smpl_io.MAX_ARRAY_ELEMENTS`).
"""
from __future__ import annotations

import pickle
from typing import Any

import numpy as np

__all__ = ["ModelFileError", "UnsafePickleError", "RestrictedUnpickler"]


class ModelFileError(ValueError):
    """Raised for a missing, unreadable or malformed model file (names the file and the key)."""


class UnsafePickleError(pickle.UnpicklingError, ModelFileError):
    """Raised when a pickle asks for anything but numpy / scipy.sparse / chumpy array data."""


# ----------------------------------------------------------------------------- inert placeholders
class _FrozenMeta(type):
    """Metaclass of the placeholders: a pickle's BUILD cannot set attributes on their classes."""

    def __setattr__(cls, name: str, value: Any) -> None:
        raise UnsafePickleError(f"refusing to set attribute '{name}' on a class from the pickle")


class _Placeholder(metaclass=_FrozenMeta):
    """Inert stand-in for a pickled object: it only records its constructor arguments and state."""

    kind = "object"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        object.__setattr__(self, "_args", args)

    def __setstate__(self, state: Any) -> None:
        object.__setattr__(self, "_state", state)


class _ChumpyPlaceholder(_Placeholder):
    kind = "chumpy"


class _SparsePlaceholder(_Placeholder):
    kind = "sparse"
    fmt = "csc"


class _ArrayPlaceholder(_Placeholder):
    """A numpy array as pickled (``_reconstruct`` + state, or protocol 5's ``_frombuffer``); built on conversion."""

    kind = "ndarray"


class _Frozen:
    """A callable the pickle may use but not modify: a BUILD (state or attributes) on it is refused."""

    __slots__ = ("_fn", "_name")

    def __init__(self, fn: Any, name: str) -> None:
        object.__setattr__(self, "_fn", fn)
        object.__setattr__(self, "_name", name)

    def __call__(self, *args: Any) -> Any:
        return self._fn(*args)

    def __setattr__(self, name: str, value: Any) -> None:
        raise UnsafePickleError(f"refusing to set attribute '{name}' on {self._name} from the pickle")

    def __setstate__(self, state: Any) -> None:
        raise UnsafePickleError(f"refusing to set state on {self._name} from the pickle")

    def __repr__(self) -> str:
        return self._name


def _call_ndarray(*args: Any) -> Any:
    raise UnsafePickleError("refusing to call numpy.ndarray from the pickle (only numpy's own reconstructors)")


# What the pickle gets for ``numpy.ndarray``: usable only as ``_reconstruct``'s first argument.
_NDARRAY = _Frozen(_call_ndarray, "numpy.ndarray")


def _placeholder_class(base: type, name: str, **attrs: Any) -> type:
    return _FrozenMeta(name, (base,), dict(attrs))


def _reconstruct(cls: Any, shape: Any, typecode: Any) -> _ArrayPlaceholder:
    """Stand-in for numpy's ``_reconstruct``: records the call; the array is built, bounded, on conversion."""
    if cls is not _NDARRAY:
        raise UnsafePickleError(f"numpy _reconstruct called with {type(cls).__name__}: only numpy.ndarray is allowed")
    ph = _ArrayPlaceholder()
    object.__setattr__(ph, "_args", ("reconstruct", shape, typecode))
    return ph


def _frombuffer(buf: Any, dtype: Any, shape: Any, order: Any, axis_order: Any = None) -> _ArrayPlaceholder:
    """Stand-in for numpy's ``_frombuffer`` (protocol 5): records the call; built, bounded, on conversion."""
    ph = _ArrayPlaceholder()
    object.__setattr__(ph, "_args", ("frombuffer", buf, dtype, shape, order, axis_order))
    return ph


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


def _bytes_like(kind: type):
    """Safe ``bytes`` / ``bytearray``: from nothing, bytes, or (str, 'latin-1'); never from a count."""
    def make(*args: Any) -> Any:
        if not args:
            return kind()
        if len(args) == 1 and isinstance(args[0], (bytes, bytearray)):
            return kind(args[0])
        if len(args) == 2 and isinstance(args[0], str) and args[1] in ("latin1", "latin-1"):
            return kind(args[0], "latin-1")
        raise UnsafePickleError(f"{kind.__name__}() called with {[type(a).__name__ for a in args]}: only "
                                f"bytes or (str, 'latin-1') are allowed (a count would allocate unchecked)")
    return make


# Inert data constructors that chumpy / scipy / numpy states contain; none can run code or allocate unchecked.
_SAFE_BUILTINS = {"object": object, "set": set, "frozenset": frozenset, "complex": complex, "slice": slice,
                  "bytearray": _Frozen(_bytes_like(bytearray), "bytearray"),
                  "bytes": _Frozen(_bytes_like(bytes), "bytes")}
_RECONSTRUCT = _Frozen(_reconstruct, "numpy _reconstruct")
_FROMBUFFER = _Frozen(_frombuffer, "numpy _frombuffer")
_RECONSTRUCTOR = _Frozen(_reconstructor, "copyreg._reconstructor")
_ENCODE = _Frozen(_latin1_encode, "_codecs.encode")

_NUMPY_ALLOWED = {
    ("numpy", "ndarray"): _NDARRAY, ("numpy", "dtype"): np.dtype,
    ("numpy.core.multiarray", "_reconstruct"): _RECONSTRUCT, ("numpy._core.multiarray", "_reconstruct"): _RECONSTRUCT,
    ("numpy.core.numeric", "_frombuffer"): _FROMBUFFER, ("numpy._core.numeric", "_frombuffer"): _FROMBUFFER,
    ("numpy.core.multiarray", "scalar"): None, ("numpy._core.multiarray", "scalar"): None,
}


def _numpy_scalar() -> Any:
    mod = np._core.multiarray if hasattr(np, "_core") else np.core.multiarray  # numpy 2 moved it
    return mod.scalar


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler that rebuilds only numpy / scipy.sparse / chumpy-array data and refuses anything else.

    Allowed: ``numpy.ndarray`` (only as the argument of numpy's ``_reconstruct``), ``numpy.dtype``,
    numpy's ``_reconstruct`` and ``_frombuffer`` (protocol 5; both recorded, and the array built on
    conversion after its declared size is checked against :data:`MAX_ARRAY_ELEMENTS`) and
    ``scalar``, ``copyreg._reconstructor`` (only for the placeholders below), inert builtins
    (``set``, ``frozenset``, ``complex``, ``slice``, ``object``, and ``bytes`` / ``bytearray`` from
    bytes or a latin-1 str, never from a count), ``_codecs.encode`` (str -> latin-1 bytes only),
    ``chumpy.*`` classes (as inert placeholders whose ``x`` array is read back), and
    ``scipy.sparse`` csc/csr/coo matrices (as placeholders converted to dense numpy). Any other
    global (``os.system``, ``builtins.eval``, ``subprocess.Popen``, ``pickle.PickleBuffer``, ...)
    raises :class:`UnsafePickleError` naming it, before it is called. No out-of-band buffers are
    given, so protocol 5's ``NEXT_BUFFER`` fails as unreadable.
    """

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _NUMPY_ALLOWED:
            return _NUMPY_ALLOWED[(module, name)] or _numpy_scalar()
        if module in ("copyreg", "copy_reg") and name == "_reconstructor":
            return _RECONSTRUCTOR
        if module in ("__builtin__", "builtins") and name in _SAFE_BUILTINS:
            return _SAFE_BUILTINS[name]
        if module == "_codecs" and name == "encode":
            return _ENCODE
        if module == "chumpy" or module.startswith("chumpy."):
            return _placeholder_class(_ChumpyPlaceholder, f"_Chumpy_{name}")
        if module == "scipy.sparse" or module.startswith("scipy.sparse."):
            for fmt in ("csc", "csr", "coo"):
                if name in (f"{fmt}_matrix", f"{fmt}_array"):
                    return _placeholder_class(_SparsePlaceholder, f"_Sparse_{fmt}", fmt=fmt)
        raise UnsafePickleError(
            f"refusing to load global '{module}.{name}' from the pickle: only numpy, scipy.sparse and chumpy "
            f"array data are allowed in an SMPL model file")
