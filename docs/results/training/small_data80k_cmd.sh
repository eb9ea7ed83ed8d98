# Data volume again, from scratch: 80,000 rendered crops x 7 ARE epochs (17,500 steps; small_base: 40,000 x 13 =
# 16,250), then small_base's stabilisation + PLIKS epochs on its 40,000-crop set (a second run from the first's
# weights, so the float64-solver phases cost what small_base's do): ~12 min render + 7 x ~990 s + ~1,660 s = ~2 h 35 min
# on 2 quiet cores. Both steps resume from their last.pt: run this script again.
# `--config small` here is `small_v6` at commit 70a2131. Not measured: no run of it completed, and it has no log.
set -e
python -m pliks_ref train --config small --out runs/small_data80k_pre --no-progress \
  --set n_train=80000 --set epochs_pre=7 --set epochs_stab=0 --set epochs_pliks=0
python -m pliks_ref train --config small --out runs/small_data80k --no-progress \
  --set init_from=runs/small_data80k_pre/model.pt --set epochs_pre=0
