"""Training runs that cannot lose their results: finished runs left alone, inputs checked before any work, atomic
outputs consistent after a failure, one trainer per folder, damaged checkpoints refused with one clear error."""
import csv
import errno
import os
import subprocess
import sys

import pytest
import torch

from pliks_ref.__main__ import main
from pliks_ref.learn import train as train_mod
from pliks_ref.learn.train import parse_overrides, train

# about a second a run once the 8 + 8 crops are cached: 64 px, one step per epoch
MICRO = dict(n_train=8, n_val=8, batch_size=8, epochs_pre=3, epochs_stab=0, epochs_pliks=0)
SETS = [f"--set={k}={v}" for k, v in MICRO.items()]


@pytest.fixture(autouse=True)
def one_thread(cache, monkeypatch):
    torch.set_num_threads(1)
    monkeypatch.setattr(train_mod, "_workers", lambda world: 1)  # 16 crops: no worker processes to start


def _epochs(out):
    with open(out / "log.csv", newline="") as f:
        return [int(r["epoch"]) for r in csv.DictReader(f)]


def _files(out):
    return {p: (out / p).read_bytes() for p in ("model.pt", "last.pt", "log.csv")}


def test_rerun_of_a_finished_run_leaves_it_alone(tmp_path, capsys):
    """A second `train` into a finished run's folder reports it in one line and changes no byte; --force redoes it."""
    out = tmp_path / "run"
    argv = ["train", "--config", "tiny", "--out", str(out), "--no-progress", *SETS]
    assert main(argv) == 0
    before = _files(out)
    assert torch.load(out / "model.pt", weights_only=True)["metrics"]["known"]["n"] == 8
    capsys.readouterr()
    assert main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and str(out) in lines[0] and "finished" in lines[0] and "MPJPE" in lines[0], lines
    assert _files(out) == before
    assert main(argv + ["--force"]) == 0
    assert _epochs(out) == [1, 2, 3]
    assert torch.load(out / "model.pt", weights_only=True)["metrics"]["known"]["n"] == 8


@pytest.mark.parametrize("extra, field", [
    (["--set", "lr_schedule=bogus"], "lr_schedule"), (["--set", "epochs_pre=abc"], "epochs_pre"),
    (["--n-train", "-5"], "n_train"), (["--set", "batch_size=0"], "batch_size"), (["--set", "flip=2"], "flip"),
    (["--set", "val_set=bogus"], "val_set"), (["--set", "n_train=4"], "batch_size"),
])
def test_bad_config_is_refused_before_rendering(extra, field, tmp_path, monkeypatch, capsys):
    """Each bad field: exit 2 with one line naming it, nothing rendered, nothing written."""
    import pliks_ref.learn.data as data

    def no_render(*a, **k):
        raise AssertionError("rendered before the config was checked")

    monkeypatch.setattr(data, "generate", no_render)
    out = tmp_path / "run"
    sets = [s for s in SETS if not s.startswith("--set=n_train")]  # --set would override --n-train
    sets += [] if "n_train" in " ".join(extra) else ["--n-train", "8"]
    assert main(["train", "--out", str(out), "--no-progress", *sets, *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and field in err[0], err
    assert not (out / "model.pt").exists()


def test_bad_input_is_one_line_and_debug_keeps_the_traceback(tmp_path):
    """The CLI process: one stderr line, exit 2, an empty dataset cache; --debug shows the traceback."""
    env = dict(os.environ, PLIKS_CACHE=str(tmp_path / "cache"), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "pliks_ref", "train", "--out", str(tmp_path / "run"), "--set", "lr_schedule=bogus"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        "error: lr_schedule must be one of ['constant', 'cosine'], got 'bogus'"], r.stderr
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("*"))
    with pytest.raises(ValueError, match="lr_schedule"):
        main(["train", "--debug", "--out", str(tmp_path / "run"), "--set", "lr_schedule=bogus"])


def test_overrides_and_max_epochs_are_checked(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"flip must be a finite number in \[0, 1\]"):
        parse_overrides(["flip=2"])
    with pytest.raises(TypeError, match="epochs_pre must be an int >= 0"):
        parse_overrides(["epochs_pre=abc"])
    with pytest.raises(ValueError, match="max_epochs must be an int >= 1"):
        train("tiny", out_dir=tmp_path, progress=False, max_epochs=0, **MICRO)
    with pytest.raises(SystemExit) as e:
        main(["train", "--out", str(tmp_path), "--max-epochs", "-3"])
    assert e.value.code == 2 and "--max-epochs must be >= 1" in capsys.readouterr().err
    assert not (tmp_path / "model.pt").exists()


def _failing(real, when):
    """``real`` (a writer), raising ``OSError(ENOSPC)`` after writing part of its output while ``when(args)``."""
    def writer(*args, **kw):
        if when(args):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(*args, **kw)
    return writer


def test_full_disk_while_the_log_is_written_keeps_log_and_checkpoint_consistent(tmp_path, monkeypatch):
    """ENOSPC half-way through rewriting log.csv at epoch 3 leaves a whole log; resume then logs 1, 2, 3 once each."""
    real = csv.DictWriter.writerows

    def half_then_enospc(self, rows):
        rows = list(rows)
        if len(rows) >= 3:
            real(self, rows[:1])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, rows)

    monkeypatch.setattr(csv.DictWriter, "writerows", half_then_enospc)
    with pytest.raises(OSError):
        train("tiny", out_dir=tmp_path, progress=False, **MICRO)
    assert _epochs(tmp_path) == [1, 2]  # the log as it was before the failed write, whole
    monkeypatch.undo()
    train("tiny", out_dir=tmp_path, progress=False, **MICRO)
    assert _epochs(tmp_path) == [1, 2, 3]
    assert not list(tmp_path.glob(".*.tmp"))


