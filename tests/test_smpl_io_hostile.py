"""Hostile and unusual model files: every failure is one clear ModelFileError naming the
file and the key, declared sizes are bounded before anything is allocated, protocol 5 and empty arrays load,
and an ``.npz`` member the loader does not need is never read."""
from __future__ import annotations

import io
import os
import pickle
import pickletools
import sys
import tracemalloc
import types
import zipfile

import numpy as np
import pytest
import scipy.sparse
import torch

from pliks_ref import BodyModel
from pliks_ref.smpl_io import MAX_ARRAY_ELEMENTS, ModelFileError, UnsafePickleError, load_smpl_arrays

_nm = np._core if hasattr(np, "_core") else np.core
_RECONSTRUCT, _FROMBUFFER = _nm.multiarray._reconstruct, _nm.numeric._frombuffer
HUGE = (10 ** 6, 10 ** 6)  # 10^12 elements: 8 TB as float64


# ----------------------------------------------------------------------------- helpers
def _fake_chumpy_module():
    mod = types.ModuleType("chumpy.ch")

    class Ch:  # mimics a terminal chumpy array: its pickled state holds the data under 'x'
        def __init__(self, x):
            self.x = x
            self._dirty_vars = set()
            self._parents = {}

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    mod.Ch = Ch
    pkg = types.ModuleType("chumpy")
    pkg.ch = mod
    return pkg, mod, Ch


@pytest.fixture
def Ch():
    pkg, mod, cls = _fake_chumpy_module()
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = pkg, mod
    yield cls
    del sys.modules["chumpy"], sys.modules["chumpy.ch"]


class _Reduce:
    """Pickles as ``fn(*args)`` (then ``BUILD state``): a numpy reconstruction with hand-picked arguments."""

    def __init__(self, fn, args, state=None):
        self.fn, self.args, self.state = fn, args, state

    def __reduce__(self):
        return (self.fn, self.args) if self.state is None else (self.fn, self.args, self.state)


def _dump(d, path, protocol=2, **kw):
    with open(path, "wb") as fh:
        pickle.dump(d, fh, protocol=protocol, **kw)
    return path


def _unframed(data: bytes, after_arg=None, insert=b"") -> bytes:
    """The pickle without its (optional) FRAME opcodes, ``insert`` spliced after the op whose arg is ``after_arg``."""
    ops = list(pickletools.genops(data))
    out = bytearray()
    for i, (op, arg, pos) in enumerate(ops):
        end = ops[i + 1][2] if i + 1 < len(ops) else len(data)
        if op.name != "FRAME":
            out += data[pos:end]
        if after_arg is not None and arg == after_arg:
            out += insert
    return bytes(out)


def _npy_bytes(shape, descr="<f8", data=b""):
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue() + data


def _npz_with(toy_arrays, path, members: dict[str, bytes], drop=()):
    np.savez(path, **{k: v for k, v in toy_arrays.items() if k not in members and k not in drop})
    with zipfile.ZipFile(path, "a") as zf:
        for name, raw in members.items():
            zf.writestr(f"{name}.npy", raw)
    return path


# ----------------------------------------------------------------------------- 1. protocol 5, empty arrays
@pytest.mark.parametrize("protocol", [5, pickle.HIGHEST_PROTOCOL])
def test_protocol5_official_style_and_plain_pickles_load(toy_arrays, toy64, tmp_path, Ch, protocol):
    """Protocol 5 (numpy's _frombuffer, also for Fortran-ordered and strided arrays) with chumpy and sparse."""
    d = dict(toy_arrays)
    d["shapedirs"] = Ch(np.asfortranarray(toy_arrays["shapedirs"]))
    d["posedirs"] = np.repeat(toy_arrays["posedirs"], 2, axis=2)[:, :, ::2]  # strided: the _reconstruct path
    d["J_regressor"] = scipy.sparse.csc_matrix(toy_arrays["J_regressor"])
    d["weights"] = Ch(toy_arrays["weights"])
    p = _dump(d, tmp_path / "p5.pkl", protocol)
    assert b"_frombuffer" in p.read_bytes()
    arrays = load_smpl_arrays(p)
    for k in toy_arrays:
        np.testing.assert_array_equal(arrays[k], toy_arrays[k], err_msg=k)
    b = torch.zeros(1, 10, dtype=torch.float64)
    m = BodyModel.load(p, dtype=torch.float64)
    torch.testing.assert_close(m(b).verts, toy64(b).verts, atol=1e-12, rtol=0)
    plain = _dump(dict(toy_arrays), tmp_path / "plain5.pkl", protocol)
    np.testing.assert_array_equal(load_smpl_arrays(plain)["f"], toy_arrays["f"])


