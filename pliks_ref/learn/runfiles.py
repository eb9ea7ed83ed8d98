"""A run folder's files: atomic writes, the folder's lock, and checked checkpoint loading.

* :func:`atomic_write_bytes` / :func:`atomic_write_text` / :func:`atomic_save` / :func:`write_csv`: every file a run
  writes goes to a temporary file in the same folder, is flushed to disk, then ``os.replace``\\ d over the old one, so
  a failure (full disk, kill) leaves the old file or the new one, never half of either;
* :class:`RunLock`: an exclusive, non-blocking ``fcntl.flock`` on ``<folder>/.run.lock`` (one trainer per folder);
* :func:`load_checked`: ``torch.load(weights_only=True)`` of a checkpoint with one clear :class:`CheckpointError`
  (the file, what is wrong) for an unreadable, incomplete or non-finite file, and its sha256 checked against a
  sidecar ``<file>.sha256`` (:func:`write_sha256`, ``sha256sum`` format) when there is one.
"""
from __future__ import annotations

import csv
import hashlib
import io
import os
import tempfile
from pathlib import Path

import torch

__all__ = ["CheckpointError", "RunLockedError", "RunFolderError", "check_run_folder", "RunLock", "atomic_write_bytes", "atomic_write_text", "atomic_save",
           "write_csv", "read_csv", "sha256_path", "sha256_of", "write_sha256", "verify_sha256", "load_checked",
           "check_finite"]


