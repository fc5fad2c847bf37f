"""The first-stage detector: the multi-frame PointPillars model and its config (``pointpillars.py``),
its inputs, targets and loss (``inputs.py``), training augmentations (``augment.py``), the training
loop (``train.py``) and inference over a log (``infer.py``)."""
