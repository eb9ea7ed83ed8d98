"""The installed package: an sdist and a wheel built from the checkout, installed into a fresh venv, used from outside.

The build runs in a temporary copy of the checkout's files (``git ls-files``: tracked and untracked, not ignored), so
no ``build/`` or ``*.egg-info`` is left in the checkout: the sdist by setuptools' PEP 517 hook, then the wheel from
the sdist by ``pip wheel`` (so both carry the data). The venv is made without pip (the running pip installs into it
with ``--python``) and sees the running environment's dependencies (torch, numpy, ...) through a ``.pth`` file,
which puts that ``site-packages`` after the venv's own: its editable ``pliks_ref`` is not activated there (``.pth``
files of a directory named in a ``.pth`` file are not run), and the checks assert that ``pliks_ref`` is the venv's.

Every command runs with its working folder outside the checkout, ``PYTHONPATH`` unset, ``PLIKS_FUSED=0`` (the
pure-torch solver path, the same numbers up to rounding: the installed copy's numba cache is cold, since numba
keys its cache by the source files' folder and times, and a compile of the fused kernels would take ~90 s) and
``NUMBA_CACHE_DIR`` in the temporary folder (the mesh and renderer kernels the demo uses compile there in a few
seconds).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest

from pliks_ref import resources

ROOT = Path(__file__).resolve().parent.parent
SKIP_PARTS = {".git", ".venv", ".venv-build", "build", "dist", "__pycache__", "outputs", "runs", ".cache",
              ".pytest_cache", ".ipynb_checkpoints"}

pytestmark = pytest.mark.skipif(not all((ROOT / "data_samples" / n).is_file() for n in resources.SHIPPED),
                                reason="not a full checkout (data_samples/ lacks a shipped file)")


def _checkout_files() -> list[str]:
    """The checkout's files a build reads (top-level files, ``pliks_ref/``, ``data_samples/``), not the ignored ones."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                             capture_output=True, check=True).stdout.decode()
        files = [f for f in out.split("\0") if f]
    except (OSError, subprocess.CalledProcessError):  # no git: walk, leaving out build products and environments
        files = [p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*")
                 if p.is_file() and not SKIP_PARTS & set(p.relative_to(ROOT).parts)
                 and not any(part.endswith(".egg-info") for part in p.parts)]
    return [f for f in files
            if (ROOT / f).is_file() and ("/" not in f or f.split("/")[0] in ("pliks_ref", "data_samples"))]


def _env(tmp: Path) -> dict[str, str]:
    """The environment of the installed commands (module docstring)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(PLIKS_FUSED="0", PLIKS_FUSED_GRAD="0", PLIKS_COMPILE="foreground", NUMBA_CACHE_DIR=str(tmp / "numba"),
               PLIKS_CACHE=str(tmp / "cache"), MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")
    return env


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``cmd`` in ``cwd``; fail the test with its output unless it exits 0."""
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{' '.join(map(str, cmd))} failed ({res.returncode}):\n{res.stdout}\n{res.stderr}"
    return res


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, Path]:
    """``{"sdist": ..., "wheel": ...}``: the sdist built from a copy of the checkout, the wheel built from the sdist."""
    tmp = tmp_path_factory.mktemp("build")
    src = tmp / "src"
    for f in _checkout_files():
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    env = _env(tmp)
    _run([sys.executable, "-c", f"from setuptools import build_meta; build_meta.build_sdist({str(tmp / 'dist')!r})"],
         src, env)
    shutil.rmtree(src)
    (sdist,) = (tmp / "dist").glob("*.tar.gz")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "--no-cache-dir",
          "-q", "-w", str(tmp / "wheels"), str(sdist)], tmp, env)
    (wheel,) = (tmp / "wheels").glob("pliks_ref-*.whl")
    return {"sdist": sdist, "wheel": wheel}


@pytest.fixture(scope="module")
def venv(built, tmp_path_factory) -> dict:
    """A fresh venv with the wheel installed: ``python``, ``bin``, ``site`` (its site-packages), ``work`` (a working
    folder outside the checkout), ``env``."""
    tmp = tmp_path_factory.mktemp("installed")
    env = _env(tmp)
    _run([sys.executable, "-m", "venv", "--without-pip", str(tmp / "venv")], tmp, env)
    bindir = tmp / "venv" / ("Scripts" if os.name == "nt" else "bin")
    python = bindir / ("python.exe" if os.name == "nt" else "python")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "--no-cache-dir",
          "-q", str(built["wheel"])], tmp, env)
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp,
                     env).stdout.strip())
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_pliks_test_dependencies.pth").write_text("".join(f"{p}\n" for p in sorted(deps)))
    work = tmp / "work"
    work.mkdir()
    return {"python": python, "bin": bindir, "site": site, "work": work, "env": env, "tmp": tmp}


def test_sdist_carries_the_data(built):
    with tarfile.open(built["sdist"]) as t:
        names = {n.split("/", 1)[1] for n in t.getnames() if "/" in n}
    assert {f"data_samples/{n}" for n in resources.SHIPPED} <= names
    assert {"setup.py", "pyproject.toml", "pliks_ref/resources.py"} <= names


