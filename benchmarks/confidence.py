"""How well each box's score predicts its IoU: the confidence model against the tracker's score.

    python benchmarks/confidence.py DATA [DATA ...] [--confidence models/labelformer_urban_confidence.json]
        [--detector CHECKPOINT] [--threads 2]

Per DATA (labelled logs): the first stage + LabelFormer as ``labelformer autolabel`` runs them, then
for every box its best BEV IoU with a vehicle at its timestamp, scored (a) by the confidence model,
(b) by the tracker (what ``score`` holds without one), (c) by the detection it came from (0 where
the tracker coasted). Rows: expected calibration error of each; the boxes to review, least
confident first, until 95 % of all boxes are at IoU >= 0.7, by each ranking, and the fewest any
ranking could need; then the reliability diagram of each.
"""

from __future__ import annotations

import argparse

import numpy as np

from labelformer_core.detection.infer import DetectorChoice
from labelformer_core.evaluation.metrics import calibration_bins, expected_calibration_error, review_cost
from labelformer_core.evaluation.tables import table_header, table_row
from labelformer_core.refinement.confidence import load_confidence
from workflows.train_confidence import TrainConfidenceConfig, collect_samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data", nargs="+")
    parser.add_argument("--confidence", default="models/labelformer_urban_confidence.json")
    parser.add_argument("--detector", default="")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    model = load_confidence(args.confidence)
    cfg = TrainConfidenceConfig(detector=DetectorChoice(checkpoint=args.detector), threads=args.threads)
    print(f"confidence {args.confidence}, detector {cfg.detector.path(cfg.domain)}")
    diagrams = []
    columns = ["DATA", "boxes", "at IoU >= 0.7", "ECE confidence / tracker / detector"]
    columns += ["review for 95 %: confidence / tracker / detector", "fewest possible"]
    print("\n".join(table_header(columns)))
    for data in args.data:
        samples, _ = collect_samples(cfg, (data,))
        scores = {
            "confidence": model.predict(samples.features),
            "tracker score": samples.tracker_score,
            "detector score": samples.detector_score,
        }
        ece = " / ".join(f"{expected_calibration_error(s, samples.iou):.3f}" for s in scores.values())
        cost = " / ".join(str(review_cost(s, samples.iou)) for s in scores.values())
        bad = int((samples.iou < 0.7).sum())
        fewest = max(0, int(np.ceil(bad - 0.05 * len(samples.iou) - 1e-9)))  # every review a bad box
        cells = [data, len(samples.iou), f"{(samples.iou >= 0.7).mean():.1%}", ece, cost, fewest]
        print(table_row(cells), flush=True)
        diagrams.append((data, {n: calibration_bins(s, samples.iou) for n, s in scores.items()}))
    for data, bins_of in diagrams:
        for name, bins in bins_of.items():
            print(f"\n{data}, {name}: reliability")
            print("\n".join(table_header(["mean score", "mean IoU", "boxes"])))
            for s, i, n in bins:
                print(table_row([f"{s:.2f}", f"{i:.2f}", n]))


if __name__ == "__main__":
    main()
