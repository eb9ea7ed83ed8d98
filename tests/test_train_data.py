"""Data rounds (`TrainConfig.data_rounds`, `pliks_ref.learn.train_data`): which set each epoch trains on, the sets
really differ, the log records them, and a resumed run picks up the round it stopped in."""
import csv
from dataclasses import replace

import pytest
import torch

from pliks_ref.learn.train import CONFIGS, TrainConfig, train
from pliks_ref.learn.train_data import data_round, train_loader

FAST = dict(n_train=16, n_val=8, batch_size=8, epochs_pre=2, epochs_stab=0, epochs_pliks=1)


@pytest.mark.parametrize("E, R", [(1, 1), (3, 1), (3, 3), (15, 5), (14, 4), (7, 2), (10, 3)])
def test_data_round_splits_the_epochs_into_contiguous_near_equal_blocks(E, R):
    cfg = TrainConfig(name="t", epochs_pre=E, epochs_stab=0, epochs_pliks=0, data_rounds=R)
    rounds = [data_round(cfg, e) for e in range(E)]
    assert rounds == sorted(rounds) and rounds[0] == 0 and rounds[-1] == R - 1  # in order, every round used
    sizes = [rounds.count(r) for r in range(R)]
    assert max(sizes) - min(sizes) <= 1 and sum(sizes) == E
    # the same as a loop that hands out the epochs one block at a time
    naive = []
    for r in range(R):
        naive += [r] * (((r + 1) * E + R - 1) // R - (r * E + R - 1) // R)
    assert rounds == naive


def test_data_round_rejects_bad_arguments():
    cfg = TrainConfig(name="t", epochs_pre=2, epochs_stab=0, epochs_pliks=1, data_rounds=4)
    with pytest.raises(ValueError, match=r"data_rounds must be an integer in \[1, epochs = 3\]"):
        data_round(cfg, 0)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="data_rounds"):
            data_round(replace(cfg, data_rounds=bad), 0)
    with pytest.raises(ValueError, match=r"epoch must be in \[0, 3\)"):
        data_round(replace(cfg, data_rounds=3), 3)


def test_five_rounds_of_fifteen_epochs_see_each_set_three_times():
    cfg = replace(CONFIGS["small_base"], data_rounds=5, epochs_pre=14, epochs_stab=0, epochs_pliks=1)
    assert [data_round(cfg, e) for e in range(cfg.epochs)] == [r for r in range(5) for _ in range(3)]


def test_rounds_train_on_different_crops_and_are_logged(cache, tmp_path):
    cfg = replace(CONFIGS["tiny"], **FAST, data_rounds=3)
    images = [next(iter(train_loader(cfg, r)[0]))["image"] for r in range(3)]
    assert images[0].shape == (8, 3, 64, 64)
    assert not torch.equal(images[0], images[1]) and not torch.equal(images[1], images[2])
    again = next(iter(train_loader(cfg, 1)[0]))["image"]  # the same round: the same set and the same shuffle
    assert torch.equal(again, images[1])

    torch.set_num_threads(1)
    train(cfg, out_dir=tmp_path, progress=False, verbose=False, max_epochs=2)
    train(cfg, out_dir=tmp_path, progress=False, verbose=False)  # resumes in round 2
    with open(tmp_path / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["data_seed"]) for r in rows] == [cfg.data_seed + r for r in range(3)]
    assert [r["phase"] for r in rows] == ["pre", "pre", "pliks"]
    assert all(float(r["data_s"]) >= 0 and float(r["val_s"]) > 0 for r in rows)
