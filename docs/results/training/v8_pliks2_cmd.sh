# Is the data-rounds network's deficit its PLIKS phase? One more PLIKS epoch (lr 1e-4 -> 1e-5) on the network of
# small_v8_cmd.sh (runs/small_v8/model.pt: run that script first), on its last round's crops (data_seed 4, cached),
# nothing else: it had 1 PLIKS epoch, where the two-step recipe has 2 and a stabilisation epoch. Then
# ship_checkpoint's validation grid, against 115.2 mm for that network and 113.4 mm for step 2 at lr 5e-4.
# `--config small` here is `small_v7` at commit 70a2131. Log: v8_pliks2_log.csv. Result: 115.2 -> 114.2 mm.
python -m pliks_ref train --config small --out runs/v8_pliks2 --no-progress \
  --set init_from=runs/small_v8/model.pt --set data_seed=4 --set epochs_pre=0 --set epochs_stab=0 --set epochs_pliks=1
python tools/ship_checkpoint.py runs/v8_pliks2/model.pt /tmp/v8_pliks2_ship.pt
