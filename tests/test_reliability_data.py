"""Reliability of the data-set cache: foreign targets, unguarded scripts, read-only caches, killed generators,
argument checks (:func:`pliks_ref.learn.data.generate` and ``python -m pliks_ref data | eval | ablation``)."""
import builtins
import io
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pliks_ref import DEFAULT_MODEL_PATH
from pliks_ref.learn.data import ImageDataset, OutDirError, cache, dataset, generate

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL_PATH.exists(), reason="embedded open model not built")

ARGS = dict(n=4, seed=5, size=32, chunk=2, progress=False)  # a tiny set (two chunks)
CKPT = Path(__file__).resolve().parents[1] / "data_samples" / "pliks_small.pt"


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory):
    """The set of ``ARGS``, rendered in this process."""
    return generate(tmp_path_factory.mktemp("tiny") / "set", **ARGS)


@pytest.fixture
def no_render(monkeypatch):
    """Make any rendering fail loudly (a refusal must come before it)."""
    def fail(*a, **k):
        raise AssertionError("generate started rendering")
    monkeypatch.setattr(dataset, "_render_into", fail)
    monkeypatch.setattr(dataset, "_render_chunk", fail)


def _snapshot(root: Path) -> dict:
    """Every file under ``root`` (and ``root`` itself, when a file) with its bytes."""
    if root.is_file():
        return {root.name: root.read_bytes()}
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_foreign_out_dir_is_refused_before_rendering(tmp_path, tiny_set, no_render, capsys):
    """A folder with other files, a regular file, ``<set>/done`` and a link: OutDirError before rendering, intact."""
    from pliks_ref.__main__ import main

    folder = tmp_path / "thesis"
    (folder / "sub").mkdir(parents=True)
    (folder / "important.txt").write_text("keep me\n")
    (folder / "sub" / "thesis.tex").write_bytes(b"\\documentclass{article}\n" * 100)
    (folder / "done").write_text("not ours, but named like our marker\n")
    plain = tmp_path / "notes.txt"
    plain.write_bytes(b"\x00\x01 plain file")
    link = tmp_path / "link"
    link.symlink_to(folder)
    targets = (folder, folder / "sub", plain, tiny_set / "done", link)
    before = {t: _snapshot(t) for t in targets} | {tiny_set: _snapshot(tiny_set)}
    for target in targets:
        with pytest.raises(OutDirError, match=rf"out_dir {target} .*(holds|without|file|link).*nothing was rendered"):
            generate(target, **ARGS)
        assert issubclass(OutDirError, ValueError)
    with pytest.raises(SystemExit) as e:  # the CLI: a usage error (exit 2) naming --out
        main(["data", "--out", str(folder), "--n", "4", "--size", "32", "--workers", "1", "--quiet"])
    assert e.value.code == 2 and "--out" in capsys.readouterr().err
    for t, snap in before.items():
        assert _snapshot(t) == snap, t
    assert not [p for p in tmp_path.iterdir() if ".old-" in p.name or ".tmp-" in p.name]


def test_damaged_set_of_ours_and_empty_folder_are_still_written(tmp_path, tiny_set):
    """Our marker with bad files (unreadable ``done``, a missing file) and an empty folder: rendered, same bytes."""
    damaged = tmp_path / "damaged"
    shutil.copytree(tiny_set, damaged)
    (damaged / "done").write_text("{truncated")
    (damaged / "labels.npz").unlink()
    empty = tmp_path / "empty"
    empty.mkdir()
    for out in (damaged, empty):
        assert generate(out, **ARGS) == out
        ImageDataset(out, verify=True)
        assert (out / "images.npy").read_bytes() == (tiny_set / "images.npy").read_bytes()


_UNGUARDED = """import sys
from pliks_ref.learn.data import generate
print(generate(sys.argv[1], n=4, seed=5, size=32, chunk=2, progress=False, workers=2))
"""