def test_failed_save_of_last_pt_then_resume_logs_each_epoch_once(tmp_path, monkeypatch):
    save = torch.save
    monkeypatch.setattr(torch, "save", _failing(save, lambda a: "optimizer" in a[0] and a[0]["epoch"] == 2))
    with pytest.raises(OSError):
        train("tiny", out_dir=tmp_path, progress=False, **MICRO)
    monkeypatch.undo()
    assert torch.load(tmp_path / "last.pt", weights_only=True)["epoch"] == 1
    train("tiny", out_dir=tmp_path, progress=False, **MICRO)
    assert _epochs(tmp_path) == [1, 2, 3]


def test_interrupted_save_keeps_the_previous_model(tmp_path, monkeypatch):
    """A torch.save of model.pt that dies half-way (ENOSPC) leaves the previous model.pt byte-identical."""
    train("tiny", out_dir=tmp_path, progress=False, **MICRO)
    before = (tmp_path / "model.pt").read_bytes()
    save = torch.save

    def half_then_enospc(obj, f, *a, **k):
        if isinstance(obj, dict) and "world_size" in obj:
            fh = open(f, "wb") if isinstance(f, (str, os.PathLike)) else f
            fh.write(before[:1000])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", half_then_enospc)
    with pytest.raises(OSError):
        train("tiny", out_dir=tmp_path, progress=False, force=True, **MICRO)
    assert (tmp_path / "model.pt").read_bytes() == before