@pytest.mark.parametrize("protocol", [0, 2, 4, 5])
def test_empty_arrays_load_and_empty_required_fields_are_validation_errors(toy_arrays, tmp_path, protocol):
    d = {**toy_arrays, "J": np.zeros((0, 3)), "J_regressor_prior": scipy.sparse.csc_matrix((24, 576)),
         "flags": np.zeros(0, np.int32)}
    p = _dump(d, tmp_path / "empty.pkl", protocol)
    arrays = load_smpl_arrays(p, keys=("J", "J_regressor_prior", "flags"))
    assert arrays["J"].shape == (0, 3) and arrays["J"].dtype == np.float64
    assert arrays["flags"].shape == (0,) and arrays["flags"].dtype == np.int32
    np.testing.assert_array_equal(arrays["J_regressor_prior"], np.zeros((24, 576)))
    assert "J" not in load_smpl_arrays(p)  # keys the loader does not need are not returned
    for key, value, match in [
            ("v_template", np.zeros((0, 3)), r"'v_template' must be \[N, 3\] with N >= 1, got \[0, 3\]"),
            ("f", np.zeros((0, 3), np.int64), r"'f' must be \[F, 3\] \(F >= 1\) integer vertex indices"),
            ("shapedirs", np.zeros((576, 3, 0)), r"'shapedirs' must be \[576, 3, L\] with L >= 1, got \[576, 3, 0\]")]:
        q = _dump({**toy_arrays, key: value}, tmp_path / f"empty_{key}.pkl", protocol)
        with pytest.raises(ModelFileError, match=match) as ei:
            BodyModel.load(q)
        assert not isinstance(ei.value, UnsafePickleError)


def test_out_of_band_and_readonly_buffers_open_no_hole(toy_arrays, tmp_path):
    """Protocol 5's NEXT_BUFFER has no buffers to read (refused as unreadable); READONLY_BUFFER on in-band
    data still loads (as a writable copy); pickle.PickleBuffer as a global is refused."""
    oob = tmp_path / "oob.pkl"
    _dump(dict(toy_arrays), oob, 5, buffer_callback=lambda buf: False)
    assert pickle.NEXT_BUFFER in oob.read_bytes()
    with pytest.raises(ModelFileError, match=r"oob.pkl: not a readable SMPL .pkl file .*out-of-band"):
        load_smpl_arrays(oob)

    extra = np.arange(7.0) + 0.123456
    raw = pickle.dumps({**toy_arrays, "extra": extra}, protocol=5)
    ro = tmp_path / "readonly.pkl"
    ro.write_bytes(_unframed(raw, after_arg=extra.tobytes(), insert=pickle.READONLY_BUFFER))
    assert pickle.READONLY_BUFFER in ro.read_bytes()
    got = load_smpl_arrays(ro, keys=("extra",))["extra"]
    np.testing.assert_array_equal(got, extra)
    assert got.flags.writeable

    bad = tmp_path / "readonly_int.pkl"
    bad.write_bytes(b"\x80\x05K\x07" + pickle.READONLY_BUFFER + b".")
    with pytest.raises(ModelFileError, match="not a readable"):
        load_smpl_arrays(bad)
    pb = tmp_path / "picklebuffer.pkl"
    pb.write_bytes(b"\x80\x05cpickle\nPickleBuffer\nC\x01x\x85R.")
    with pytest.raises(UnsafePickleError, match="pickle.PickleBuffer"):
        load_smpl_arrays(pb)


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch " + str(_Evil.marker),))


@pytest.mark.parametrize("payload,name", [
    (b"csubprocess\nPopen\n(S'true'\ntR.", "subprocess.Popen"),
    (b"cbuiltins\ngetattr\n(cbuiltins\nobject\nS'__subclasses__'\ntR.", "builtins.getattr"),
    (b"c__builtin__\n__import__\n(S'os'\ntR.", "__builtin__.__import__"),
    (b"\x80\x05\x8c\x08builtins\x8c\x04exec\x93\x8c\x011\x85R.", "builtins.exec"),
    (b"cnumpy\nload\n(S'x'\ntR.", "numpy.load"),
    (b"cnumpy.testing._private.utils\nrunstring\n(S'1'\n(dtR.", "runstring"),
])
def test_unpickler_stays_strict(tmp_path, payload, name):
    p = tmp_path / "evil.pkl"
    p.write_bytes(payload)
    with pytest.raises(UnsafePickleError, match=name) as ei:
        load_smpl_arrays(p)
    assert str(p) in str(ei.value) and isinstance(ei.value, ValueError)


