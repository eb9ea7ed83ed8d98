r"""The data set folders' safety: what :func:`~pliks_ref.learn.data.generate` may write, lock, publish and clean up.

A set folder holds ``images.npy``, ``labels.npz``, optionally ``masks.npy``, ``meta.json`` and the ``done`` record (the
generator's arguments, and the size and sha256 of every file). The rules that keep a user's files safe:

* :func:`refuse_foreign`: only an absent path, an empty folder, or a folder with a ``done`` marker and nothing but
  the set's file names may be (re)written; anything else raises :class:`OutDirError` before any rendering;
* :func:`lock` serialises generators of one folder; :func:`publish` renames a finished temporary folder into place,
  so a reader sees a complete set or none; :func:`verify_set` checks a finished set without writing anything (a
  read-only cache works);
* :func:`sweep` removes the temporary folders of generators that died (a dead PID, the exact naming pattern only);
* :func:`spawn_is_safe` / :func:`check_not_bootstrapping`: rendering with spawned workers only when the calling
  statement would not be re-run by them (a script without an ``if __name__ == "__main__":`` guard).
"""
from __future__ import annotations

import ast
import contextlib
import hashlib
import json
import os
import re
import shutil
import sys
from pathlib import Path

import numpy as np

__all__ = ["LABEL_KEYS", "OutDirError", "refuse_foreign", "sweep", "sweep_if_idle", "check_not_bootstrapping",
           "spawn_is_safe", "file_records", "verify_set", "lock", "publish"]

LABEL_KEYS = ("pose", "betas", "transl", "K", "joints", "K_full", "bbox_center", "bbox_size", "rotation", "preset")
_SET_FILES = frozenset({"images.npy", "labels.npz", "masks.npy", "meta.json", "done"})  # all a set folder holds


class OutDirError(ValueError):
    """Raised when ``out_dir`` holds something :func:`generate` did not write (it is never replaced)."""


def refuse_foreign(out: Path) -> None:
    """Refuse a target :func:`generate` may not replace: only an absent path, an empty folder or a folder with a
    ``done`` marker and nothing but the set's files (a set written here, finished or damaged) may be.

    Raises:
        OutDirError: naming ``out_dir`` and what it holds.
    """
    why = None
    if out.is_symlink():
        why = "is a symbolic link"
    elif not out.exists():
        return
    elif not out.is_dir():
        why = "is an existing file, not a data set folder"
    else:
        try:
            entries = list(out.iterdir())
        except OSError as e:
            raise OutDirError(f"out_dir {out} cannot be listed ({e.strerror or e}); not replaced") from None
        if not entries:
            return
        names = sorted(p.name for p in entries)
        foreign = [p.name for p in entries if p.name not in _SET_FILES or p.is_symlink() or not p.is_file()]
        if "done" not in names:
            more = " ..." if len(names) > 5 else ""
            why = f"is a folder without a data set's 'done' marker (it holds {names[:5]}{more})"
        elif foreign:
            why = f"holds entries a data set does not have: {sorted(foreign)[:5]}"
    if why is not None:
        raise OutDirError(f"out_dir {out} {why}; generate replaces only an absent path, an empty folder or a data set "
                          f"it wrote; choose another out_dir (nothing was rendered or removed)")


_STALE = r"\.{}\.(?:tmp|old)-([0-9]+)"  # the temporary and moved-aside folders of the generator of process <pid>


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (unknown: treated as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[-1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


def sweep(out: Path) -> None:
    """Remove the ``.<name>.tmp-<pid>`` / ``.<name>.old-<pid>`` folders of dead generators of ``out`` (call under
    its lock; never a live process's, never another name's)."""
    pat = re.compile(_STALE.format(re.escape(out.name)))
    try:
        entries = list(out.parent.iterdir())
    except OSError:
        return
    for p in entries:
        m = pat.fullmatch(p.name)
        if m and int(m[1]) != os.getpid() and not _pid_alive(int(m[1])) and p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)


def sweep_if_idle(out: Path) -> None:
    """:func:`sweep` when the folder's lock is free now and can be taken; otherwise (busy, read-only) nothing."""
    import fcntl

    try:
        with open(out.parent / f".{out.name}.lock", "a") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return
            try:
                sweep(out)
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)
    except OSError:
        pass


def check_not_bootstrapping() -> None:
    """Refuse to run inside a spawned worker that is still importing the parent's main module.

    Raises:
        RuntimeError: in that case (the script calls ``generate`` outside an ``if __name__ == "__main__":`` guard).
    """
    import multiprocessing as mp

    if getattr(mp.current_process(), "_inheriting", False):
        raise RuntimeError("generate() was called while a worker process re-imported the main script; call it "
                           "under `if __name__ == \"__main__\":` (the render falls back to one process)")


