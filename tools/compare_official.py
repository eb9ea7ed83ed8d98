r"""Check that ``preset="paper"`` reproduces the authors' ARE and PLIKS solver (the official PLIKS code).

Usage::

    python tools/compare_official.py PATH            # PATH: a checkout of github.com/karShetty/PLIKS
    python tools/compare_official.py PATH --n 8 --seed 0 --rotation-deg 30 --json out.json
    python tools/compare_official.py                 # no PATH: prints that it is skipped, exits 0

The official solver (``PATH/pliks/model/PLIKS.py``, class ``PLIKS`` and ``solve_lstq``, with ``rodrigues_smpl`` and
``matrix_to_axis_angle`` from ``PATH/pliks/utils.py``) is loaded from its own source text, never copied here, with
three mechanical adaptations that leave its maths alone:

* **float64**: every ``torch.float32`` of the two files is read as ``torch.float64`` and the calls run under
  ``torch.set_default_dtype(torch.float64)`` (their ``torch.eye(4)`` takes the default dtype);
* **no jitter**: ``rodrigues_smpl`` adds a random :math:`\mathcal N(0, 10^{-8})` vector to the axis-angle before
  taking its norm; that one expression is replaced by zeros (``--keep-jitter`` keeps it, seeded, for the extra
  row that measures it);
* **stubs**: ``vtk`` (imported by ``utils.py`` for mesh export only) is an empty module, and the ``smpl`` object the
  class reads is a namespace with the open body model's ``kintree_table``, ``shapedirs``, ``v_template`` and
  ``J_regressor`` (float64). The class is built as the official demo builds its full-mesh variant: segments
  ``kin_list`` = the vertices whose largest blend weight is each joint, ``x_mean`` = template, ``b_std`` =
  shapedirs, ``blend_w`` = blend weights, ``sparse=False`` (the open model has SMPL's 6,890 vertices).

Inputs: the Table 2 scenes (``make_scenes(model, n, seed, preset="narrow")``, exact crop pixels ``s.uv``, crop
intrinsics ``s.K_crop``), lifted as in Table 2's paper protocol (Eq. 2 with the fixed camera, f = 1000 px on
224 px, root at 7 m). The official ``forward`` takes those as ``pred_uvdw = [u, v, d, 1]``, ``pred_depth = 7``,
``K_fix`` = the fixed camera (ARE's lift) and ``K_img`` = the crop's :math:`\hat K` (PLIKS's rows), both in the
code's 4x4 layout (:func:`embed_K`). Compared:

* **ARE** (paper Eq. 3): ``pliks_ref.are.estimate_rotations(model, X, betas, weighted_centroid=False)`` (blend
  power 2) against the official ARE (``run_pliks=False``), on the same lifted vertices X: largest rotation
  difference over 24 joints and all scenes, degrees (target 1e-9°);
* **PLIKS** 1 and 3 passes: ``pliks_ref.pliks.solve(model, uv, K, R_init, preset="paper", iters=k,
  method="cholesky", w_beta=..., beta_prior=...)`` (``R_init`` = our ARE) against ``PLIKS(run_iters=k)``: largest
  vertex difference of the two posed bodies, mm (target 1e-4 mm). Two settings: Table 2's (ARE at the template,
  no shape prior: ``lambda_factor`` so large that their weight is exactly 0) and a shape prior (ARE and the prior
  at the GT betas, ``lambda_factor = 1``, their trained sparse model's value);
* **rotated crop** (information, no target): the same scenes cropped with an in-plane rotation, so that
  :math:`\hat K` has off-diagonal terms, which the official rows drop (they read only
  :math:`m_{00}, m_{02}, m_{11}, m_{12}`); both solvers' errors against the ground truth.

Units of the shape prior: the official rows are :math:`\lambda(\beta - \tilde\beta)` with
:math:`\lambda = \exp(\lambda_f \log(1/3)) = 3^{-\lambda_f}` (``lambda_factor`` :math:`\lambda_f`), appended to the
image rows as they are; ``pliks_ref``'s ``weight_units="raw"`` rows are :math:`\sqrt{\omega_\beta}(\beta -
\beta_{prior})`, so :math:`\omega_\beta = \lambda^2 = 9^{-\lambda_f}` (:func:`w_beta_from_lambda_factor`).

Prints a markdown table and exits 1 if a target fails (0 when skipped). Needs torch and ``pliks_ref`` only.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import subprocess
import sys
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
# torch and pliks_ref are imported inside the functions that use them, so that the skip path stays instant

OFFICIAL_SOLVER = "pliks/model/PLIKS.py"
OFFICIAL_UTILS = "pliks/utils.py"
#: the expression of ``rodrigues_smpl`` that draws the random jitter, and what replaces it
JITTER_EXPR = "r.clone().normal_(std=1e-8)"
NO_JITTER_EXPR = "torch.zeros_like(r)"
#: a ``lambda_factor`` whose official weight 3**-lambda_factor underflows to exactly 0.0 in float64
LAMBDA_OFF = 1.0e4
#: targets: ARE rotation difference (degrees), PLIKS vertex difference (mm)
TARGET_ARE_DEG = 1e-9
TARGET_PLIKS_MM = 1e-4
ROOT_DEPTH = 7.0  # Table 2's root depth for the lift (m)


# --------------------------------------------------------------------------------------------------- pure helpers
def official_lambda(lambda_factor: float) -> float:
    r"""The official shape-prior row weight :math:`\lambda = \exp(\lambda_f \log(1/3)) = 3^{-\lambda_f}`."""
    return math.exp(lambda_factor * math.log(1.0 / 3.0))


def w_beta_from_lambda_factor(lambda_factor: float) -> float:
    r"""``pliks_ref``'s ``w_beta`` (``weight_units="raw"``) equal to the official ``lambda_factor``: :math:`\lambda^2`.

    The official rows are :math:`\lambda(\beta - \tilde\beta)`, ours :math:`\sqrt{\omega_\beta}(\beta -
    \beta_{prior})`, both beside the same image rows, so :math:`\omega_\beta = \lambda^2 = 9^{-\lambda_f}`.
    """
    return official_lambda(lambda_factor) ** 2


def embed_K(K: torch.Tensor) -> torch.Tensor:
    """``[B, 3, 3]`` intrinsics -> the official code's ``[B, 4, 4]`` layout.

    Rows ``[K_0, 0]``, ``[K_1, 0]``, ``[0, 0, 0, 1]``, ``[0, 0, 1, 0]``: rows 0, 1, 3 with columns 0-2 give back ``K``
    (ARE's lift) and rows 0, 1, 3 are the 3x4 projection ``[K | 0]`` (PLIKS's ``m00 .. m23``).
    """
    import torch

    B = K.shape[0]
    out = torch.zeros(B, 4, 4, dtype=K.dtype, device=K.device)
    out[:, :2, :3] = K[:, :2]
    out[:, 2, 3] = 1.0
    out[:, 3, 2] = 1.0
    return out


def rotation_diff_deg(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    r"""Geodesic angle between rotations, accurate near 0: :math:`2\arcsin(\|R_1 - R_2\|_F / (2\sqrt 2))`, degrees."""
    import torch

    f = torch.linalg.matrix_norm(R1 - R2) / (2.0 * math.sqrt(2.0))
    return torch.rad2deg(2.0 * torch.asin(f.clamp(max=1.0)))


def build_scenes(model, n: int, seed: int = 0, rotation_deg: float = 0.0) -> dict:
    """Table 2's scenes (``preset="narrow"``) and their lift; ``rotation_deg != 0``: a rotated crop of each.

    Returns a dict: ``uv [n, N, 2]`` crop pixels, ``K [n, 3, 3]`` crop intrinsics, ``d [n, N]`` root-relative depths,
    ``K_lift`` (the fixed camera of Table 2's paper protocol; for a rotated crop the crop's own ``K``, so that ARE's
    start is not rolled by the rotation and the rows isolate PLIKS), ``X`` the lifted vertices (Eq. 2 at 7 m),
    ``betas``, ``verts``, ``joints`` (GT).
    """
    import torch
    from pliks_ref.camera import backproject, crop_intrinsics, fixed_intrinsics, project
    from pliks_ref.synth import make_scenes

    s = make_scenes(model, n, seed=seed, preset="narrow")
    K = s.K_crop
    if rotation_deg:
        K = crop_intrinsics(s.K, s.bbox_center, s.bbox_size, s.crop_size, math.radians(rotation_deg))
    uv = project(s.verts, K) if rotation_deg else s.uv
    d = s.verts[..., 2] - s.joints[:, None, 0, 2]
    K_lift = K.clone() if rotation_deg else fixed_intrinsics(s.crop_size, batch=n, dtype=K.dtype).clone()
    X = backproject(torch.cat([uv, d[..., None]], -1), K_lift, ROOT_DEPTH)
    return dict(uv=uv, K=K, d=d, K_lift=K_lift, X=X, betas=s.betas, verts=s.verts, joints=s.joints)


def checkout_problem(path) -> str | None:
    """Why ``path`` cannot be compared (None: it can)."""
    if path is None:
        return "no PATH to an official checkout given"
    p = Path(path)
    for rel in (OFFICIAL_SOLVER, OFFICIAL_UTILS):
        if not (p / rel).is_file():
            return f"{p / rel} not found"
    return None


def official_commit(path) -> str:
    """The checkout's commit (``git rev-parse HEAD``), or ``"unknown"``."""
    try:
        out = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10)
        return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def float64_source(src: str) -> tuple[str, int]:
    """``src`` with every ``torch.float32`` read as ``torch.float64``, and how many were replaced."""
    return src.replace("torch.float32", "torch.float64"), src.count("torch.float32")


