# labelformer study --config configs/study_small.yaml: the downstream study sized for this 2-core
# machine (about 3 hours; the time of each step is in the README). 8 labelled 15 s urban snippets
# train the first-stage detector and every refiner, 24 unlabelled snippets (3x) are auto-labelled by
# each labeller, 4 held-back labelled snippets evaluate the downstream detectors, 3 seeds each.
out: out/study_small
report: reports/downstream.md
data: {preset: urban, duration_s: 15.0, labelled_train: 8, labelled_val: 4, unlabelled: 24, seed: 0}
detector: weak
first_stage_train: {max_steps: 600, epochs: 1000}
# the same training time for every refiner: LabelFormer 600 steps x ~0.9 s; Auto4D 325 size + 325
# motion steps (0.21 + 1.45 s); 3DAL 200 static + 200 dynamic steps
labellers:
  - {method: none}
  - {method: auto4d, max_steps: 650}
  - {method: 3dal, max_steps: 400}
  - {method: labelformer, max_steps: 600}
refiner_model: cpu
refiner_train: {lr: 0.0005}
downstream_train: {max_steps: 400, epochs: 1000}
seeds: [0, 1, 2]
ray: {num_cpus: 2, object_store_mb: 512}
