# issue 11, session 5 -> 7 (shipped as v6; since then CONFIGS["small"], so `python -m pliks_ref train --config small`
# alone runs the same): the data-volume lever at v5's capacity. v5's recipe (CONFIGS["small_v5"]) with twice the
# rendered training images at the same number of ARE steps (40,000 crops x 13 epochs = 20,000 x 26), then 1 stabilisation
# and 1 PLIKS epoch of 40,000 (2,500 steps against v5's 1,875): ~2.5 h.
# Why: continuing v5 for 6 more ARE epochs lowered its training loss 3.90 -> 3.79 while validation stayed flat
# (ARE 141-143 mm), and its training-crop pixels are 2.50 / 6.33 px (median / p90) against 2.84 / 8.98 on validation.
python -m pliks_ref train --config small --out runs/small_data40k --no-progress \
  --set n_train=40000 --set epochs_pre=13 --set epochs_pliks=1