_UMASK = os.umask(0)
os.umask(_UMASK)


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used (unreadable, incomplete, corrupted or with non-finite weights)."""


class RunLockedError(RuntimeError):
    """The run folder is held by another process."""


class RunFolderError(ValueError):
    """The output folder holds files a training run did not write (it is never written into)."""


#: What marks a folder as a training run's: the run lock, or a resumable / finished run's checkpoint and log.
RUN_MARKERS = (".run.lock", "last.pt", "log.csv")


def check_run_folder(folder) -> None:
    """Refuse an output folder that is not a run's: it must be absent, empty, or carry a run's marker.

    A run writes ``model.pt``, ``last.pt``, ``log.csv`` and ``.run.lock`` into its folder; pointing ``--out`` at a
    folder of other files (a thesis, another tool's ``model.pt``) must not overwrite them.

    Raises:
        RunFolderError: ``folder`` is a file, or a non-empty folder with none of :data:`RUN_MARKERS`.
    """
    folder = Path(folder)
    if not folder.exists() and not folder.is_symlink():
        return
    if not folder.is_dir():
        raise RunFolderError(f"out_dir {folder} is not a folder; give a new or empty folder, or a run's folder")
    entries = sorted(p.name for p in folder.iterdir())
    if entries and not any(m in entries for m in RUN_MARKERS):
        raise RunFolderError(f"out_dir {folder} holds files a training run did not write ({entries[:3]}"
                             f"{' ...' if len(entries) > 3 else ''}); give a new or empty folder, or a run's folder")


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``.

    Raises:
        OSError: the write failed; ``path`` is then as it was and no temporary file is left.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # the mode a plain open() would give (mkstemp's is 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def atomic_write_text(path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_save(obj, path) -> None:
    """``torch.save(obj)`` to ``path`` atomically (:func:`atomic_write_bytes`)."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def write_csv(path, rows: list[dict]) -> None:
    """Write ``rows`` (dicts; the columns: every key in first-seen order) as a CSV atomically."""
    cols = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def read_csv(path) -> list[dict]:
    """The rows of a CSV (``[]`` when it does not exist)."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


class RunLock:
    """Context manager: an exclusive, non-blocking ``flock`` on ``<folder>/.run.lock``, holding this process's PID.

    Raises:
        RunLockedError: on entry, when another process holds the folder (the message names it and that PID).
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.path = self.folder / ".run.lock"
        self._fd = None

    def __enter__(self) -> "RunLock":
        import fcntl

        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunLockedError(f"{self.folder} is in use by another trainer (PID {holder}); wait for it to end "
                                 f"or use another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing releases the flock
            self._fd = None


def sha256_path(path) -> Path:
    """The sidecar that records ``path``'s sha256: ``<path>.sha256``."""
    path = Path(path)
    return path.with_name(path.name + ".sha256")


def sha256_of(path) -> str:
    """The hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_sha256(path) -> Path:
    """Record ``path``'s sha256 in its sidecar (``sha256sum`` format: ``<hex>  <name>``); returns the sidecar."""
    side = sha256_path(path)
    atomic_write_text(side, f"{sha256_of(path)}  {Path(path).name}\n")
    return side


def verify_sha256(path, required: bool = False) -> bool:
    """Check ``path`` against its sidecar; returns whether there was one to check.

    Raises:
        CheckpointError: the sha256 differs from the recorded one, the sidecar is unreadable, or (``required``)
            there is none.
    """
    side = sha256_path(path)
    if not side.exists():
        if required:
            raise CheckpointError(f"{path}: its sha256 record {side.name} is missing, so the file cannot be verified")
        return False
    want = side.read_text().split()[:1]
    if not want or len(want[0]) != 64:
        raise CheckpointError(f"{side}: not a sha256 record ('<64 hex digits>  <name>')")
    got = sha256_of(path)
    if got != want[0].lower():
        raise CheckpointError(f"{path} is corrupted: its sha256 is {got}, {side.name} records {want[0]} (fetch the "
                              f"file again)")
    return True


def check_finite(state: dict, path, what: str = "network") -> None:
    """Raise :class:`CheckpointError` naming ``path`` and the tensors when a floating tensor of ``state`` is not
    finite."""
    bad = [k for k, v in state.items() if isinstance(v, torch.Tensor) and v.is_floating_point()
           and not bool(torch.isfinite(v).all())]
    if bad:
        more = f" and {len(bad) - 3} more" if len(bad) > 3 else ""
        raise CheckpointError(f"{path}: non-finite (NaN or inf) {what} weights in {', '.join(bad[:3])}{more}")


def load_checked(path, need: tuple[str, ...] = ("network", "config"), hint: str = "", map_location="cpu",
                 sha256: bool | None = None) -> dict:
    """Load a checkpoint (``weights_only=True``) and check it is whole: a dict with ``need``, a ``network`` state dict
    of finite tensors, a ``config`` dict, an int ``epoch`` and an ``optimizer`` with ``state`` / ``param_groups`` when
    needed.

    Args:
        path: the file. need: the entries it must have. hint: appended to every error (e.g. what to do instead).
        map_location: for ``torch.load``.
        sha256: check the file against its sidecar: True requires one, None checks it when there is one.

    Returns:
        the checkpoint dict.

    Raises:
        CheckpointError: naming ``path`` and what is wrong (``FileNotFoundError`` when there is no file).
    """
    tail = f"; {hint}" if hint else ""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint file")
    if sha256 is not False:
        try:
            verify_sha256(path, required=bool(sha256))
        except CheckpointError as e:
            raise CheckpointError(f"{e}{tail}") from None
    try:
        ck = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # truncated, overwritten or not a torch file: torch raises several types
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path} is damaged or not a checkpoint ({type(e).__name__}: {msg[:200]}){tail}") \
            from None
    if not isinstance(ck, dict):
        raise CheckpointError(f"{path} is not a pliks_ref checkpoint (a {type(ck).__name__}, not a dict){tail}")
    missing = [k for k in need if k not in ck]
    if missing:
        raise CheckpointError(f"{path} is incomplete: no {missing} entry{'s' if len(missing) > 1 else ''}{tail}")
    kinds = {"network": dict, "config": dict, "optimizer": dict, "epoch": int, "metrics": dict}
    for k, t in kinds.items():
        if k in ck and not (isinstance(ck[k], t) and not isinstance(ck[k], bool)):
            raise CheckpointError(f"{path}: its '{k}' entry is a {type(ck[k]).__name__}, not a {t.__name__}{tail}")
    if "network" in ck:
        if not all(isinstance(v, torch.Tensor) for v in ck["network"].values()):
            raise CheckpointError(f"{path}: its 'network' entry is not a state dict of tensors{tail}")
        try:
            check_finite(ck["network"], path)
        except CheckpointError as e:
            raise CheckpointError(f"{e}{tail}") from None
    if "optimizer" in need and not {"state", "param_groups"} <= set(ck["optimizer"]):
        raise CheckpointError(f"{path}: its 'optimizer' entry lacks 'state' / 'param_groups'{tail}")
    return ck
