import math

from pliks_ref import demo


def test_demo_writes_figures_and_pliks_converges(tmp_path):
    paths, table = demo.run(out_dir=str(tmp_path))
    assert [p.name for p in paths] == ["demo_body_model.png", "demo_pliks.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
    are, p1, p2, p3 = (table[k] for k in ("ARE (7 m, GT betas)", "PLIKS, 1 pass", "PLIKS, 2 passes", "PLIKS, 3 passes"))
    assert 5 < are["mpjpe"] < 100 and math.isnan(are["mrpe"])
    assert p1["mpjpe"] < are["mpjpe"] / 3
    assert p2["mpjpe"] < 0.5 and p3["mpjpe"] < 0.01 and p3["mrpe"] < 0.01
