# labelformer refine input=<first-stage dir with track rows> output=<dir>
#   [domain=urban|highway] [refiner.method=none|labelformer|auto4d|3dal] [refiner.checkpoint=<file.pt>]
domain: urban
refiner:
  method: labelformer
  checkpoint: ""
batch_size: 16
max_frames_per_batch: 1200
threads_per_actor: 1
ray:
  num_cpus: 2
  object_store_mb: 512
  num_actors: 2
  cpus_per_actor: 0.5
