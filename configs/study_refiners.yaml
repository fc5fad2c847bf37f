# labelformer study-refiners: init / Auto4D / 3DAL / LabelFormer on each domain x first stage
# (the shipped checkpoints models/<method>_<domain>.pt). The validation first stages come from
#   labelformer first-stage input=data/<domain>-val output=out/fs/<domain>-val-<detector> detector.checkpoint=... track_rows=true
settings:
  - {domain: urban, first_stage: weak, val_tracks: out/fs/urban-val-weak, truth: data/urban-val}
  - {domain: urban, first_stage: strong, val_tracks: out/fs/urban-val-strong, truth: data/urban-val}
  - {domain: highway, first_stage: weak, val_tracks: out/fs/highway-val-weak, truth: data/highway-val}
  - {domain: highway, first_stage: strong, val_tracks: out/fs/highway-val-strong, truth: data/highway-val}
methods: [none, auto4d, 3dal, labelformer]
output: out/study_refiners
report: reports/refiners.md
timing_tracks: 40
timing_threads: 2
