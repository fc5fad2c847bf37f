# labelformer study: the downstream study (paper Table 4) at the paper's scale, for a cluster:
#   ray job submit --working-dir . -- python -m jobs.study ray.address=auto
# 150 labelled snippets train the first-stage detector and every refiner; 500 unlabelled snippets are
# auto-labelled by each labeller; 50 held-back labelled snippets evaluate every downstream detector.
# On this 2-core machine use configs/study_small.yaml.
output: out/study
report: reports/downstream.md
data: {preset: urban, duration_s: 15.0, labelled_train: 150, labelled_val: 50, unlabelled: 500, seed: 0}
first_stage_train: {max_steps: 20000, epochs: 1000}
# the same training time for every refiner (per-step costs: python benchmarks/refiner_train_step.py)
labellers:
  - {method: none}
  - {method: auto4d, max_steps: 16000}
  - {method: 3dal, max_steps: 10000}
  - {method: labelformer, max_steps: 15000}
refiner_model: cpu  # paper: the exact model (with use_gpu: true)
refiner_train: {lr: 0.0005}
downstream_train: {max_steps: 30000, epochs: 1000}
# the learning curve: labelled-only detectors on these shorter schedules (is 30000 converged?); the
# ground-truth ceiling row is on by default (truth_row); add data.replay_from=<labelled AV2 logs> to
# evaluate every downstream detector on the simulator's replay of them too
curve_steps: [7500, 15000]
seeds: [0, 1, 2]
resources: {num_workers: 4, use_gpu: false, cpus_per_worker: 4, threads: 4}  # Ray Train workers per training step
ray: {num_cpus: 2, object_store_mb: 512}
