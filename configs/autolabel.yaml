# labelformer autolabel input=<folder or URL of AV2 logs> output=<folder or URL>
#   [domain=urban|highway] [refiner.method=none|labelformer|auto4d|3dal]
#   [detector.checkpoint=<file.pt>] [refiner.checkpoint=<file.pt>] [ray.address=auto]
# Without checkpoints it uses the shipped detector_<domain>.pt and <method>_<domain>.pt.
# Only what differs from the defaults lives here (`labelformer autolabel --show-config` prints them all).
# The defaults fit a 2-core machine: 2 detect + track + group actors (that stage is ~2x the refine
# stage's work per log) and 1 refine + write actor, each 0.5 CPU and 1 thread; on a GPU cluster set
# e.g. refine.gpus_per_actor=1 detect.num_actors=16.
