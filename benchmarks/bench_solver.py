"""Benchmark the PLIKS solvers: dense lstsq, dense normal equations (Cholesky) and structured; one table.

Each row is one run in a fresh subprocess (so that its peak memory is its own): the open body
model in float64, seeded ``make_scenes`` bodies ("agora" preset, crop intrinsics), exact uv,
``R_init`` = the true world rotations each perturbed by 10 degrees, ARE excluded.

* ``solve`` fits/s: the whole :func:`pliks_ref.solve` call (validation, assembly, factorisation,
  refinement, rotation update, posing the full 6,890-vertex mesh, residuals), best of the repeats;
* rows ``lstsq``, ``cholesky``, ``structured`` run ``solve``'s default (the robust preset: the reprojection
  objective); ``structured, dlt`` the algebraic rows of Eqs. 6-7 (``preset="dlt"``), side by side in the same run;
* ``system`` fits/s: assembly + solve only (the algebraic system) (dense: ``build_system`` + ``solve_least_squares``;
  structured: ``pliks_ref.fast.solve_normal_equations``), one pass (1-pass rows only);
* MFLOP/fit and share of GEMM peak (structured CPU rows): :func:`structured_mflop`'s model count of one fit's
  arithmetic, and fits/s times that over this machine's float64 GEMM rate (a large ``torch.mm`` in the same run,
  printed above the table): how far the solver is from the arithmetic limit;
* peak MB: the growth of the process's peak RSS (``VmHWM``) over its RSS before the timed calls (CPU), or
  ``torch.cuda.max_memory_allocated`` (GPU).

Context rows (CPU, full mesh, not PLIKS): ``pliks_ref.experiments.iterative_fit.fit_iterative`` (L-BFGS on the same
2D projections from the same ``R_init``, a fixed 100 iterations: about 10 mm from this init, see
``docs/results/experiments.md`` section 5 for time-to-accuracy) at batch 1, and smplfitter (3D
vertices as input, float32, 1 iteration; ``benchmarks/requirements-experiments.txt``, skipped when
missing) at batch 1 and 64; ``--no-context`` skips them.

Each timing repeats the call until 1 s has passed (at least once, at most 20 times) and keeps
the best; every row warms up (batch 1) first, which also compiles / loads the numba kernels.

Usage::

    python benchmarks/bench_solver.py                 # the full table (~10-20 min on 2 cores)
    python benchmarks/bench_solver.py --quick         # batch 1 and 64, full mesh only
    python benchmarks/bench_solver.py --out docs/results/solver_benchmark.md
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import torch

#: row name -> (solve's method, fused: None = when possible / False = pure torch, preset: None = solve's default)
METHODS = {"lstsq": ("lstsq", None, None), "cholesky": ("cholesky", None, None), "structured": ("structured", None, None),
           "structured (pure torch)": ("structured", False, None), "structured, dlt": ("structured", None, "dlt")}
# context rows (not PLIKS; full mesh, 1 "pass" only): an iterative 2D fit with a fixed budget, and smplfitter
CONTEXT = {"iterative L-BFGS, 100 it (2D)": ("lbfgs", 100), "smplfitter, 1 it (3D, float32)": ("smplfitter", 1)}
CONTEXT_BATCHES = {"lbfgs": (1,), "smplfitter": (1, 64)}
DENSE_LIMIT_GB = 4.0  # skip dense runs whose A alone would exceed this


def _status_mb(field: str) -> float:
    """``VmRSS`` / ``VmHWM`` (peak RSS of this address space: unlike ``ru_maxrss``, not inherited over exec)."""
    with open("/proc/self/status") as f:
        return next(int(ln.split()[1]) for ln in f if ln.startswith(field + ":")) / 1024


def _reset_peak() -> float:
    """Reset ``VmHWM`` to the current RSS; return that RSS (MB)."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    return _status_mb("VmRSS")


