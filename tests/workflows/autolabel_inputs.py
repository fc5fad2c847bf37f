"""What the autolabel tests share: simulated raw snippets, a tiny LabelFormer checkpoint, the config."""

from pathlib import Path

import torch

from labelformer_core.detection.infer import DetectorChoice
from labelformer_core.refinement.labelformer import LabelFormer
from labelformer_core.refinement.methods import model_config_dict
from labelformer_core.refinement.refine import RefinerChoice
from labelformer_core.sim import simulate_snippet
from tests.labelformer_core.refinement.test_labelformer import TINY
from workflows.autolabel import AutolabelConfig

DETECTOR = Path(__file__).resolve().parents[2] / "models" / "detector_urban.pt"


def simulated_inputs(root: Path, log_ids: tuple[str, ...], first_seed: int) -> tuple[Path, Path]:
    """1 s snippets ``log_ids`` under ``root`` (seeds from ``first_seed``) and a tiny refiner beside it."""
    for k, log_id in enumerate(log_ids):
        simulate_snippet(str(root), log_id, first_seed + k, duration_s=1.0)
    torch.manual_seed(0)
    model = LabelFormer(TINY)
    refiner = root.parent / "tiny_lf.pt"
    torch.save({"model": model.state_dict(), "config": model_config_dict(model)}, refiner)
    return root, refiner


def tiny_config(root, refiner, out) -> AutolabelConfig:
    return AutolabelConfig(
        input=str(root),
        output=str(out),
        detector=DetectorChoice(checkpoint=str(DETECTOR)),
        refiner=RefinerChoice(checkpoint=str(refiner)),
    )