def test_malicious_protocol5_pickle_is_refused_without_running(tmp_path):
    _Evil.marker = tmp_path / "pwned"
    p = _dump({"v_template": _Evil()}, tmp_path / "evil5.pkl", 5)
    with pytest.raises(UnsafePickleError, match="system"):
        BodyModel.load(p)
    assert not _Evil.marker.exists()


@pytest.mark.parametrize("payload,match", [
    (b"c__builtin__\nbytearray\n(I10000000000000\ntR.", "bytearray.*count"),  # would zero-fill 10 TB
    (b"\x80\x02c__builtin__\nbytes\nJ\x00\x00\x00\x7f\x85R.", "bytes.*count"),
    (b"cnumpy\nndarray\n(I100000000000\ntR.", "numpy.ndarray"),  # ndarray(shape) allocates: not callable
    (b"c_codecs\nencode\n(dS'x'\nI1\nsb.", "state on _codecs.encode"),  # BUILD on an allowed callable
])
def test_allowed_constructors_cannot_allocate_or_be_modified(tmp_path, payload, match):
    p = tmp_path / "alloc.pkl"
    p.write_bytes(payload)
    with pytest.raises(UnsafePickleError, match=match):
        load_smpl_arrays(p)


def test_declared_opcode_length_is_a_clear_error(tmp_path):
    """BINBYTES8 declaring 1 TiB (Python allocates it before reading): a ModelFileError, not a MemoryError."""
    p = tmp_path / "bytes8.pkl"
    p.write_bytes(b"\x80\x05\x8e" + (2 ** 40).to_bytes(8, "little") + b"xx")
    with pytest.raises(ModelFileError, match="not a readable"):
        load_smpl_arrays(p)


# ----------------------------------------------------------------------------- 2. cycles, missing state, sizes
def test_self_referencing_chumpy_and_object_array_name_the_key(toy_arrays, tmp_path, Ch):
    c = Ch(None)
    c.x = c
    p = _dump({**toy_arrays, "shapedirs": c}, tmp_path / "selfref.pkl")
    with pytest.raises(ModelFileError, match=r"selfref.pkl: key 'shapedirs' \(expected \[N, 3, L\]\): .*refers to "
                                             r"itself \(a self-referencing chumpy\)"):
        BodyModel.load(p)
    a = np.empty(1, dtype=object)
    a[0] = a
    for protocol in (2, 5):
        q = _dump({**toy_arrays, "weights": a}, tmp_path / f"selfarr{protocol}.pkl", protocol)
        with pytest.raises(ModelFileError, match=r"key 'weights' \(expected \[N, 24\]\): .*refers to itself"):
            load_smpl_arrays(q)
    deep = Ch(toy_arrays["shapedirs"])
    for _ in range(100):
        deep = Ch(deep)
    q = _dump({**toy_arrays, "shapedirs": deep}, tmp_path / "deep.pkl")
    with pytest.raises(ModelFileError, match=r"key 'shapedirs'.*nested more than 32 levels"):
        load_smpl_arrays(q)
    empty = Ch(None)
    del empty.x
    q = _dump({**toy_arrays, "posedirs": empty}, tmp_path / "nox.pkl")
    with pytest.raises(ModelFileError, match=r"key 'posedirs'.*chumpy object with no array payload"):
        load_smpl_arrays(q)