def test_wheel_carries_the_data_and_the_command(built):
    with zipfile.ZipFile(built["wheel"]) as z:
        names = set(z.namelist())
        entry_points = next(z.read(n).decode() for n in names if n.endswith(".dist-info/entry_points.txt"))
        for n in resources.SHIPPED:  # the same bytes as the checkout's
            assert z.read(f"pliks_ref/data/{n}") == (ROOT / "data_samples" / n).read_bytes(), n
    assert not any(n.startswith(("data_samples/", "tests/")) for n in names)
    assert "pliks-ref = pliks_ref.__main__:main" in entry_points


_CHECK = r"""
import sys
from pathlib import Path

import torch

import pliks_ref
from pliks_ref import BodyModel, DEFAULT_MODEL_PATH, estimate_rotations, resources, solve
from pliks_ref.camera import backproject
from pliks_ref.learn.evaluate import load_checkpoint
from pliks_ref.metrics import mpjpe
from pliks_ref.synth import make_scenes

site, checkout = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
pkg = Path(pliks_ref.__file__).resolve()
assert pkg.is_relative_to(site) and not pkg.is_relative_to(checkout), pkg
assert resources.checkout_dir() is None
for name in resources.SHIPPED:
    assert resources.data_path(name).is_relative_to(site / "pliks_ref" / "data"), name
assert DEFAULT_MODEL_PATH.is_relative_to(site)
model = BodyModel.load()
assert Path(model.source).is_relative_to(site) and model.num_verts == 6890
net, _, info = load_checkpoint("small")  # by name: the installed copy, its sha256 checked
assert info["config"]["name"].startswith("small")

model = BodyModel.load(dtype=torch.float64)  # the README's short example, 2 scenes
s = make_scenes(model, 2, seed=0, preset="agora")
d = s.verts[..., 2:] - s.joints[:, None, 0, 2:]
X = backproject(torch.cat([s.uv, d], -1), s.K_crop, 7.0)
R0 = estimate_rotations(model, X, s.betas)
fit = solve(model, s.uv, s.K_crop, R0, iters=4)
err = float(mpjpe(fit.joints, s.joints).mean())
assert err < 1e-2, err
print("ok", pkg, err)
"""


def test_installed_package_reads_its_data_and_solves(venv):
    res = _run([str(venv["python"]), "-c", _CHECK, str(venv["site"]), str(ROOT)], venv["work"], venv["env"])
    assert res.stdout.startswith("ok ")


def test_installed_help(venv):
    res = _run([str(venv["bin"] / "pliks-ref"), "--help"], venv["work"], venv["env"])
    assert "demo" in res.stdout and "train" in res.stdout


def test_installed_fit_help(venv):
    res = _run([str(venv["bin"] / "pliks-ref"), "fit", "--help"], venv["work"], venv["env"])
    assert "usage:" in res.stdout


def test_installed_demo(venv):
    """All three parts of ``make demo``, the network part on the installed checkpoint and sample images."""
    out = venv["tmp"] / "out"
    res = _run([str(venv["bin"] / "pliks-ref"), "demo", "--out", str(out)], venv["work"], venv["env"], timeout=300)
    assert "image -> mesh: skipped" not in res.stdout
    names = ("demo_body_model.png", "demo_pliks.png", "demo_image_to_mesh.png")
    assert all((out / n).stat().st_size > 10_000 for n in names), sorted(p.name for p in out.iterdir())
    assert f"model: {venv['site']}" in res.stdout  # the installed open model


def test_data_path_without_data_names_both_places(tmp_path, monkeypatch):
    """Neither installed nor in a checkout: a FileNotFoundError that names both places and the fix."""
    repo = tmp_path / "repo"
    (repo / "data_samples").mkdir(parents=True)
    (repo / "pyproject.toml").write_text("")
    monkeypatch.setattr(resources, "_REPO", repo)
    monkeypatch.setattr(resources, "installed_dir", lambda: tmp_path / "site" / "pliks_ref" / "data")
    with pytest.raises(FileNotFoundError) as e:
        resources.data_path("open_body_model.npz")
    msg = str(e.value)
    assert str(tmp_path / "site" / "pliks_ref" / "data" / "open_body_model.npz") in msg
    assert str(repo / "data_samples" / "open_body_model.npz") in msg and "pip install" in msg
    assert resources.data_path("open_body_model.npz", required=False) == repo / "data_samples" / "open_body_model.npz"
    with pytest.raises(FileNotFoundError, match="pliks_small.pt"):
        resources.checkpoint_path("small")
    with pytest.raises(ValueError, match="shipped"):
        resources.checkpoint_path("large")
    with pytest.raises(ValueError, match="shipped"):
        resources.data_path("nothing.npz")


def test_data_path_in_the_checkout():
    """In the checkout (an editable install), the files are data_samples/'s."""
    for name in resources.SHIPPED:
        assert resources.data_path(name) == ROOT / "data_samples" / name
    assert resources.is_shipped(ROOT / "data_samples" / "pliks_small.pt")
    assert not resources.is_shipped(ROOT / "data_samples" / "open_body_model.npz")
