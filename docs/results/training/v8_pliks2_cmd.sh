# issue 11, eleventh session: is v8's deficit against v7 the PLIKS phase? One more PLIKS epoch (lr 1e-4 -> 1e-5) on
# v8's network, on its last round's crops (data_seed 4, cached), nothing else: v8 had 1 PLIKS epoch, v7 had 2 and a
# stabilisation epoch. Then ship_checkpoint's validation grid, against v8's 115.2 mm and v7's 113.4 mm.
python -m pliks_ref train --config small --out runs/v8_pliks2 --no-progress \
  --set init_from=runs/small_v8/model.pt --set data_seed=4 --set epochs_pre=0 --set epochs_stab=0 --set epochs_pliks=1
python tools/ship_checkpoint.py runs/v8_pliks2/model.pt /tmp/v8_pliks2_ship.pt
