# labelformer train-refiner: the settings the shipped CPU LabelFormer checkpoints were trained with
# (models/labelformer_<domain>.md records the exact command). Pick the data and output per domain:
#   labelformer train-refiner "train_data=[out/tracks-urban-train]" output=models/labelformer_urban.pt name=labelformer-urban
method: labelformer
model: cpu
storage: out/ray_train
resources:
  num_workers: 1
  cpus_per_worker: 1.0
  threads: 2
train:
  epochs: 50
  batch_size: 8
  lr: 5.0e-5
  weight_decay: 1.0e-5
  warmup_steps: 100
  grad_clip: 5.0
  reg_weight: 0.1
  checkpoint_every_steps: 200
  augment:
    subsequence_prob: 0.5
    perturb: true