@pytest.mark.parametrize("fmt", ["csc", "csr", "coo"])
def test_sparse_matrix_missing_or_bad_state_names_the_key(toy_arrays, tmp_path, fmt):
    def sparse(**edit):
        m = getattr(scipy.sparse, f"{fmt}_matrix")(toy_arrays["J_regressor"])
        for k, v in edit.items():
            if v is None:
                del m.__dict__[k]
            else:
                m.__dict__[k] = v
        return m

    cases = [({"data": None}, r"has no 'data'"),
             ({"_shape": HUGE}, r"declares shape \[1000000, 1000000\] \(1000000000000 elements\), over the limit"),
             ({"_shape": (24,)}, r"expected \(rows, cols\)"),
             ({"data": np.array(["a"] * 3)}, r"'data' must be a 1-D numeric array")]
    if fmt == "coo":
        idx = "coords" if "coords" in sparse().__dict__ else "row"
        cases += [({idx: None}, r"has no 'row'"),
                  ({idx: (np.full(sparse().nnz, 10 ** 6), sparse().__dict__[idx][1]) if idx == "coords"
                    else np.full(sparse().nnz, 10 ** 6)}, r"'row' has entries outside \[0, 24\)")]
    else:
        minor = 24 if fmt == "csc" else 576
        cases += [({"indptr": None}, r"has no 'indptr'"),
                  ({"indices": np.full(sparse().nnz, 10 ** 6, np.int32)},
                   rf"'indices' has entries outside \[0, {minor}\)"),
                  ({"indptr": sparse().indptr[::-1].copy()}, r"'indptr' must start at 0 and not decrease")]
    for i, (edit, match) in enumerate(cases):
        p = _dump({**toy_arrays, "J_regressor": sparse(**edit)}, tmp_path / f"sp{i}.pkl")
        with pytest.raises(ModelFileError, match=rf"sp{i}.pkl: key 'J_regressor' \(expected \[24, N\]\): .*{match}"):
            load_smpl_arrays(p)


@pytest.mark.parametrize("protocol", [2, 5])
def test_huge_declared_pickle_shapes_are_refused_before_allocating(toy_arrays, tmp_path, protocol):
    f8 = np.dtype("f8")
    cases = {
        "reconstruct_shape": _Reduce(_RECONSTRUCT, (np.ndarray, (10 ** 12,), b"b")),
        "setstate_shape": _Reduce(_RECONSTRUCT, (np.ndarray, (0,), b"b"), (1, HUGE, f8, False, b"")),
        "zero_itemsize": _Reduce(_RECONSTRUCT, (np.ndarray, (0,), b"b"), (1, (10,), np.dtype("V0"), False, b"")),
        "object_array": _Reduce(_RECONSTRUCT, (np.ndarray, (0,), b"b"), (1, HUGE, np.dtype("O"), False, [])),
        "frombuffer": _Reduce(_FROMBUFFER, (bytearray(8), f8, HUGE, "C")),
        "sparse": scipy.sparse.csc_matrix(HUGE),
    }
    for name, value in cases.items():
        p = _dump({**toy_arrays, "shapedirs": value}, tmp_path / f"{name}.pkl", protocol)
        match = (r"dtype \|?V0: only plain" if name == "zero_itemsize" else
                 rf"declares shape \[.*\] \(\d+ elements\), over the limit of {MAX_ARRAY_ELEMENTS}")
        with pytest.raises(ModelFileError, match=rf"{name}.pkl: key 'shapedirs' \(expected \[N, 3, L\]\): .*{match}"):
            load_smpl_arrays(p)
    # a declared shape that the data does not fill
    p = _dump({**toy_arrays, "posedirs": _Reduce(_RECONSTRUCT, (np.ndarray, (0,), b"b"), (1, (576, 3, 207), f8, False,
                                                                                            b"\0" * 80))},
              tmp_path / "short.pkl", protocol)
    with pytest.raises(ModelFileError, match=r"key 'posedirs'.*declares shape \[576, 3, 207\] of float64 \(2861568 "
                                             r"bytes\) but holds 80 bytes"):
        load_smpl_arrays(p)


def test_python2_style_array_states_load(toy_arrays, tmp_path):
    """Python 2 pickles hold array data as a str (read back as latin-1) and may use the 4-item state."""
    x = np.arange(6.0).reshape(2, 3) + 0.5
    f8 = np.dtype("f8")
    d = {**toy_arrays,
         "a": _Reduce(_RECONSTRUCT, (np.ndarray, (0,), "b"), (1, (2, 3), f8, False, x.tobytes().decode("latin1"))),
         "b": _Reduce(_RECONSTRUCT, (np.ndarray, (0,), b"b"), ((3, 2), f8, True, x.T.tobytes(order="F")))}
    arrays = load_smpl_arrays(_dump(d, tmp_path / "py2.pkl", 2), keys=("a", "b"))
    np.testing.assert_array_equal(arrays["a"], x)
    np.testing.assert_array_equal(arrays["b"], x.T)


