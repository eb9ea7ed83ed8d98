r"""The restricted unpickler for SMPL-format ``.pkl`` files: data constructors only, nothing runs.

:class:`RestrictedUnpickler` resolves a short allow-list of *data* constructors (numpy arrays and
dtypes, and inert placeholders for chumpy arrays and scipy sparse matrices) and refuses every other
global with :class:`UnsafePickleError` before anything runs. numpy's reconstructors only *record*
their call on a placeholder; :mod:`pliks_ref.smpl_io` builds the arrays afterwards, with their
declared sizes bounded (:data:`pliks_ref.smpl_io.MAX_ARRAY_ELEMENTS`).

Before unpickling, the opcodes are scanned (:func:`check_expansion`, no object is built) for values
that shared references (the memo) make far larger than the file: a few hundred bytes can describe a
list holding the same list twice, 31 levels deep, i.e. 2³¹ elements once converted. Such a pickle
is refused before anything is unpickled.
"""
from __future__ import annotations

import io
import pickle
import pickletools
from typing import Any

import numpy as np

__all__ = ["ModelFileError", "UnsafePickleError", "RestrictedUnpickler", "check_expansion", "MAX_EXPANSION",
           "MAX_EXPANSION_FACTOR"]

MAX_EXPANSION = 1 << 22  # elements (8-byte units) any pickle may expand to through shared references
MAX_EXPANSION_FACTOR = 8  # a larger pickle may expand to this many times what it stores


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


# ----------------------------------------------------------------------------- expansion scan
class _Node:
    """A container-like value in the scan: its own weight plus the containers it refers to (shared ones too)."""

    __slots__ = ("weight", "children")

    def __init__(self, weight: int, children: list) -> None:
        self.weight = weight
        self.children = children


_MARK = object()
_SCALARS = frozenset({pickletools.pyint, pickletools.pylong, pickletools.pyinteger_or_bool, pickletools.pybool,
                      pickletools.pyfloat, pickletools.pystring, pickletools.pybytes, pickletools.pybytes_or_str,
                      pickletools.pyunicode, pickletools.pynone})
_MUTATORS = frozenset({"APPEND", "APPENDS", "SETITEM", "SETITEMS", "ADDITEMS", "BUILD"})


_OPCODES = {op.code.encode("latin-1"): op for op in pickletools.opcodes}
_LENGTH_PREFIX = {pickletools.TAKEN_FROM_ARGUMENT1: ("<B", 1), pickletools.TAKEN_FROM_ARGUMENT4: ("<i", 4),
                  pickletools.TAKEN_FROM_ARGUMENT4U: ("<I", 4), pickletools.TAKEN_FROM_ARGUMENT8U: ("<Q", 8)}


def _opcodes(file: Any):
    """Yield ``(opcode, argument, payload bytes)`` of one pickle, through STOP (as :func:`pickletools.genops`, but a
    length-prefixed payload (string, bytes, long) is skipped, not read: its argument is None).

    Raises:
        ValueError: an unknown opcode, or a pickle that ends early.
    """
    import struct

    pos = file.tell()
    end = file.seek(0, io.SEEK_END)
    file.seek(pos)
    while True:
        op = _OPCODES.get(file.read(1))
        if op is None:
            raise ValueError("unknown opcode or end of data")
        desc, arg, size = op.arg, None, 0
        if desc is not None and desc.n in _LENGTH_PREFIX:
            fmt, k = _LENGTH_PREFIX[desc.n]
            raw = file.read(k)
            if len(raw) != k:
                raise ValueError("truncated length")
            size = struct.unpack(fmt, raw)[0]
            if size < 0 or file.seek(size, io.SEEK_CUR) > end:
                raise ValueError("payload past the end")
        elif desc is not None:
            arg = desc.reader(file)
            size = len(arg) if isinstance(arg, (str, bytes, bytearray)) else 0
        yield op, arg, size
        if op.name == "STOP":
            return


