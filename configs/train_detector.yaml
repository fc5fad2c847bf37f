# labelformer train-detector: the settings the shipped CPU detectors were trained with
# (models/detector_<domain>.md records the exact command). Pick the data and output per domain:
#   labelformer train-detector "train_data=[data/urban-train]" output=models/detector_urban.pt name=detector-urban
storage: out/ray_train
resources:
  num_workers: 1
  cpus_per_worker: 1.0
  threads: 2
train:
  max_steps: 1100
  time_budget_s: 1560
  batch_size: 2
  lr: 0.002
  weight_decay: 0.01
  warmup_steps: 50
  frame_stride: 2
  checkpoint_every_steps: 100
  augment:  # labelformer_core/detection/augment.py: the OpenPCDet / mmdetection3d recipe
    rotation_deg: 180.0
    scale: [0.95, 1.05]
    flip_x_prob: 0.5
    flip_y_prob: 0.5
    translation_std_m: [0.2, 0.2, 0.2]
    paste_max_objects: 15
    paste_occlusion: true
    point_dropout: [0.0, 0.15]
    beam_dropout_prob: 0.3
    context_dropout_prob: 0.15
    no_context_prob: 0.1
    intensity_gain: [0.4, 1.6]
