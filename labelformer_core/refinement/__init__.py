"""Second-stage trajectory refiners: LabelFormer (and, later, the Auto4D and 3DAL baselines)."""
