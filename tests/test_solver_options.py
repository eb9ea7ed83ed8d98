"""The solvers' options object (pliks_ref.system.SolveOptions) and the short argument lists it allows.

Static: every call in ``pliks_ref/*.py`` and ``pliks_ref/fast/*.py`` to a function of the solver modules passes at
most :data:`MAX_POSITIONAL` positional arguments (calls to the numba kernels, which take arrays positionally by
nature, are exempt); the checker flags a synthetic call that breaks the rule. Dynamic: ``SolveOptions`` is frozen,
``options=`` gives exactly the keywords' result, both at once is an error, and the temporal and multi-view solvers
take their own options.
"""
from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import pytest
import torch

import pliks_ref
from pliks_ref import multiview as mv
from pliks_ref import pliks
from pliks_ref import temporal as tp
from pliks_ref.rotations import random_rotations
from pliks_ref.synth import make_scenes
from pliks_ref.system import MultiviewOptions, SolveOptions, TemporalOptions

f64 = torch.float64
ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "pliks_ref"
MAX_POSITIONAL = 8
#: The modules of the numba kernels: their functions take arrays positionally (exempt from the rule).
KERNEL_MODULES = ("fast/numba_kernels.py", "fast/cholesky.py", "fast/views_kernels.py")
#: The solver modules: a call to a function defined in one of them is a call to a solver-internal function.
SOLVER_MODULES = ("pliks.py", "pliks_naive.py", "system.py", "checks.py", "temporal.py", "multiview.py", "fast/*.py")


# ---------------------------------------------------------------- the static check
def _is_njit(fn: ast.FunctionDef) -> bool:
    return any("njit" in ast.unparse(d) or "numba.jit" in ast.unparse(d) for d in fn.decorator_list)


def _functions(tree: ast.AST):
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def kernel_names(sources: dict[str, str]) -> set[str]:
    """Names of the functions defined in the kernel modules, and of every ``@numba.njit`` function."""
    out = set()
    for rel, src in sources.items():
        for fn in _functions(ast.parse(src)):
            if rel in KERNEL_MODULES or _is_njit(fn):
                out.add(fn.name)
    return out


def solver_functions(sources: dict[str, str], kernels: set[str]) -> dict[str, bool]:
    """``{name: takes *args}`` of the functions defined in the solver modules (kernels excluded)."""
    out: dict[str, bool] = {}
    for rel, src in sources.items():
        if rel in KERNEL_MODULES or not any(Path(rel).match(p) for p in SOLVER_MODULES):
            continue
        for fn in _functions(ast.parse(src)):
            if fn.name not in kernels:
                out[fn.name] = out.get(fn.name, False) or fn.args.vararg is not None
    return out


def _callee(call: ast.Call) -> str | None:
    f = call.func
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None


def positional_violations(sources: dict[str, str], limit: int = MAX_POSITIONAL) -> tuple[list[str], int]:
    """``(["file:line: name(k positional)", ...], the largest count seen)`` over the calls to solver functions.

    A starred argument (``f(*args)``) hides its count: it is a violation unless the callee takes ``*args``.
    """
    kernels = kernel_names(sources)
    solver = solver_functions(sources, kernels)
    bad, most = [], 0
    for rel, src in sources.items():
        for call in (n for n in ast.walk(ast.parse(src)) if isinstance(n, ast.Call)):
            name = _callee(call)
            if name is None or name in kernels or name not in solver:
                continue
            k = sum(not isinstance(a, ast.Starred) for a in call.args)
            most = max(most, k)
            starred = any(isinstance(a, ast.Starred) for a in call.args) and not solver[name]
            if k > limit or starred:
                bad.append(f"{rel}:{call.lineno}: {name}({k} positional{', starred' if starred else ''})")
    return bad, most


def _package_sources() -> dict[str, str]:
    paths = sorted(PKG.glob("*.py")) + sorted((PKG / "fast").glob("*.py"))
    return {p.relative_to(PKG).as_posix(): p.read_text() for p in paths}


def test_no_solver_call_passes_more_than_eight_positional_arguments():
    bad, most = positional_violations(_package_sources())
    assert not bad, f"calls with more than {MAX_POSITIONAL} positional arguments (pass options by name):\n" + \
        "\n".join(bad)
    assert 6 <= most <= MAX_POSITIONAL  # (the checker sees the solver calls at all)