def spawn_is_safe() -> bool:
    """Whether spawned workers can start without re-running the main-module statement that called us.

    A spawned worker re-imports the main module (as ``__mp_main__``): a module run as ``python -m pkg`` (a
    ``__main__`` submodule), ``python -c`` or a REPL is not re-run; a script or module is, and the statement now
    executing at its top level runs again unless it is the body of an ``if __name__ == "__main__":`` guard.
    Unknown (no source): not safe.
    """
    main = sys.modules.get("__main__")
    if main is None:
        return True
    name = getattr(getattr(main, "__spec__", None), "name", None)
    if name is not None and (name == "__main__" or name.endswith(".__main__")):
        return True
    path = getattr(main, "__file__", None)
    if path is None:
        return name is None
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_code.co_name == "<module>" and frame.f_globals is vars(main)):
        frame = frame.f_back
    if frame is None:
        return True  # the main module's top-level code is not running (called later, e.g. from a thread)
    line = frame.f_lineno
    try:
        tree = ast.parse(Path(path).read_bytes())
    except (OSError, SyntaxError, ValueError):
        return False
    for node in tree.body:
        if node.lineno <= line <= node.end_lineno:
            return (isinstance(node, ast.If) and _is_main_test(node.test)
                    and node.body[0].lineno <= line <= node.body[-1].end_lineno)
    return False


def _is_main_test(test: ast.expr) -> bool:
    """Whether ``test`` is ``__name__ == "__main__"`` (either order)."""
    if not (isinstance(test, ast.Compare) and len(test.ops) == 1 and isinstance(test.ops[0], ast.Eq)):
        return False
    sides = (test.left, test.comparators[0])
    return (any(isinstance(x, ast.Name) and x.id == "__name__" for x in sides)
            and any(isinstance(x, ast.Constant) and x.value == "__main__" for x in sides))


def file_records(folder: Path, names) -> dict:
    """``{name: {"size": bytes, "sha256": hex}}`` of the files ``names`` in ``folder``."""
    out = {}
    for name in names:
        h = hashlib.sha256()
        with open(folder / name, "rb") as f:
            for block in iter(lambda: f.read(1 << 22), b""):
                h.update(block)
        out[name] = {"size": (folder / name).stat().st_size, "sha256": h.hexdigest()}
    return out


def verify_set(folder: Path, a: dict | None = None, checksum: bool = False) -> str | None:
    """Why ``folder`` is not a complete set (of the arguments ``a``, when given), or None when it is.

    Checks the ``done`` marker (arguments, file list), every recorded file's size, and with
    ``checksum`` its sha256. A marker written before the records existed (data version 2 caches of
    earlier releases) is accepted when the arrays have the shapes the arguments imply.
    """
    done = folder / "done"
    if not done.exists():
        return f"{folder} has no 'done' marker (never finished, or not a data set)"
    try:
        rec = json.loads(done.read_text())
    except (json.JSONDecodeError, OSError) as e:
        return f"{done} is unreadable ({e})"
    args = {k: v for k, v in rec.items() if k != "files"}
    if a is not None and args != a:
        return f"{folder} holds another set (arguments {args}, wanted {a})"
    files = rec.get("files")
    if files is None:  # a legacy marker: check shapes instead
        try:
            img = np.load(folder / "images.npy", mmap_mode="r")
            with np.load(folder / "labels.npz") as z:
                ok = img.shape == (args["n"], args["size"], args["size"], 3) and all(
                    k in z.files and z[k].shape[0] == args["n"] for k in LABEL_KEYS)
        except (OSError, ValueError, KeyError) as e:
            return f"{folder} is damaged ({type(e).__name__}: {e})"
        return None if ok else f"{folder} is damaged (array shapes do not match its 'done' marker)"
    for name, r in files.items():
        f = folder / name
        if not f.exists():
            return f"{folder} is damaged: {name} is missing"
        if f.stat().st_size != r["size"]:
            return f"{folder} is damaged: {name} has {f.stat().st_size} bytes, {r['size']} were written"
    if checksum:
        for name, r in file_records(folder, files).items():
            if r["sha256"] != files[name]["sha256"]:
                return f"{folder} is damaged: {name} does not match its sha256"
    return None


@contextlib.contextmanager
def lock(out: Path):
    """An exclusive ``fcntl`` lock on ``<out>.lock`` beside the set (released on exit, also when killed)."""
    import fcntl

    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f".{out.name}.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def publish(tmp: Path, out: Path) -> None:
    """Move the finished ``tmp`` folder to ``out`` atomically (an older ``out`` is renamed away first, then deleted).

    Raises:
        OutDirError: ``out`` came to hold something that is not a set of ours while rendering (left alone).
    """
    old = None
    if out.exists() or out.is_symlink():
        refuse_foreign(out)
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