def _fits_per_s(fn, B: int, min_time: float, sync=lambda: None) -> tuple[float, float]:
    """Repeat ``fn`` until ``min_time`` s have passed (at least once, at most 20 times): ``(B / best, B / median)``."""
    times, t_all = [], time.perf_counter()
    while not times or (time.perf_counter() - t_all < min_time and len(times) < 20):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return B / min(times), B / sorted(times)[len(times) // 2]


def child(cfg: dict) -> dict:
    """Run one configuration and return its timings (called in a subprocess)."""
    from pliks_ref import BodyModel, solve
    from pliks_ref.fast import solver as st
    from pliks_ref.pliks import build_system, solve_least_squares

    if cfg["method"] in CONTEXT:
        return _context_child(cfg)
    torch.set_grad_enabled(False)
    dev = torch.device(cfg["device"])
    method, fused, preset = METHODS[cfg["method"]]
    pre = {} if preset is None else {"preset": preset}
    if fused is False:
        st.FUSED = False
    model = BodyModel.load(dtype=torch.float64, device=dev)
    data = torch.load(cfg["data"])
    B, ids = cfg["batch"], data["ids"] if cfg["subset"] else None
    uv = data["uv"][:B] if ids is None else data["uv"][:B, ids]
    uv, K, R = uv.to(dev), data["K"][:B].to(dev), data["R"][:B].to(dev)
    ids = None if ids is None else ids.to(dev)

    def run_solve():
        return solve(model, uv, K, R, iters=cfg["passes"], method=method, vertex_ids=ids, **pre)

    def run_system():
        if method == "structured":
            return st.solve_normal_equations(model, uv, K, R, vertex_ids=ids)
        A, b = build_system(model, uv, K, R, vertex_ids=ids)
        return solve_least_squares(A, b, method)

    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    solve(model, uv[:1], K[:1], R[:1], method=method, vertex_ids=ids, **pre)  # warm-up: JIT, caches
    sync()
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    rss0 = _reset_peak()
    out = {}
    for name, fn in (("solve", run_solve), ("system", run_system)) if cfg["passes"] == 1 else (("solve", run_solve),):
        out[name], out[name + "_median"] = _fits_per_s(fn, B, cfg["min_time"], sync)
        if name == "solve":
            out["peak_mb"] = (torch.cuda.max_memory_allocated() / 2**20 if dev.type == "cuda"
                              else _status_mb("VmHWM") - rss0)
    out["load"] = os.getloadavg()[0]
    return out


def _context_child(cfg: dict) -> dict:
    """Context rows: ``pliks_ref.experiments.iterative_fit.fit_iterative`` (L-BFGS on the same 2D projections, fixed
    iterations, from the same ``R_init``), or smplfitter (3D vertices as input, float32; skipped when not installed)."""
    import tempfile as tf

    from pliks_ref import BodyModel
    from pliks_ref.are import world_to_relative
    from pliks_ref.rotations import matrix_to_axis_angle
    kind, iters = CONTEXT[cfg["method"]]
    data = torch.load(cfg["data"])
    B = cfg["batch"]
    model = BodyModel.load(dtype=torch.float64)
    if kind == "lbfgs":
        from pliks_ref.experiments.iterative_fit import fit_iterative
        pose0 = matrix_to_axis_angle(world_to_relative(data["R"][:B], model.parents))
        fn = lambda: fit_iterative(model, data["uv"][:B], data["K"][:B], pose0, max_iters=iters,  # noqa: E731
                                   tol_loss=0.0, record_every=10 ** 9)
    else:
        import smplfitter.pt as sfp

        from pliks_ref.experiments.baselines import export_for_smplfitter
        tmp = tf.mkdtemp()
        bm = sfp.BodyModel("smpl", "neutral", model_root=str(export_for_smplfitter(model, tmp)), num_betas=10)
        fitter = sfp.BodyFitter(bm)
        target = data["verts"][:B].float()
        fn = lambda: fitter.fit(target, num_iter=iters, beta_regularizer=0.0,  # noqa: E731
                                requested_keys=["pose_rotvecs", "shape_betas", "trans"])
    fn()  # warm-up
    rss0 = _reset_peak()
    best, median = _fits_per_s(fn, B, cfg["min_time"])
    return {"solve": best, "solve_median": median, "peak_mb": _status_mb("VmHWM") - rss0, "load": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    ap.add_argument("--passes", type=int, nargs="+", default=[1, 3])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--subset", type=int, default=900, help="vertices of the subset rows (0: none)")
    ap.add_argument("--min-time", type=float, default=1.0, help="repeat each timing for at least this long (s)")
    ap.add_argument("--quick", action="store_true", help="batch 1 and 64, full mesh, 1 pass")
    ap.add_argument("--no-context", action="store_true", help="skip the iterative-fit and smplfitter rows")
    ap.add_argument("--out", help="also write the markdown table (with the machine) to this file")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(json.loads(a.child))))
        return
    if a.quick:
        a.batches, a.passes, a.subset = [1, 64], [1], 0
    from pliks_ref import BodyModel
    from pliks_ref.rotations import random_rotations
    from pliks_ref.synth import make_scenes

    model = BodyModel.load(dtype=torch.float64)
    Bmax = max(a.batches)
    s = make_scenes(model, Bmax, seed=0)
    g = torch.Generator().manual_seed(1)
    R = random_rotations((Bmax, 24), 10 * torch.pi / 180, generator=g, dtype=torch.float64) @ s.R_world
    ids = torch.randperm(model.num_verts, generator=g)[:a.subset].sort().values if a.subset else None
    tmp = tempfile.NamedTemporaryFile(suffix=".pt", delete=False)
    torch.save({"uv": s.uv, "K": s.K_crop, "R": R, "ids": ids, "verts": s.verts}, tmp.name)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    rows = []
    for dev in devices:
        for n_sub in ([0, a.subset] if a.subset else [0]):
            n = n_sub or model.num_verts
            for passes in a.passes:
                for B in a.batches:
                    res = {}
                    for m in a.methods:
                        if dev == "cuda" and m == "structured (pure torch)":
                            continue  # on CUDA "structured" is the pure-torch path already
                        if m in ("lstsq", "cholesky") and B * 2 * n * 154 * 8 / 2**30 > DENSE_LIMIT_GB:
                            res[m] = None
                            continue
                        cfg = dict(device=dev, method=m, batch=B, subset=bool(n_sub), passes=passes, data=tmp.name,
                                   min_time=a.min_time)
                        p = subprocess.run([sys.executable, __file__, "--child", json.dumps(cfg)], capture_output=True,
                                           text=True)
                        if p.returncode:
                            print(p.stderr[-2000:], file=sys.stderr)
                            res[m] = None
                            continue
                        res[m] = json.loads(p.stdout.strip().splitlines()[-1])
                        print(f"  {dev} n={n} passes={passes} B={B} {m}: {res[m]}", file=sys.stderr, flush=True)
                    rows.append((dev, n, passes, B, res))
    if not a.no_context:
        _context_rows(rows, a, tmp.name, model.num_verts)
    os.unlink(tmp.name)
    peak = gemm_peak()
    table = _table(rows, a.methods + ([] if a.no_context else list(CONTEXT)), roof=(model, peak))
    table = (f"float64 GEMM peak of this machine (torch.mm, 2048², {torch.get_num_threads()} threads, best of 5): "
             f"{peak:.1f} GFLOP/s\n\n" + table)
    print(table)
    if a.out:
        with open(a.out, "w") as f:
            f.write(_machine() + "\n\nCommand: `" + " ".join(["python"] + sys.argv) + "`\n\n" + table + "\n")


