# labelformer study --config configs/study_small.yaml: the downstream study sized for a 2-core machine
# (or: ray job submit --working-dir . -- python -m jobs.study --config configs/study_small.yaml).
# 8 labelled 15 s urban snippets train the first-stage detector and every refiner, 24 unlabelled
# snippets (3x) are auto-labelled by each labeller, 4 held-back labelled snippets evaluate the
# downstream detectors, 3 seeds each, beside the ceiling (the unlabelled set's own ground truth).
# It took 156.6 min on 2026-12-14, when a detector's only augmentation was the y-mirror (reports/
# downstream.md). With today's default recipe (augment.py) a detector step costs about 1 s and 300
# steps are far from converged: the labelled-only detector reaches AP@0.7 1.8 / 8.9 / 16.0 at 300 /
# 600 / 1200 steps (reports/downstream_curve.md); with the y-mirror alone 10.4 / 24.7 / 32.7 on the
# procedural set but a third of the full recipe's AP on the replay of real logs
# (reports/downstream_curve_mirror.md); the commands are in docs/results.md.
output: out/study_small
report: reports/downstream.md
data: {preset: urban, duration_s: 15.0, labelled_train: 8, labelled_val: 4, unlabelled: 24, seed: 0}
first_stage_train: {max_steps: 600, epochs: 1000}
# the same training time for every refiner, the rule of the shipped urban baselines (models/3dal_urban.md):
# per-step costs from `python benchmarks/refiner_train_step.py out/fs/urban-train-weak --steps 20 --warmup 5`,
# LabelFormer 1.51 s, Auto4D 0.12 (size) + 3.71 (motion) s, 3DAL 0.57 (static) + 5.46 (dynamic) s, so
# LabelFormer's 600 steps (906 s) buy Auto4D 236 + 236 steps and 3DAL 150 + 150 (a method's steps are
# split evenly between its stages)
labellers:
  - {method: none}
  - {method: auto4d, max_steps: 472}
  - {method: 3dal, max_steps: 300}
  - {method: labelformer, max_steps: 600}
refiner_model: cpu
refiner_train: {lr: 0.0005}
# the 15 downstream detectors (5 training sets x 3 seeds) are most of the study's time: 300 steps each
# (half the first-stage detector's 600), their AP on every 2nd validation sweep (600 -> 300 sweeps)
downstream_train: {max_steps: 300, epochs: 1000}
eval_frame_stride: 2
seeds: [0, 1, 2]
ray: {num_cpus: 2, object_store_mb: 512}