HOLDER = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
os.write(fd, str(os.getpid()).encode())
print("locked", flush=True)
time.sleep(60)
"""


def test_second_trainer_on_one_folder_fails_at_once(tmp_path, capsys):
    """While another process holds the folder, `train` exits 2 naming the folder and its PID; after that process is
    killed (-9), training proceeds."""
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(tmp_path / ".run.lock")], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        argv = ["train", "--config", "tiny", "--out", str(tmp_path), "--no-progress", *SETS]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert str(tmp_path) in err and f"PID {holder.pid}" in err, err
        assert not (tmp_path / "log.csv").exists()
    finally:
        holder.kill()
        holder.wait()
    assert main(argv) == 0 and _epochs(tmp_path) == [1, 2, 3]


def _damage(path, how):
    ck = torch.load(path, weights_only=True)
    if how == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
        return
    if how == "no config":
        del ck["config"]
    elif how == "no param_groups":
        del ck["optimizer"]["param_groups"]
    elif how == "network not a dict":
        ck["network"] = [1, 2]
    elif how == "nan weights":
        ck["network"] = {k: (torch.full_like(v, float("nan")) if v.is_floating_point() else v)
                         for k, v in ck["network"].items()}
    torch.save(ck, path)


@pytest.mark.parametrize("how", ["truncated", "no config", "no param_groups", "network not a dict", "nan weights"])
def test_damaged_last_pt_is_one_clear_error(how, tmp_path, capsys):
    argv = ["train", "--config", "tiny", "--out", str(tmp_path), "--no-progress", *SETS, "--max-epochs", "1"]
    assert main(argv) == 0
    _damage(tmp_path / "last.pt", how)
    capsys.readouterr()
    assert main(argv[:-1] + ["2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path / "last.pt") in err[0] and "use --no-resume to start afresh" in err[0], err


def test_non_finite_model_is_refused_on_load(tmp_path):
    from pliks_ref.learn.evaluate import load_checkpoint

    train("tiny", out_dir=tmp_path, progress=False, **MICRO)
    _damage(tmp_path / "model.pt", "nan weights")
    with pytest.raises(ValueError, match=r"model.pt: non-finite \(NaN or inf\) network weights"):
        load_checkpoint(tmp_path / "model.pt")


def test_atomic_write_leaves_old_file_and_no_temporary(tmp_path, monkeypatch):
    from pliks_ref.learn import runfiles

    p = tmp_path / "x.json"
    runfiles.atomic_write_text(p, "old")
    monkeypatch.setattr(os, "fsync", _failing(os.fsync, lambda a: True))
    with pytest.raises(OSError):
        runfiles.atomic_write_text(p, "new")
    assert p.read_text() == "old" and [q.name for q in tmp_path.iterdir()] == ["x.json"]


def test_generate_and_train_refuse_a_folder_of_unrelated_files(tmp_path, monkeypatch, capsys):
    """``generate`` and ``train`` pointed at a folder holding someone else's files: refused before any rendering,
    every file still there, byte for byte (``train`` would otherwise write model.pt / log.csv into it)."""
    import pliks_ref.learn.data as data
    import pliks_ref.learn.data.dataset as dataset
    from pliks_ref.learn.data import OutDirError, generate
    from pliks_ref.learn.runfiles import RunFolderError

    def no_render(*a, **k):
        raise AssertionError("rendered into a folder of unrelated files")

    folder = tmp_path / "thesis"
    (folder / "sub").mkdir(parents=True)
    files = {folder / "important.txt": b"do not lose me\n", folder / "sub" / "thesis.tex": b"\\section{}\n",
             folder / "model.pt": b"another tool's model"}
    for p, b in files.items():
        p.write_bytes(b)
    monkeypatch.setattr(dataset, "_render_into", no_render)
    with pytest.raises(OutDirError, match="thesis"):
        generate(out_dir=folder, n=2, size=32, progress=False)
    monkeypatch.setattr(data, "generate", no_render)
    with pytest.raises(RunFolderError, match="thesis"):
        train("tiny", out_dir=folder, progress=False, verbose=False, n_train=16)
    assert main(["train", "--out", str(folder), "--no-progress", "--n-train", "16"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds files a training run did not write" in err[0], err
    assert {p: p.read_bytes() for p in files} == files
    assert sorted(p.name for p in folder.rglob("*")) == ["important.txt", "model.pt", "sub", "thesis.tex"]
    ours = tmp_path / "run"  # an empty folder, and a run's own folder, are fine
    ours.mkdir()
    train_mod.check_run_folder(ours)
    (ours / "log.csv").write_text("epoch\n")
    train_mod.check_run_folder(ours)
