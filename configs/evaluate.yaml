# labelformer evaluate labels=<dir> truth=<dir> report=<file.json>
report: reports/evaluation.json
eval:
  roi_x_m: [-125.0, 200.0]
  roi_y_m: [-50.0, 50.0]
  min_gt_points: 1