def test_unguarded_script_with_two_workers_finishes(tmp_path, tiny_set):
    """A script calling ``generate(workers=2)`` at top level (no ``__main__`` guard) ends, with the 1-process set."""
    script = tmp_path / "unguarded.py"
    script.write_text(_UNGUARDED)
    out = tmp_path / "set"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.run([sys.executable, str(script), str(out)], capture_output=True, text=True, timeout=90, env=env,
                       cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip() == str(out)
    for f in ("images.npy", "labels.npz"):
        assert (out / f).read_bytes() == (tiny_set / f).read_bytes()


def test_spawn_safety_of_the_calling_statement(tmp_path, monkeypatch):
    """Spawn is used from a guarded script's ``__main__`` block and from ``python -m``; not from unguarded code."""
    import types

    src = "x = 1\nif __name__ == '__main__':\n    y = 2\nelse:\n    z = 3\n"
    (tmp_path / "s.py").write_text(src)
    main = types.ModuleType("__main__")
    main.__file__ = str(tmp_path / "s.py")
    main.__spec__ = None
    monkeypatch.setitem(sys.modules, "__main__", main)
    verdicts = {}
    for line in (1, 3, 5):  # run a statement at that line of the fake script, as its top-level code
        code = compile("\n" * (line - 1) + "v = check()", str(tmp_path / "s.py"), "exec")
        g = vars(main)
        g["check"] = cache.spawn_is_safe
        exec(code, g)
        verdicts[line] = g["v"]
    assert verdicts == {1: False, 3: True, 5: False}
    main.__spec__ = types.SimpleNamespace(name="pkg.__main__")
    assert cache.spawn_is_safe()


def _read_only(monkeypatch, root: Path):
    """Refuse every write, create, rename and delete under ``root`` with PermissionError (as a read-only mount).

    Tests run as root, whom ``chmod -w`` does not stop, and a read-only bind mount is not available; so the
    file-system calls that write are patched instead (``open``/``io.open`` in a writing mode, ``os.open`` with
    write or create flags, ``os.mkdir``, ``os.replace``/``rename``, ``os.unlink``/``remove``/``rmdir``,
    ``shutil.rmtree``). Reads go through untouched.
    """
    root = os.path.realpath(root)

    def under(path):
        try:
            return os.path.realpath(os.fspath(path)).startswith(root)
        except TypeError:
            return False

    def deny(path):
        raise PermissionError(13, "Read-only file system (test)", os.fspath(path))

    real_open, real_os_open, real_mkdir = builtins.open, os.open, os.mkdir

    def fake_open(file, mode="r", *a, **k):
        if any(c in mode for c in "wax+") and under(file):
            deny(file)
        return real_open(file, mode, *a, **k)

    def fake_os_open(path, flags, *a, **k):
        if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND) and under(path):
            deny(path)
        return real_os_open(path, flags, *a, **k)

    def guard(fn, nargs=1):
        def wrapped(*a, **k):
            for p in a[:nargs]:
                if under(p):
                    if fn is real_mkdir and os.path.lexists(p):
                        raise FileExistsError(17, "File exists", os.fspath(p))
                    deny(p)
            return fn(*a, **k)
        return wrapped

    monkeypatch.setattr(builtins, "open", fake_open)
    monkeypatch.setattr(io, "open", fake_open)
    monkeypatch.setattr(os, "open", fake_os_open)
    for name, nargs in (("mkdir", 1), ("replace", 2), ("rename", 2), ("unlink", 1), ("remove", 1), ("rmdir", 1)):
        monkeypatch.setattr(os, name, guard(getattr(os, name), nargs))
    monkeypatch.setattr(shutil, "rmtree", guard(shutil.rmtree))


def test_finished_set_in_a_read_only_folder_is_returned(tmp_path, tiny_set, monkeypatch):
    """Another user's finished cache (no write access): ``generate`` returns it, with or without ``out_dir``."""
    shutil.copytree(tiny_set, tmp_path / "set")
    monkeypatch.setenv("PLIKS_CACHE", str(tmp_path / "cache"))
    named = dataset.default_root() / dataset.dataset_name(**{k: v for k, v in ARGS.items() if k != "progress"})
    shutil.copytree(tiny_set, named)
    _read_only(monkeypatch, tmp_path)
    with pytest.raises(PermissionError):  # the patch does stop writes here
        (tmp_path / "probe").write_text("x")
    assert generate(tmp_path / "set", **ARGS) == tmp_path / "set"
    assert generate(**ARGS) == named
    ImageDataset(named, verify=True)
    assert not (tmp_path / ".set.lock").exists()


_KILLED = ("import sys; from pliks_ref.learn.data import generate; "
           "generate(sys.argv[1], n=8, seed=6, size=32, chunk=2, progress=False)")