def remove_jitter(src: str) -> str:
    """``utils.py``'s source with ``rodrigues_smpl``'s random jitter replaced by zeros (raises if not found once)."""
    if src.count(JITTER_EXPR) != 1:
        raise RuntimeError(f"expected exactly one {JITTER_EXPR!r} in the official utils.py, found "
                           f"{src.count(JITTER_EXPR)}: the official code changed, update tools/compare_official.py")
    return src.replace(JITTER_EXPR, NO_JITTER_EXPR)


# --------------------------------------------------------------------------------------------- the official code
@contextlib.contextmanager
def _default_dtype(dtype):
    import torch

    old = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        yield
    finally:
        torch.set_default_dtype(old)


@contextlib.contextmanager
def _modules(stubs: dict):
    """Put ``stubs`` into ``sys.modules`` for the duration, restoring what was there."""
    saved = {k: sys.modules.get(k) for k in stubs}
    sys.modules.update(stubs)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def load_official(path, jitter: bool = False) -> types.SimpleNamespace:
    """The official ``PLIKS.py`` and ``utils.py`` as float64 module objects (see the module docstring).

    Returns a namespace with ``solver`` and ``utils`` (the modules) and ``n_float32`` (substitutions made).
    """
    p = Path(path)
    usrc, n_u = float64_source((p / OFFICIAL_UTILS).read_text())
    if not jitter:
        usrc = remove_jitter(usrc)
    ssrc, n_s = float64_source((p / OFFICIAL_SOLVER).read_text())
    vtk = types.ModuleType("vtk")
    vtk_util = types.ModuleType("vtk.util")
    vtk_np = types.ModuleType("vtk.util.numpy_support")
    vtk.util, vtk_util.numpy_support = vtk_util, vtk_np
    utils = types.ModuleType("pliks.utils")
    utils.__file__ = str(p / OFFICIAL_UTILS)
    pkg = types.ModuleType("pliks")
    pkg.__path__ = []
    pkg.utils = utils
    with _modules({"vtk": vtk, "vtk.util": vtk_util, "vtk.util.numpy_support": vtk_np, "pliks": pkg,
                   "pliks.utils": utils}):
        exec(compile(usrc, str(p / OFFICIAL_UTILS), "exec"), utils.__dict__)
        solver = types.ModuleType("pliks.model.PLIKS")
        solver.__file__ = str(p / OFFICIAL_SOLVER)
        exec(compile(ssrc, str(p / OFFICIAL_SOLVER), "exec"), solver.__dict__)
    return types.SimpleNamespace(solver=solver, utils=utils, n_float32=n_u + n_s)


