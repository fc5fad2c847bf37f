# labelformer autolabel input=<folder or URL of AV2 logs> output=<folder or URL>
#   [domain=urban|highway] [refiner.method=none|labelformer|auto4d|3dal]
#   [detector.checkpoint=<file.pt>] [refiner.checkpoint=<file.pt>] [ray.address=auto]
# Without checkpoints it uses the shipped models/detector_<domain>.pt and models/<method>_<domain>.pt.
domain: urban
detector:
  checkpoint: ""
refiner:
  method: labelformer
  checkpoint: ""
detect:       # actor pool of the detect + track + group stage (~2x the refine stage's work per snippet)
  num_actors: 2
  cpus_per_actor: 0.5
  gpus_per_actor: 0.0
  threads_per_actor: 1
refine:       # actor pool of the refine + write stage (gpus_per_actor: 1 on a GPU cluster)
  num_actors: 1
  cpus_per_actor: 0.5
  gpus_per_actor: 0.0
  threads_per_actor: 1
batch_size: 16
max_frames_per_batch: 1200
ray:
  num_cpus: 2
  object_store_mb: 512