def _context_rows(rows, a, data, n):
    """Append the context rows (CPU, full mesh, 1 pass) to ``rows``; ratios to the same batch's dense rows."""
    try:
        import smplfitter  # noqa: F401
        have_sf = True
    except ImportError:
        have_sf = False
        print("smplfitter not installed (pip install -r benchmarks/requirements-experiments.txt): its rows skipped",
              file=sys.stderr)
    for m, (kind, _) in CONTEXT.items():
        if kind == "smplfitter" and not have_sf:
            continue
        for B in CONTEXT_BATCHES[kind]:
            if B not in a.batches:
                continue
            cfg = dict(device="cpu", method=m, batch=B, subset=False, passes=1, data=data, min_time=a.min_time)
            p = subprocess.run([sys.executable, __file__, "--child", json.dumps(cfg)], capture_output=True, text=True)
            if p.returncode:
                print(p.stderr[-2000:], file=sys.stderr)
                continue
            r = json.loads(p.stdout.strip().splitlines()[-1])
            print(f"  cpu n={n} B={B} {m}: {r}", file=sys.stderr, flush=True)
            dense = next((res for dev, nn, ps, bb, res in rows if dev == "cpu" and nn == n and ps == 1 and bb == B), {})
            rows.append(("cpu", n, 1, B, {m: r, "_ref": dense}))


def gemm_peak() -> float:
    """This machine's float64 GEMM rate, GFLOP/s: the best of 5 ``torch.mm`` of two 2048 x 2048 matrices."""
    a, b = torch.randn(2048, 2048, dtype=torch.float64), torch.randn(2048, 2048, dtype=torch.float64)
    torch.mm(a, b)
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        torch.mm(a, b)
        ts.append(time.perf_counter() - t0)
    return 2 * 2048 ** 3 / min(ts) / 1e9