def make_official(off, model, *, run_iters: int, lambda_factor: float, run_pliks: bool = True,
                  use_mean_shape: bool = False):
    """The official ``PLIKS`` module on ``model`` (float64), built like the official demo's full-mesh variant."""
    import torch

    f64 = torch.float64
    parents = list(model.parents)
    kintree = torch.tensor([[p if p >= 0 else -1 for p in parents], list(range(24))])
    smpl = types.SimpleNamespace(kintree_table=kintree, shapedirs=model.shapedirs.to(f64),
                                 v_template=model.v_template.to(f64), J_regressor=model.J_regressor.to(f64))
    parent = {i: parents[i] for i in range(1, 24)}
    seg = model.weights.argmax(1).cpu().numpy()
    kin_list = {k: (seg == k).nonzero()[0] for k in range(24)}
    return off.solver.PLIKS(smpl, parent, kin_list, model.v_template.to(f64), model.shapedirs.to(f64),
                            model.weights.to(f64), sparse=False, lambda_factor=lambda_factor,
                            use_mean_shape=use_mean_shape, run_iters=run_iters, run_pliks=run_pliks)


def run_official(module, sc: dict, pred_beta: torch.Tensor, chunk: int = 4):
    """The official ``forward`` on the scenes ``sc`` (``pred_beta``: ARE's shape and the prior), in chunks.

    Returns ``(pose [n, 24, 3], betas [n, nb], transl [n, 3])`` (with ``run_pliks=False``: ARE's relative rotations,
    betas = ``pred_beta``).
    """
    import torch

    n = sc["uv"].shape[0]
    poses, betas, transl = [], [], []
    with _default_dtype(torch.float64), torch.no_grad():
        for i in range(0, n, chunk):
            sl = slice(i, min(n, i + chunk))
            uv, d = sc["uv"][sl], sc["d"][sl]
            B = uv.shape[0]
            uvdw = torch.cat([uv, d[..., None], torch.ones_like(d)[..., None]], -1)
            depth = torch.full((B,), ROOT_DEPTH, dtype=torch.float64)
            trans = torch.zeros(B, 2, dtype=torch.float64)
            pose, beta, t, _ = module(uvdw, pred_beta[sl].clone(), depth, trans, embed_K(sc["K_lift"][sl]),
                                      embed_K(sc["K"][sl]))
            poses.append(pose.reshape(B, 24, 3))
            betas.append(beta)
            transl.append(t)
    return torch.cat(poses), torch.cat(betas), torch.cat(transl)