def test_unused_pickle_keys_are_not_converted(toy_arrays, tmp_path):
    """A huge or broken value under a key the loader does not use costs nothing and is no error."""
    d = {**toy_arrays, "junk": _Reduce(_RECONSTRUCT, (np.ndarray, (0,), b"b"), (1, HUGE, np.dtype("f8"), False, b"")),
         "J_regressor_prior": scipy.sparse.csc_matrix(HUGE), "bs_style": "lbs"}
    arrays = load_smpl_arrays(_dump(d, tmp_path / "unused.pkl", 2))
    assert set(arrays) == set(toy_arrays)


def test_non_numeric_required_key_names_the_key(toy_arrays, tmp_path):
    p = _dump({**toy_arrays, "v_template": "not an array"}, tmp_path / "str.pkl")
    with pytest.raises(ModelFileError, match=r"key 'v_template' \(expected \[N, 3\]\): it must be a numeric array"):
        load_smpl_arrays(p)
    q = _dump({**toy_arrays, "weights": {"a": 1}}, tmp_path / "dict.pkl")
    with pytest.raises(ModelFileError, match=r"key 'weights'.*its value is a dict, not an array"):
        load_smpl_arrays(q)


# ----------------------------------------------------------------------------- 2/3. the .npz path
def test_npz_huge_or_truncated_header_is_refused_before_reading(toy_arrays, tmp_path):
    p = _npz_with(toy_arrays, tmp_path / "huge.npz", {"shapedirs": _npy_bytes((10 ** 6, 10 ** 6, 300))})
    with pytest.raises(ModelFileError, match=r"huge.npz: key 'shapedirs' \(expected \[N, 3, L\]\): it declares shape "
                                             r"\[1000000, 1000000, 300\] \(300000000000000 elements\), over the limit"):
        load_smpl_arrays(p)
    q = _npz_with(toy_arrays, tmp_path / "short.npz", {"posedirs": _npy_bytes((576, 3, 207), data=b"\0" * 100)})
    with pytest.raises(ModelFileError, match=r"short.npz: key 'posedirs'.*2861568 bytes\) but the member holds "
                                             r"100 bytes of data \(truncated\)"):
        load_smpl_arrays(q)


def test_npz_object_non_numeric_and_corrupt_members_name_the_key(toy_arrays, tmp_path):
    p = tmp_path / "obj.npz"
    np.savez(p, **{**toy_arrays, "weights": np.array([{"a": 1}], dtype=object)})
    with pytest.raises(ModelFileError, match=r"key 'weights'.*object array \(needs pickle\)"):
        load_smpl_arrays(p)
    q = tmp_path / "str.npz"
    np.savez(q, **{**toy_arrays, "f": np.array(["a", "b", "c"])})
    with pytest.raises(ModelFileError, match=r"key 'f' \(expected \[F, 3\]\): it must be a numeric array, got "
                                             r"dtype <U1"):
        load_smpl_arrays(q)
    r = tmp_path / "crc.npz"
    np.savez(r, **toy_arrays)  # stored, not compressed: flip one data byte of shapedirs
    raw = bytearray(r.read_bytes())
    at = raw.find(toy_arrays["shapedirs"].tobytes()[:64]) + 32
    assert at >= 32
    raw[at] ^= 0xFF
    r.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError, match=r"crc.npz: key 'shapedirs'.*BadZipFile"):
        load_smpl_arrays(r)
    # an unused object member (as SMPL-X .npz files have) is no obstacle
    s = tmp_path / "smplx_like.npz"
    np.savez(s, **toy_arrays, joint2num=np.array({"pelvis": 0}, dtype=object))
    assert set(load_smpl_arrays(s)) == set(toy_arrays)