def _dead_pid() -> int:
    """The id of a process that has exited (and was reaped)."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_killed_generator_leaves_no_temporary_folder(tmp_path):
    """kill -9 mid-render: the next generate of that folder removes the dead one's ``.set.tmp-<pid>``, and only such."""
    out = tmp_path / "set"
    p = subprocess.Popen([sys.executable, "-c", _KILLED, str(out)], env=dict(os.environ, OMP_NUM_THREADS="1"),
                         stderr=subprocess.PIPE)
    t0 = time.time()
    while not any(q.name.startswith(".set.tmp-") for q in tmp_path.iterdir()):
        assert time.time() - t0 < 60 and p.poll() is None, "the generator never started rendering"
        time.sleep(0.02)
    time.sleep(0.1)  # rendering has started (the folder is made just before it; the model load alone takes longer)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert (tmp_path / f".set.tmp-{p.pid}").is_dir()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    dead = _dead_pid()
    keep = [f".set.tmp-{live.pid}", ".set.tmp-abc", f".set.tmp-{dead}x", f".other.tmp-{dead}", f".sett.tmp-{dead}"]
    gone = [f".set.old-{dead}"]
    try:
        for name in keep + gone:
            (tmp_path / name).mkdir()
            (tmp_path / name / "f").write_text("x")
        assert generate(out, n=8, seed=6, size=32, chunk=2, progress=False) == out
        ImageDataset(out, verify=True)
        left = sorted(q.name for q in tmp_path.iterdir() if ".tmp-" in q.name or ".old-" in q.name)
        assert left == sorted(keep)
        (tmp_path / f".set.tmp-{dead}").mkdir()  # a finished set found in the cache also sweeps (lock free)
        generate(out, n=8, seed=6, size=32, chunk=2, progress=False)
        assert not (tmp_path / f".set.tmp-{dead}").exists() and (tmp_path / f".set.tmp-{live.pid}").exists()
    finally:
        live.kill()
        live.wait()


BAD = [(dict(seed=-1), "seed"), (dict(seed=1.5), "seed"), (dict(seed=True), "seed"), (dict(n=True), "n"),
       (dict(n=2.0), "n"), (dict(size=5000), "size"), (dict(size=32.0), "size"),
       (dict(kid_fraction="0.2"), "kid_fraction"), (dict(kid_fraction=math.nan), "kid_fraction"),
       (dict(presets=None), "presets"), (dict(presets=[1]), "presets"), (dict(presets=()), "presets"),
       (dict(workers=1.5), "workers"), (dict(chunk=-2), "chunk"), (dict(spread=math.nan), "spread"),
       (dict(spread=-0.1), "spread"), (dict(max_heading=-1.0), "max_heading"), (dict(max_heading="pi"), "max_heading"),
       (dict(jitter="yes"), "jitter"), (dict(augment=2), "augment"), (dict(save_masks=None), "save_masks"),
       (dict(progress="no"), "progress"), (dict(out_dir=3), "out_dir")]


@pytest.mark.parametrize("kw, name", BAD, ids=[f"{k}={v!r}" for k, v in (next(iter(b[0].items())) for b in BAD)])
def test_bad_generate_arguments_are_named_before_rendering(tmp_path, no_render, kw, name):
    """Each bad argument: ValueError naming it, raised before anything is rendered or written."""
    call = {**ARGS, "out_dir": tmp_path / "x", **kw}
    with pytest.raises(ValueError, match=rf"^{name} must be"):
        generate(**call)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv", [
    ["data", "--seed", "-1"], ["data", "--size", "8"], ["data", "--workers", "0"], ["data", "--chunk", "0"],
    ["data", "--kid-fraction", "2"], ["data", "--spread", "-1"],
    ["eval", "--ckpt", str(CKPT), "--seed", "-1"], ["ablation", "--ckpt", str(CKPT), "--seed", "-1"]])
def test_cli_bad_seed_and_data_options_are_usage_errors(argv, cache, no_render, capsys):
    """``--seed -1`` (data / eval / ablation) and bad data options: exit 2 naming the option, nothing started."""
    from pliks_ref.__main__ import main

    if argv[0] != "data" and not CKPT.exists():
        pytest.skip("shipped checkpoint not present")
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and f"{argv[-2]} must be" in capsys.readouterr().err
