"""Second-stage trajectory refiners: LabelFormer (``labelformer.py``, its point encoder in
``point_encoder.py``) and the baselines Auto4D (``auto4d.py``) and 3DAL (``threedal.py``); padded track
batches (``batch.py``), training augmentations (``augment.py``), the staged training loop
(``train.py``), the refiners by name (``methods.py``) and the batched ``refine`` API
(``refine.py``)."""
