# issue 11, session 5: the "longer training" lever at v5's capacity (not a shippable recipe: v5's ~2.4 h + ~55 min > 3 h).
# v5's network (runs/small_w24/model.pt) trained on: 6 more ARE epochs at 5e-4 -> 5e-5 (cosine), 1 stabilisation, 2 PLIKS.
python -m pliks_ref train --config small --out runs/small_v5_more --no-progress \
  --set init_from=runs/small_w24/model.pt --set epochs_pre=6 --set lr_pre=5e-4