def test_positional_checker_flags_a_long_call():
    """A synthetic 9-positional call to a solver function fails; a kernel call, 8 positional or keywords do not."""
    src = {
        "fast/solver.py": "def _solve_loop(model, uv, K, R, w, beta0, *, options=None):\n    pass\n"
                          "def use_fused(*tensors):\n    pass\n",
        "fast/numba_kernels.py": "def moments(a, b, c, d, e, f, g, h, i, j):\n    pass\n",
        "pliks.py": "@numba.njit\ndef tiny(a, b, c, d, e, f, g, h, i):\n    pass\n"
                    "def solve():\n"
                    "    _solve_loop(m, uv, K, R, w, b0, ids, opts, fz)\n"  # 9: flagged
                    "    _solve_loop(m, uv, K, R, w, b0, ids, opts)\n"  # 8: fine
                    "    _solve_loop(m, *args)\n"  # hidden count: flagged
                    "    use_fused(uv, *rest)\n"  # a varargs function: fine
                    "    moments(1, 2, 3, 4, 5, 6, 7, 8, 9, 10)\n"  # kernel: exempt
                    "    tiny(1, 2, 3, 4, 5, 6, 7, 8, 9)\n"  # njit: exempt
                    "    torch.einsum('a', 1, 2, 3, 4, 5, 6, 7, 8, 9)\n",  # not a solver function
    }
    bad, most = positional_violations(src)
    assert bad == ["pliks.py:5: _solve_loop(9 positional)", "pliks.py:7: _solve_loop(1 positional, starred)"]
    assert most == 9


# ---------------------------------------------------------------- SolveOptions
@pytest.fixture(scope="module")
def scene(toy64):
    s = make_scenes(toy64, 3, seed=2)
    g = torch.Generator().manual_seed(4)
    R0 = random_rotations((3, 24), math.radians(10.0), generator=g) @ s.R_world
    w = torch.rand(3, toy64.num_verts, generator=g, dtype=f64) + 0.1
    return s, R0, w


def _equal(a, b):
    for f in ("pose", "R_world", "betas", "transl", "verts", "joints", "t", "residuals"):
        assert torch.equal(getattr(a, f), getattr(b, f)), f


