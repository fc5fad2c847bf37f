# labelformer simulate: defaults for a small local run. Override any key: num_snippets=8 preset=highway
output: out/sim
preset: urban
num_snippets: 4
seed: 0
duration_s: 15.0
ray:
  num_cpus: 2
  object_store_mb: 512
  num_actors: 2
  cpus_per_actor: 0.5
