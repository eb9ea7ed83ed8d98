# small_base (`small_v6` at commit 70a2131): the data-volume lever at the capacity of small_w24_cmd.sh's network.
# That recipe (`small_v5` at 70a2131) with twice the rendered training crops at the same number of ARE steps
# (40,000 crops x 13 epochs = 20,000 x 26), then 1 stabilisation and 1 PLIKS epoch of 40,000 (2,500 steps against
# 1,875): ~2 h 25 min on 2 quiet cores. `--config small` here is `small_v5` at commit 70a2131.
# Why: 6 more ARE epochs on the 20,000-crop network lowered its training loss 3.90 -> 3.79 while validation stayed flat
# (ARE 141-143 mm), and its training-crop pixels are 2.50 / 6.33 px (median / p90) against 2.84 / 8.98 on validation.
# Log: small_data40k_log.csv.
python -m pliks_ref train --config small --out runs/small_data40k --no-progress \
  --set n_train=40000 --set epochs_pre=13 --set epochs_pliks=1