def _expanded(root: Any, limit: int) -> int:
    """The weight of ``root`` with every reference expanded (a reference cycle counts once), capped at ``limit + 1``."""
    if not isinstance(root, _Node):
        return root
    done: dict[int, int] = {}
    active = {id(root)}
    work = [(root, 0)]
    acc = [root.weight]
    while work:
        node, i = work[-1]
        if i < len(node.children):
            work[-1] = (node, i + 1)
            child = node.children[i]
            if id(child) in done:
                acc[-1] += done[id(child)]
            elif id(child) in active:
                acc[-1] += 1
            else:
                active.add(id(child))
                work.append((child, 0))
                acc.append(child.weight)
        else:
            work.pop()
            active.discard(id(node))
            done[id(node)] = value = acc.pop()
            if not acc:
                return value
            acc[-1] += value
        if acc[-1] > limit:
            return limit + 1
    return done[id(root)]


def check_expansion(file: Any) -> None:
    """Scan one pickle's opcodes from ``file`` and refuse it when shared references expand it far beyond its size.

    The scan follows the pickle machine's stack and memo without building any object: every value weighs about
    its size in 8-byte elements, a container the sum of its items, and a memo reference as much as the value it
    names. A pickle is refused when its result weighs more than :data:`MAX_EXPANSION` and more than
    :data:`MAX_EXPANSION_FACTOR` times the total weight of the values it stores (each counted once). Memory is
    proportional to the number of container opcodes. A pickle the scan cannot follow is left to the unpickler
    (which refuses it).

    Args:
        file: a binary file positioned at the pickle (read, not rewound).

    Raises:
        UnsafePickleError: the pickle expands too far.
    """
    stack: list = []
    memo: dict = {}
    stored = 0
    root = None
    try:
        for op, arg, nbytes in _opcodes(file):
            name = op.name
            if name == "MARK":
                stack.append(_MARK)
            elif name in ("PUT", "BINPUT", "LONG_BINPUT"):
                memo[arg] = stack[-1]
            elif name == "MEMOIZE":
                memo[len(memo)] = stack[-1]
            elif name in ("GET", "BINGET", "LONG_BINGET"):
                stack.append(memo[arg])
            elif name == "DUP":
                stack.append(stack[-1])
            elif name == "STOP":
                root = stack.pop()
                break
            else:
                before = op.stack_before
                if pickletools.markobject in before:
                    k = len(stack) - 1 - stack[::-1].index(_MARK)
                    popped = stack[k + 1:]
                    del stack[k:]
                    below = before.index(pickletools.markobject)
                else:
                    popped, below = [], len(before)
                if below:
                    if len(stack) < below:
                        return
                    popped = stack[-below:] + popped
                    del stack[-below:]
                if any(p is _MARK for p in popped):
                    return
                if not op.stack_after:
                    continue
                if name in _MUTATORS:
                    target = popped[0]
                    if not isinstance(target, _Node):
                        return
                    for p in popped[1:]:
                        if isinstance(p, _Node):
                            target.children.append(p)
                        else:
                            target.weight += p
                    stack.append(target)
                    continue
                w = 1 + nbytes // 8
                stored += w
                if not popped and op.stack_after[0] in _SCALARS:
                    stack.append(w)
                else:
                    stack.append(_Node(w + sum(p for p in popped if not isinstance(p, _Node)),
                                       [p for p in popped if isinstance(p, _Node)]))
    except Exception:  # not a pickle the scan can follow: the unpickler reports it
        return
    if root is None:
        return
    limit = max(MAX_EXPANSION, MAX_EXPANSION_FACTOR * stored)
    if _expanded(root, limit) > limit:
        raise UnsafePickleError(
            f"refusing the pickle: through shared (memo) references its value expands to more than {limit} elements "
            f"while it stores {stored}; an SMPL model file holds its arrays once")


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
    given, so protocol 5's ``NEXT_BUFFER`` fails as unreadable. :meth:`load` first runs
    :func:`check_expansion` on the pickle (an unseekable file is read into memory for that).
    """

    def __init__(self, file: Any, **kwargs: Any) -> None:
        """Args: as :class:`pickle.Unpickler` (``file`` a binary file; read once more by the scan)."""
        if not (hasattr(file, "seekable") and file.seekable()):
            file = io.BytesIO(file.read())
        super().__init__(file, **kwargs)
        self._source = file

    def load(self) -> Any:
        """Unpickle one value after :func:`check_expansion`.

        Raises:
            UnsafePickleError: a refused global, or a pickle that expands too far.
        """
        pos = self._source.tell()
        try:
            check_expansion(self._source)
        finally:
            self._source.seek(pos)
        return super().load()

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
