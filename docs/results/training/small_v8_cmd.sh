# Data rounds from scratch (`small_v8` at commit 70a2131; TrainConfig.data_rounds, pliks_ref/learn/train_data.py).
# small_base's network and data recipe, but the 15 epochs split into 5 rounds of 3, each round on its own 40,000
# rendered crops (seeds 0-4: 200,000 distinct crops, where the two-step recipe sees 80,000), 14 ARE epochs at
# lr 2e-3 -> 2e-4 (cosine) and 1 PLIKS epoch at 1e-4 -> 1e-5, no stabilisation epoch; one run, from scratch.
# Why: 40,000 unseen crops moved validation PLIKS-known by -1.9 and -1.5 mm in two fine-tunes (ft_fresh_cmd.sh,
# ft_e_cmd.sh) where more epochs on the same crops no longer did, and the two-step recipe is ~3 h.
# Run on 2 quiet cores with the training sets of seeds 1 and 2 removed from the cache first, so that the log's
# data_s column times every set's rendering. Resumable: run the same command again. Log: small_v8_log.csv.
python -m pliks_ref train --config small_v8 --out runs/small_v8 --no-progress
