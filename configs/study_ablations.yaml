# labelformer study-ablations: the paper's ablations (Table 3, supp. Tables 6-7), every row the same
# short schedule (M9-seed1 retrains the full model with another seed: the noise floor; VEL adds the
# track's velocity to the full model, as the cpu config has it). A rerun reuses
# the rows already finished with the same settings. Point it at the training track rows, the validation first stage and its logs:
#   labelformer study-ablations "train_data=[out/fs/highway-train-weak]" val_tracks=out/fs/highway-val-weak truth=data/highway-val
model: cpu
rows: [M1, M2, M3, M4, M5, M6, M7, M8, M9, M9-seed1, MLP1, MLP3, MLP6, ABS, VEL]
output: out/ablations
report: reports/ablations.md
train:
  max_steps: 200
  batch_size: 8
  lr: 5.0e-4
  warmup_steps: 20
resources:
  num_workers: 1
  cpus_per_worker: 1.0
  threads: 2