# ----------------------------------------------------------------------------------------------------- comparison
def _verts(model, pose, betas, transl):  # the posed body, no pose blend shapes
    return model(betas=betas, pose=pose, transl=transl, pose_blendshapes=False).verts


def _mm(x) -> float:  # largest of a tensor of metres, in mm
    return float(x.max()) * 1000.0


def compare(path, n: int = 8, seed: int = 0, rotation_deg: float = 30.0, keep_jitter_row: bool = True,
            lambda_factor: float = 1.0, passes=(1, 3), prior_rows: bool = True) -> dict:
    """Run the comparisons; returns ``{"rows", "commit", "n_float32", "config", "ok"}``.

    ``passes``: the PLIKS pass counts compared; ``prior_rows``: also the shape-prior setting; ``keep_jitter_row``:
    also 3 passes with the official jitter on; ``rotation_deg``: also a rotated crop (0: not).
    """
    import torch
    import pliks_ref
    from pliks_ref.are import estimate_rotations, relative_to_world
    from pliks_ref.pliks import solve
    from pliks_ref.rotations import axis_angle_to_matrix

    model = pliks_ref.BodyModel.load(dtype=torch.float64)
    off = load_official(path)
    sc = build_scenes(model, n, seed)
    zeros = torch.zeros_like(sc["betas"])
    rows = []

    def row(name, quantity, diff, target, ours_gt=float("nan"), off_gt=float("nan"), control=False):
        # control: a negative control, which must NOT agree (else the comparison could not see the difference)
        ok = None if target is None else bool(diff > target) if control else bool(diff <= target)
        rows.append(dict(comparison=name, quantity=quantity, max_diff=diff,
                         target=target if target is None or not control else f"> {target:g}",
                         ours_vs_gt_mm=ours_gt, official_vs_gt_mm=off_gt, ok=ok))

    # ARE, with the GT betas and with the template
    are_mod = make_official(off, model, run_iters=1, lambda_factor=LAMBDA_OFF, run_pliks=False)
    for label, b in (("GT betas", sc["betas"]), ("template", None)):
        pose_o, _, _ = run_official(are_mod, sc, sc["betas"] if b is not None else zeros)
        R_off = relative_to_world(axis_angle_to_matrix(pose_o), model.parents)
        R_ours = estimate_rotations(model, sc["X"], b, weighted_centroid=False)
        row(f"ARE ({label})", "rotation, deg", float(rotation_diff_deg(R_ours, R_off).max()), TARGET_ARE_DEG)

    def pliks_pair(scn, are_betas, w_beta, lam_f, iters, off_mod=None):  # (max diff mm, ours vs GT, official vs GT)
        R0 = estimate_rotations(model, scn["X"], are_betas, weighted_centroid=False)
        prior = zeros if are_betas is None else are_betas
        r = solve(model, scn["uv"], scn["K"], R0, preset="paper", iters=iters, method="cholesky", w_beta=w_beta,
                  beta_prior=prior)
        mod = off_mod or make_official(off, model, run_iters=iters, lambda_factor=lam_f)
        pose_o, beta_o, t_o = run_official(mod, scn, prior)
        v_off = _verts(model, pose_o, beta_o, t_o)
        gt = scn["verts"]
        err = lambda v: float((v - gt).norm(dim=-1).mean()) * 1000.0  # noqa: E731
        return _mm((r.verts - v_off).norm(dim=-1)), err(r.verts), err(v_off)

    settings = [("Table 2: ARE at template, no prior", None, LAMBDA_OFF)]
    if prior_rows:
        settings.append((f"prior: ARE and prior at GT betas, lambda_factor {lambda_factor:g}", sc["betas"],
                         lambda_factor))
    for name, b, lam_f in settings:
        for k in passes:
            diff, eo, ef = pliks_pair(sc, b, w_beta_from_lambda_factor(lam_f), lam_f, k)
            row(f"PLIKS {k} pass{'es' if k > 1 else ''}, {name}", "vertex, mm", diff, TARGET_PLIKS_MM, eo, ef)
        if b is not None:  # negative control of the units mapping: w_beta = lambda instead of lambda^2
            diff, eo, ef = pliks_pair(sc, b, official_lambda(lam_f), lam_f, passes[0])
            row(f"control: PLIKS {passes[0]} pass{'es' if passes[0] > 1 else ''}, {name}, w_beta = lambda "
                f"(not lambda^2)", "vertex, mm", diff, TARGET_PLIKS_MM, eo, ef, control=True)
    if keep_jitter_row:  # their random jitter, seeded (information)
        off_j = load_official(path, jitter=True)
        torch.manual_seed(0)
        diff, eo, ef = pliks_pair(sc, None, 0.0, LAMBDA_OFF, 3,
                                  make_official(off_j, model, run_iters=3, lambda_factor=LAMBDA_OFF))
        row("PLIKS 3 passes, Table 2, official jitter on (seed 0)", "vertex, mm", diff, None, eo, ef)
    if rotation_deg:
        scr = build_scenes(model, n, seed, rotation_deg)
        offd = float(scr["K"][:, 0, 1].abs().max())
        for k in passes:
            diff, eo, ef = pliks_pair(scr, None, 0.0, LAMBDA_OFF, k)
            row(f"PLIKS {k} pass{'es' if k > 1 else ''}, Table 2, crop rotated {rotation_deg:g}° "
                f"(|K01| up to {offd:.0f} px)", "vertex, mm", diff, None, eo, ef)
    ok = all(r["ok"] is not False for r in rows)
    return dict(rows=rows, commit=official_commit(path), n_float32=off.n_float32, ok=ok,
                config=dict(n=n, seed=seed, preset="narrow", passes=list(passes), rotation_deg=rotation_deg,
                            lambda_factor=lambda_factor,
                            w_beta=w_beta_from_lambda_factor(lambda_factor), lambda_off=LAMBDA_OFF,
                            root_depth=ROOT_DEPTH))


