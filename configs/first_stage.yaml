# labelformer first-stage input=<dir> output=<dir> [detector=models/detector_highway.pt]
detector: models/detector_urban.pt
threads_per_actor: 1
track_rows: false  # true: also write <output>/<log_id>/track_rows.feather (the refiner's input)
tracker:
  nms_iou: 0.1
  tracklet_nms_iou: 0.1
  score_threshold: 0.3
  match_distance_m: 5.0
  decay: 0.9
  min_score: 0.1
ray:
  num_cpus: 2
  object_store_mb: 512
  num_actors: 2
  cpus_per_actor: 0.5
