# issue 11, tenth session: data rounds from scratch (CONFIGS["small_v8"]). v6's network and data recipe, but the
# 15 epochs split into 5 rounds of 3 (TrainConfig.data_rounds, pliks_ref/learn/train_data.py), each round on its own
# 40,000 rendered crops (seeds 0-4: 200,000 distinct crops where v7's two steps saw 80,000), 14 ARE epochs at
# lr 2e-3 -> 2e-4 (cosine) and 1 PLIKS epoch at 1e-4 -> 1e-5, no stabilisation epoch; one run, from scratch.
# Why: E1 and D (eighth/ninth sessions) moved validation PLIKS-known by -1.9 and -1.5 mm with 40,000 unseen crops each,
# where more epochs on the same crops no longer did; v7's recipe (v6 + D) is ~3 h 2 min, on the budget's limit.
# Run on 2 quiet cores with the training sets of seeds 1 and 2 removed from the cache first, so that the log's
# data_s column times every set's rendering. Resumable: run the same command again.
python -m pliks_ref train --config small_v8 --out runs/small_v8 --no-progress