def test_npz_unused_large_member_is_not_read(toy_arrays, tmp_path):
    """A 128 MiB (compressible, ~0.6 MB on disk) member the loader does not need is never decompressed."""
    p = tmp_path / "big_unused.npz"
    np.savez(p, **toy_arrays)
    n = 16 * 2 ** 20  # float64 zeros: 128 MiB
    with zipfile.ZipFile(p, "a", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        with zf.open("unused_blob.npy", "w", force_zip64=True) as fh:
            fh.write(_npy_bytes((n,)))
            chunk = bytes(2 ** 20)
            for _ in range(n * 8 // len(chunk)):
                fh.write(chunk)
        zf.writestr("unused_huge_header.npy", _npy_bytes((10 ** 12,)))  # would fail if it were read
    assert p.stat().st_size < 4 * 2 ** 20
    tracemalloc.start()
    try:
        arrays = load_smpl_arrays(p)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert set(arrays) == set(toy_arrays)
    np.testing.assert_array_equal(arrays["shapedirs"], toy_arrays["shapedirs"])
    used = sum(v.nbytes for v in toy_arrays.values())
    assert peak < used + 8 * 2 ** 20, f"peak {peak / 2 ** 20:.1f} MiB while loading {used / 2 ** 20:.1f} MiB of arrays"



_SHARED_PICKLES = r"""
import resource, struct, sys
from pliks_ref.smpl_io import ModelFileError, load_smpl_arrays

I = lambda i: struct.pack("<I", i)  # noqa: E731  a 4-byte memo index / length
HEAD = b"\x80\x02}q\x00X\x09\x00\x00\x00shapedirsq\x01"  # PROTO 2, {} and the key

def nested(levels):
    # L0 = [1, 1]; L[i] = [L[i-1], L[i-1]] by memo reference: 2 ** levels leaves
    op = [HEAD, b"]r" + I(10) + b"(K\x01K\x01e0"]
    op += [b"]r" + I(10 + i) + b"(j" + I(9 + i) + b"j" + I(9 + i) + b"e0" for i in range(1, levels)]
    return b"".join(op + [b"j" + I(9 + levels) + b"s."])

def late(levels):
    # every list made empty first; L[i] gets its items (references to the still empty L[i-1]) before L[i-1] does
    op = [HEAD] + [b"]r" + I(10 + i) + b"0" for i in range(levels)]
    op += [b"j" + I(10 + i) + b"(j" + I(9 + i) + b"j" + I(9 + i) + b"e0" for i in range(levels - 1, 0, -1)]
    return b"".join(op + [b"j" + I(10) + b"(K\x01K\x01e0", b"j" + I(9 + levels) + b"s."])

def string():
    # one 1 MiB string, held 400 times by one list
    return HEAD + b"](X" + I(2 ** 20) + b"a" * 2 ** 20 + b"r" + I(10) + (b"j" + I(10)) * 399 + b"es."

which, path = sys.argv[1], sys.argv[2]
with open(path, "wb") as f:
    f.write({"nested": nested, "late": late, "string": lambda _: string()}[which](31))
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    load_smpl_arrays(path)
except ModelFileError as e:
    print(type(e).__name__, "|", str(e).replace("\n", " "))
else:
    print("loaded")
print("growth_mb", (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024)
"""


@pytest.mark.parametrize("which", ["nested", "late", "string"])
def test_shared_reference_pickle_is_refused_with_bounded_memory(tmp_path, which):
    """Pickles that memo references expand (2^31 nested list leaves in 611 bytes; the same, each list filled after
    it is referenced; a 1 MiB string held 400 times) are refused by the scan; peak RSS grows < 200 MB.

    Each runs in a fresh interpreter, so ``ru_maxrss`` (the process's peak resident size, KiB) measures the load.
    """
    import subprocess

    path = tmp_path / f"{which}.pkl"
    p = subprocess.run([sys.executable, "-c", _SHARED_PICKLES, which, str(path)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    if which != "string":
        assert path.stat().st_size < 1000
    out = p.stdout
    assert out.startswith("UnsafePickleError") and "shared (memo) references" in out and "shapedirs" not in \
        out.split("|")[0], out
    growth = float(out.rsplit("growth_mb", 1)[1])
    assert growth < 200, f"peak RSS grew {growth:.0f} MB while refusing the pickle"


def test_legitimate_sharing_and_self_references_pass_the_scan():
    """Shared small values (dtypes, strings) and a self-referencing list are not refused by the scan."""
    from pliks_ref.safe_pickle import check_expansion

    a = np.arange(6.0)
    lst = [1, 2]
    lst.append(lst)
    for obj in ({"a": a, "b": a, "dtypes": [a.dtype] * 100, "names": ["x" * 50] * 1000}, lst, list(range(10 ** 5))):
        for protocol in (2, 5):
            check_expansion(io.BytesIO(pickle.dumps(obj, protocol=protocol)))