def _fmt(x) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "**no**"
    if isinstance(x, float):
        return "–" if math.isnan(x) else f"{x:.2g}" if (x != 0 and (abs(x) < 1e-2 or abs(x) >= 1e4)) else f"{x:.3g}"
    return str(x)


def markdown(result: dict) -> str:
    """The result as a markdown table."""
    cols = ["comparison", "quantity", "max_diff", "target", "ours_vs_gt_mm", "official_vs_gt_mm", "ok"]
    head = ["comparison", "quantity", "max difference", "target", "ours vs GT (mean mm)", "official vs GT (mean mm)",
            "within target"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in result["rows"]:
        lines.append("| " + " | ".join(_fmt(r[c]) for c in cols) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("path", nargs="?", default=None, help="a checkout of the official PLIKS repository")
    ap.add_argument("--n", type=int, default=8, help="scenes (default 8)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rotation-deg", type=float, default=30.0,
                    help="in-plane crop rotation of the extra rows (0: none)")
    ap.add_argument("--lambda-factor", type=float, default=1.0, help="official lambda_factor of the prior rows")
    ap.add_argument("--passes", type=int, nargs="+", default=[1, 3], help="PLIKS pass counts (default 1 3)")
    ap.add_argument("--no-prior-rows", action="store_true", help="skip the shape-prior setting")
    ap.add_argument("--no-jitter-row", action="store_true", help="skip the row with the official jitter on")
    ap.add_argument("--json", default=None, help="also write the result as JSON here")
    args = ap.parse_args(argv)
    why = checkout_problem(args.path)
    if why is not None:
        print(f"compare_official: skipped ({why})")
        return 0
    res = compare(args.path, n=args.n, seed=args.seed, rotation_deg=args.rotation_deg,
                  keep_jitter_row=not args.no_jitter_row, lambda_factor=args.lambda_factor,
                  passes=tuple(args.passes), prior_rows=not args.no_prior_rows)
    print(f"official commit: {res['commit']}; float32 -> float64 substitutions: {res['n_float32']}; "
          f"n = {args.n} scenes (narrow, seed {args.seed}); lambda_factor {args.lambda_factor:g} -> "
          f"w_beta = {res['config']['w_beta']:.6g}\n")
    print(markdown(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1, default=str))
    print("\nall targets met" if res["ok"] else "\nTARGET FAILED")
    return 0 if res["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
