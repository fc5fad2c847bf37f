"""The README's "Auto-label your own AV2 data" commands, as a user runs them, on AV2-layout folders:
train the detector on labelled logs, run the first stage for training rows, train the refiner, and
auto-label unlabelled logs with both checkpoints (small step counts; the detector fine-tuned from the
shipped one, as the README offers, so that two steps leave a detector that finds the vehicles)."""

import pyarrow.parquet as pq
import pytest

from jobs.cli import main
from labelformer_core.assets import shipped_models_dir
from labelformer_core.io.av2 import AV2Log
from labelformer_core.sim import simulate_snippet


@pytest.mark.slow
def test_the_readme_commands_chain_on_av2_folders(local_ray, tmp_path):
    labelled, unlabelled, out = tmp_path / "labelled-train", tmp_path / "unlabelled", tmp_path / "out"
    simulate_snippet(str(labelled), "log-a", 3, duration_s=1.0)
    simulate_snippet(str(unlabelled), "log-b", 4, duration_s=1.0)
    (unlabelled / "log-b" / "annotations.feather").unlink()  # a raw log: sweeps and poses only
    detector, refiner = out / "models" / "detector.pt", out / "models" / "labelformer.pt"
    steps = ["train.max_steps=2", "train.warmup_steps=1", "train.batch_size=1", f"storage={out / 'runs'}"]
    assert (
        main(
            ["train-detector", f"train_data=[{labelled}]", f"output={detector}", "name=my-detector", *steps]
            + [f"detector.checkpoint={shipped_models_dir() / 'detector_urban.pt'}", "train.lr=1e-5"]
        )
        == 0
    )
    assert (
        main(
            [
                "first-stage",
                f"input={labelled}",
                f"output={out / 'tracks-train'}",
                f"detector.checkpoint={detector}",
                "track_rows=true",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "train-refiner",
                f"train_data=[{out / 'tracks-train'}]",
                f"output={refiner}",
                "name=my-labelformer",
                *steps,
            ]
        )
        == 0
    )
    labels = out / "autolabels"
    code = main(
        [
            "autolabel",
            f"input={unlabelled}",
            f"output={labels}",
            f"detector.checkpoint={detector}",
            f"refiner.checkpoint={refiner}",
        ]
    )
    assert code == 0 and (labels / "_SUCCESS").is_file()
    (row,) = pq.read_table(labels / "manifest.parquet").to_pylist()
    assert row["log_id"] == "log-b" and row["status"] == "ok"
    AV2Log.open(str(labels), "log-b").annotations()  # a readable AV2 annotations file