def test_options_are_frozen_and_exported():
    o = SolveOptions(w_beta=0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.w_beta = 1.0
    assert pliks_ref.SolveOptions is SolveOptions and pliks.SolveOptions is SolveOptions
    assert (o.iters, o.method, o.solve_dtype, o.check_front) == (1, "structured", f64, True)
    assert TemporalOptions().iters == 3 and MultiviewOptions().iters == 3 and MultiviewOptions().fused is None
    assert dataclasses.replace(o, iters=2).iters == 2 and o.iters == 1


def test_rows_and_cast():
    """``rows`` cuts the per-body tensors (``[B]`` weights, priors), ``cast`` moves the priors to the solve dtype."""
    o = SolveOptions(w_beta=torch.arange(4.0), beta_prior=torch.ones(4, 10), w_pose=0.3, w_depth=torch.tensor(2.0),
                     depth_prior=torch.arange(4.0))
    r = o.rows(slice(1, 3))
    assert r.w_beta.tolist() == [1.0, 2.0] and r.beta_prior.shape == (2, 10) and r.depth_prior.tolist() == [1.0, 2.0]
    assert r.w_pose == 0.3 and r.w_depth is o.w_depth  # floats and 0-d tensors as they are
    plain = SolveOptions(w_beta=0.1)
    assert plain.rows(slice(0, 1)) is plain and plain.cast(f64) is plain  # nothing to cut or cast: no copy
    c = o.cast(f64)
    assert c.beta_prior.dtype == f64 and c.depth_prior.dtype == f64 and c.w_beta is o.w_beta


@pytest.mark.parametrize("method", ["structured", "cholesky"])
def test_options_equal_the_keywords(toy64, scene, method):
    s, R0, w = scene
    kw = dict(w_beta=0.3, beta_prior=s.betas * 0.5, w_pose=torch.tensor([0.2, 0.05, 0.1], dtype=f64),
              depth_prior=s.transl[:, 2], w_depth=0.4, w_joint=1.5, iters=2, method=method)
    ref = pliks.solve(toy64, s.uv, s.K_crop, R0, w=w, **kw)
    out = pliks.solve(toy64, s.uv, s.K_crop, R0, w=w, options=SolveOptions(**kw))
    _equal(out, ref)
    out = pliks_ref.solve(toy64, s.uv, s.K_crop, R0, w, None, options=SolveOptions(**kw))
    _equal(out, ref)


def test_options_and_keywords_conflict(toy64, scene):
    s, R0, w = scene
    with pytest.raises(TypeError, match=r"either as options=SolveOptions\(\.\.\.\) or as keywords, not both.*w_beta"):
        pliks.solve(toy64, s.uv, s.K_crop, R0, options=SolveOptions(), w_beta=0.1)
    with pytest.raises(TypeError, match=r"solve\(\) got unexpected keyword argument\(s\) \['w_betta'\]"):
        pliks.solve(toy64, s.uv, s.K_crop, R0, w_betta=0.1)
    with pytest.raises(TypeError, match="options must be a SolveOptions, got dict"):
        pliks.solve(toy64, s.uv, s.K_crop, R0, options=dict(w_beta=0.1))
    with pytest.raises(TypeError, match="options must be a SolveOptions, got TemporalOptions"):
        pliks.solve(toy64, s.uv, s.K_crop, R0, options=TemporalOptions())
    with pytest.raises(TypeError):  # the options are keyword-only
        pliks.solve(toy64, s.uv, s.K_crop, R0, None, None, 0.3)


@pytest.mark.parametrize("bad, match", [
    (dict(iters=0), "iters must be an int >= 1"), (dict(method="svd"), "method must be"),
    (dict(w_beta=-1.0), "w_beta must be a finite float >= 0"), (dict(w_depth=1.0), "w_depth > 0 needs depth_prior"),
    (dict(depth_target="z"), "depth_target must be"), (dict(linear_model="rigid"), "linear_model must be"),
])
def test_bad_option_names_the_field(toy64, scene, bad, match):
    s, R0, w = scene
    for kw in (bad, dict(options=SolveOptions(**bad))):
        with pytest.raises(ValueError, match=match):
            pliks.solve(toy64, s.uv, s.K_crop, R0, **kw)
    with pytest.raises(TypeError, match="solve_dtype must be"):
        pliks.solve(toy64, s.uv, s.K_crop, R0, options=SolveOptions(solve_dtype=torch.float16))


def test_temporal_takes_its_options(toy64, scene):
    s, R0, w = scene
    kw = dict(lambda_pose=2.0, lambda_transl=3.0, w_beta=0.2, beta_prior=s.betas[0], w_pose=0.01, iters=2,
              transl_joints="root")
    ref = tp.solve(toy64, s.uv, s.K_crop[0], R0, w=w, **kw)
    out = tp.solve(toy64, s.uv, s.K_crop[0], R0, w=w, options=TemporalOptions(**kw))
    _equal(out, ref)
    assert torch.equal(out.beta, ref.beta)
    naive = tp.solve_naive(toy64, s.uv, s.K_crop[0], R0, w=w, options=TemporalOptions(**kw))
    assert (naive.verts - ref.verts).abs().max() < 1e-8
    with pytest.raises(TypeError, match="options must be a TemporalOptions, got SolveOptions"):
        tp.solve(toy64, s.uv, s.K_crop[0], R0, options=SolveOptions())
    with pytest.raises(TypeError, match="not both"):
        tp.solve(toy64, s.uv, s.K_crop[0], R0, options=TemporalOptions(), lambda_pose=1.0)
    with pytest.raises(ValueError, match="temporal solve does not support"):
        tp.solve(toy64, s.uv, s.K_crop[0], R0, w_joint=1.0)


def test_multiview_takes_its_options(toy64, scene):
    s, R0, w = scene
    eye, zero = torch.eye(3, dtype=f64).expand(3, 1, 3, 3), torch.zeros(3, 1, 3, dtype=f64)
    args = (toy64, s.uv[:, None], s.K_crop[:, None], eye, zero, R0)
    kw = dict(w_beta=0.3, beta_prior=s.betas * 0.5, w_pose=0.02, iters=2, fused=False)
    ref = mv.solve(*args, w=w[:, None], **kw)
    out = mv.solve(*args, w=w[:, None], options=MultiviewOptions(**kw))
    _equal(out, ref)
    single = pliks.solve(toy64, s.uv, s.K_crop, R0, w=w, preset="dlt", w_beta=0.3, beta_prior=s.betas * 0.5,
                         w_pose=0.02, iters=2)  # the algebraic single-view solver: one camera, the same problem
    assert (single.verts - out.verts).abs().max() < 1e-9
    naive = mv.solve_naive(*args, w=w[:, None], options=MultiviewOptions(**dict(kw, method="qr")))
    assert (naive.verts - ref.verts).abs().max() < 1e-8
    with pytest.raises(TypeError, match="not both"):
        mv.solve(*args, options=MultiviewOptions(), iters=1)
    with pytest.raises(ValueError, match="does not support w_joint"):
        mv.solve(*args, w_joint=1.0)


def test_result_take_and_cat_round_trip(toy64):
    """``PliksResult.take`` cuts every field alike and ``PliksResult.cat`` puts the parts back together."""
    from pliks_ref.system import PliksResult

    s = make_scenes(toy64, 3, seed=2)
    fit = pliks.solve(toy64, s.uv, s.K_crop, s.R_world, iters=2)
    parts = [fit.take(slice(0, 1)), fit.take(torch.tensor([1, 2]))]
    assert parts[1].verts.shape == (2, toy64.num_verts, 3) and parts[1].residuals.shape == (2, 2)
    back = PliksResult.cat(parts)
    for f in ("pose", "R_world", "betas", "transl", "verts", "joints", "t", "residuals"):
        assert torch.equal(getattr(back, f), getattr(fit, f)), f
