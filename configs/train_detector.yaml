# labelformer train-detector: the settings the shipped CPU detectors were trained with
# (models/detector_<domain>.md records the exact command). Pick the data and output per domain:
#   labelformer train-detector "train_data=[data/urban-train]" output=models/detector_urban.pt name=detector-urban
# Only what differs from the defaults lives here (`labelformer train-detector --show-config` prints them
# all): AdamW lr 2e-3, batch 2, every 2nd frame, and the augmentation recipe of
# labelformer_core/detection/augment.py (the OpenPCDet / mmdetection3d defaults) are the defaults.
train:
  max_steps: 1100
  time_budget_s: 1560
  checkpoint_every_steps: 100
