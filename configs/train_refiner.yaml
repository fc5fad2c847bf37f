# labelformer train-refiner: the settings the shipped CPU LabelFormer checkpoints were trained with
# (models/labelformer_<domain>.md records the exact command). Pick the data and output per domain:
#   labelformer train-refiner "train_data=[out/tracks-urban-train]" output=models/labelformer_urban.pt name=labelformer-urban
# Every setting is the default (`labelformer train-refiner --show-config` prints them all): LabelFormer,
# the `cpu` config (its box encoder also sees the track's velocity over 2, 5, 10 and 20 frames:
# `ablation.motion_frames`, `[]` for the paper's box parameters alone), AdamW lr 5e-5, batch 8, 100 warm-up steps, 50 epochs, sub-sequences and box
# perturbation; `method=auto4d` / `method=3dal` for the baselines.
