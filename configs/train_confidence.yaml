# labelformer train-confidence: the per-box confidence (predicted IoU) of one detector + tracker +
# refiner, fitted on labelled logs the validation does not hold. The shipped urban model:
#   labelformer train-confidence "train_data=[DATA]" output=models/labelformer_urban_confidence.json
# (models/labelformer_urban_confidence.md records the data). Every other setting is the default
# (`labelformer train-confidence --show-config`): the shipped urban detector and LabelFormer, the
# default tracker, the boxes scored by the tracker ("refiner.confidence" does not apply here).
domain: urban
threads: 2
