"""LabelFormer auto-labelling: the library (geometry, AV2 I/O, simulator, models). Never imports ray."""

__version__ = "0.1.0"