def structured_mflop(model, n: int, passes: int, ids=None) -> float:
    r"""A model count of one structured fit's floating-point operations (MFLOP; a multiply-add counts 2).

    Per used vertex (``n`` of them; ``ids`` or all for the mean of :math:`k`) with :math:`k` skinning joints (the
    model's weights; SMPL-like meshes: ~1.9) and :math:`n_\beta`
    shape coefficients, per pass: the rows and :math:`h` (30), the pair moments :math:`S_{jl}` (:math:`60 k(k+1)`),
    the blended rotation, :math:`G_i` and :math:`Q_i G_i` (:math:`18 k + 36 n_\beta`), :math:`V_j`
    (:math:`24 n_\beta k`), :math:`\beta\beta` (:math:`6 n_\beta^2`), :math:`U_j` (:math:`18 + 24 k`) and the
    refinement's vertices and moments (:math:`66 k + 40`); per fit and pass: the assembly (per joint pair
    :math:`2 (6 \cdot 12 \cdot 12 + 6 \cdot 12 \cdot 6)`, per joint :math:`2 \cdot 6 \cdot 12 n_\beta`), the
    Cholesky :math:`P^3 / 3 + 4 P^2` and the shaped vertices (:math:`6 n n_\beta`); then the posing of all
    :math:`N` vertices (:math:`6 N n_\beta + 24 \bar k N`). An estimate of the arithmetic, not of the memory traffic.
    """
    W = model.weights.double() > 0
    k = W.sum(1).double() if ids is None else W[ids].sum(1).double()
    nb = model.num_betas
    P = 6 * 24 + nb
    pairs = int(((W.double().T @ W.double()) > 0).triu().sum())
    vert = (30 + 60 * k * (k + 1) + 18 * k + 36 * nb + 24 * nb * k + 6 * nb * nb + 18 + 24 * k + 66 * k + 40).mean() * n
    fit = pairs * 2 * (6 * 12 * 12 + 6 * 12 * 6) + 24 * 2 * 6 * 12 * nb + P ** 3 / 3 + 4 * P ** 2 + 6 * n * nb
    N = model.num_verts
    pose = 6 * N * nb + 24 * float(W.sum(1).double().mean()) * N
    return float(passes * (vert + fit) + pose) / 1e6


def _fmt(r, key):
    return "-" if r is None or key not in r else f"{r[key]:,.1f}" if r[key] < 100 else f"{r[key]:,.0f}"


def _table(rows, methods, roof=None) -> str:
    """The markdown table; ``roof``: ``(model, GEMM GFLOP/s)`` adds the structured rows' MFLOP per fit
    (:func:`structured_mflop`) and their share of that peak."""
    head = ("| device | n | passes | batch | method | solve fits/s | × lstsq | × cholesky | × structured, dlt | "
            "system fits/s | peak MB | MFLOP/fit | share of GEMM peak | load |")
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    for dev, n, passes, B, res in rows:
        for m in methods:
            if m not in res:
                continue
            r, refs = res[m], res.get("_ref", res)  # context rows: ratios to the same batch's dense rows
            ratio = lambda ref: ("-" if r is None or refs.get(ref) is None  # noqa: E731
                                 else f"{r['solve'] / refs[ref]['solve']:.1f}")
            peak = "-" if r is None else f"{r['peak_mb']:,.0f}"
            load = "-" if r is None else f"{r['load']:.1f}"
            name = m if r is not None else m + " (not run: A > %g GB)" % DENSE_LIMIT_GB
            mf = share = "-"
            if roof is not None and r is not None and dev == "cpu" and m.startswith("structured"):
                f = structured_mflop(roof[0], n, passes)
                mf, share = f"{f:.1f}", f"{r['solve'] * f / 1e3 / roof[1]:.1%}"
            out.append(f"| {dev} | {n} | {passes} | {B} | {name} | {_fmt(r, 'solve')} | {ratio('lstsq')} | "
                       f"{ratio('cholesky')} | {ratio('structured, dlt')} | {_fmt(r, 'system')} | {peak} | {mf} | "
                       f"{share} | {load} |")
    return "\n".join(out)


def _machine() -> str:
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "?")
    try:
        import numba
        nb = f"numba {numba.__version__}"
    except ImportError:
        nb = "no numba (pure-torch structured path)"
    flags = next((ln.split(":", 1)[1].split() for ln in open("/proc/cpuinfo") if ln.startswith("flags")), [])
    simd = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    return (f"Machine: {cpu} ({simd}), {os.cpu_count()} cores ({torch.get_num_threads()} torch threads), "
            f"{os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES') / 2**30:.0f} GB RAM, Python "
            f"{platform.python_version()}, torch {torch.__version__}, {nb}, float64. "
            f"Load average when the table was written: {os.getloadavg()[0]:.1f}.")


if __name__ == "__main__":
    main()
