"""The fused kernels' first compile, in the background: a cold start in a second, not minutes.

numba compiles the fused kernels on first use and caches them (``cache=True``): later processes load them in about
a second. In a fresh environment (a new clone, a new machine, an empty ``NUMBA_CACHE_DIR``) that first compile
takes ~3 min on 2 cores, most of it the moments and refinement kernels (single-view and multi-view). So, when the
cache is cold, the first fused call starts ``python -m pliks_ref.compile_kernels`` in a child process, which
compiles the kernels into the cache by running a few solves, says so once on stderr, and lets :func:`ready` answer
False: until the child is done every solve takes the pure-torch path (the same numbers up to rounding, slower), then
the fused one, loaded from the cache.

``PLIKS_COMPILE=foreground`` compiles in the calling process instead, on first use, as numba does by itself (the
tests do this, so that every run takes the same path); ``background`` is the default. One child at a time per cache
(a lock file beside numba's index files); a lock older than :data:`STALE_S` is taken over.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["MODE", "ready", "cache_is_warm"]

MODE = os.environ.get("PLIKS_COMPILE", "background")  # "background" | "foreground"
STALE_S = 900.0  # a warm-up lock older than this is abandoned (a killed child)
_STATE: dict = {}  # "state": None | "compiling" | "ready"; "proc": the child


def _dispatchers() -> list:
    from . import chain_kernels, cholesky, gn_kernels, numba_kernels, skin_kernels, views_kernels

    return [numba_kernels.moments, numba_kernels.refine, numba_kernels.assemble, numba_kernels.rhs_public,
            skin_kernels.pose_residual, cholesky.chol_solve, cholesky.chol_resolve, gn_kernels.start_rows,
            gn_kernels.gn_rows,
            gn_kernels.joint_blocks, gn_kernels.add_blocks, gn_kernels.joint_chord, gn_kernels.rotate,
            gn_kernels.chord_limit, skin_kernels.skin, skin_kernels.skin_grad, skin_kernels.relative_pose,
            views_kernels.view_rows, views_kernels.moments_rows, views_kernels.refine_rows,
            views_kernels.views_residual, chain_kernels.factor_sweep, chain_kernels.rhs_sweep,
            chain_kernels.back_sweep]  # (chain_kernels.residual: only chain_frames' refine=True, which no solver uses)


def cache_is_warm() -> bool:
    """Whether numba's cache holds a current build of every main kernel (True when that cannot be told: numba's
    cache API is private, and a wrong True only means a compile in the calling process, as without this module)."""
    try:
        return all(d._cache._cache_file._load_index() for d in _dispatchers())
    except Exception:  # noqa: BLE001  (another numba version: behave as numba does)
        return True


def _lock_path() -> Path:
    from . import numba_kernels

    return Path(numba_kernels.moments._cache._cache_path) / "pliks_warmup.lock"


def _start() -> subprocess.Popen | None:
    """Start the child unless another holds the lock; returns it (None: another process compiles, or no lock)."""
    try:
        lock = _lock_path()
        lock.parent.mkdir(parents=True, exist_ok=True)
        if lock.exists() and time.time() - lock.stat().st_mtime > STALE_S:
            lock.unlink(missing_ok=True)
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        os.close(fd)
    except FileExistsError:
        return None
    except OSError:  # an unwritable cache: numba cannot cache either; compile here, as numba would
        return False
    env = dict(os.environ, PLIKS_COMPILE="foreground", PLIKS_WARMUP_LOCK=str(lock))
    return subprocess.Popen([sys.executable, "-m", "pliks_ref.compile_kernels"], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def ready() -> bool:
    """Whether the fused kernels may be used now (module docstring); the first call may start the child."""
    st = _STATE.get("state")
    if st == "ready":
        return True
    if st is None:
        if MODE != "background" or cache_is_warm():
            _STATE["state"] = "ready"
            return True
        proc = _start()
        if proc is False:
            _STATE["state"] = "ready"
            return True
        _STATE.update(state="compiling", proc=proc, t0=time.time())
        print("pliks_ref: compiling the fast PLIKS kernels (numba) in the background, once per environment "
              "(~3 min on 2 cores); until then solve runs on the pure-torch path", file=sys.stderr, flush=True)
        return False
    proc = _STATE["proc"]
    if proc is not None and proc.poll() is None:
        return False
    if proc is None and not cache_is_warm():  # another process's child: wait for the cache, or its lock to go
        try:
            if _lock_path().exists():
                return False
        except OSError:
            pass
    _STATE["state"] = "ready"
    return True
