"""Ray pipelines composing labelformer_core functions. No algorithm lives here."""
