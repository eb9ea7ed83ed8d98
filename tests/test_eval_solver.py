"""The PLIKS solver choice at evaluation: the checkpoint's pinned solver, run_eval / predict / the eval command."""
import pytest

from pliks_ref.learn import evaluate as E


def test_inference_solver_defaults_to_dlt():
    assert E.inference_solver({"config": {"w_beta": 10.0}}) == "dlt"
    assert E.inference_solver({"config": {}, "inference": None}) == "dlt"
    assert E.inference_solver({"config": {}, "inference": {"w_beta": 30.0}}) == "dlt"
    assert E.inference_solver({"config": {}, "inference": {"solver": "robust"}}) == "robust"


def test_shipped_checkpoint_pins_no_solver():
    import torch

    from pliks_ref.demo.network import CHECKPOINT_PATH
    ckpt = torch.load(CHECKPOINT_PATH, map_location="cpu", weights_only=True)
    assert E.inference_solver(ckpt) == "dlt"


def test_predict_rejects_a_bad_solver():
    with pytest.raises(ValueError, match="solver"):
        E.predict(None, None, {}, 128, solver="lm")


@pytest.mark.parametrize("pinned, given, want", [(None, None, "dlt"), ("robust", None, "robust"),
                                                 ("robust", "dlt", "dlt"), (None, "robust", "robust")])
def test_run_eval_threads_the_solver(monkeypatch, pinned, given, want):
    inf = {"w_beta": 30.0} if pinned is None else {"w_beta": 30.0, "solver": pinned}
    seen = {}

    class Net:
        vertex_ids = None

    monkeypatch.setattr(E, "load_checkpoint", lambda path: (Net(), None, {"config": {"image_size": 64, "name": "t",
                                                                                    "w_beta": 10.0}, "inference": inf}))
    monkeypatch.setattr(E, "heldout_loader", lambda *a, **k: [])

    def fake_evaluate(*a, **k):
        seen.update(k)
        return {}

    monkeypatch.setattr(E, "evaluate", fake_evaluate)
    res = E.run_eval("x.pt", "wide", 4, 1, progress=False, solver=given)
    assert seen["solver"] == want and res["solver"] == want


def test_eval_command_solver_option(monkeypatch, capsys):
    from pliks_ref import __main__ as M
    from pliks_ref.demo.network import CHECKPOINT_PATH

    with pytest.raises(SystemExit) as ex:
        M.main(["eval", "--ckpt", str(CHECKPOINT_PATH), "--solver", "newton"])
    assert ex.value.code == 2 and "--solver" in capsys.readouterr().err
    seen = {}
    monkeypatch.setattr(E, "run_eval", lambda *a, **k: seen.update(k) or {"modes": {}})
    assert M.main(["eval", "--ckpt", str(CHECKPOINT_PATH), "--solver", "robust", "--n", "4"]) == 0
    assert seen["solver"] == "robust"
    assert M.main(["eval", "--ckpt", str(CHECKPOINT_PATH), "--n", "4"]) == 0
    assert seen["solver"] is None  # run_eval then takes the checkpoint's pinned solver
