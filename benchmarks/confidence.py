"""How well each box's score predicts its IoU: the confidence model against the tracker's score.

    python benchmarks/confidence.py DATA [DATA ...] [--confidence models/labelformer_urban_confidence.json]
        [--detector CHECKPOINT] [--threads 2]

Per DATA (labelled logs): the first stage + LabelFormer as ``labelformer autolabel`` runs them, then
for every box its best BEV IoU with a vehicle at its timestamp, scored (a) by the confidence model,
(b) by the tracker (what ``score`` holds without one). Rows: expected calibration error; the boxes
to review, least confident first, until 95 % of all boxes are at IoU >= 0.7 (and that count's
saving over the tracker's ranking); then the reliability diagram of (a), and of (b).
"""

from __future__ import annotations

import argparse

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
    print(
        "\n".join(
            table_header(
                [
                    "DATA",
                    "boxes",
                    "at IoU >= 0.7",
                    "ECE confidence / tracker",
                    "review for 95 %: confidence / tracker",
                    "saved",
                ]
            )
        )
    )
    for data in args.data:
        samples, _ = collect_samples(cfg, (data,))
        conf = model.predict(samples.features)
        ece = [expected_calibration_error(s, samples.iou) for s in (conf, samples.tracker_score)]
        cost = [review_cost(s, samples.iou) for s in (conf, samples.tracker_score)]
        share = (samples.iou >= 0.7).mean()
        cells = [
            data,
            len(samples.iou),
            f"{share:.1%}",
            f"{ece[0]:.3f} / {ece[1]:.3f}",
            f"{cost[0]} / {cost[1]}",
        ]
        print(table_row([*cells, f"{1 - cost[0] / max(cost[1], 1):.0%}"]), flush=True)
        diagrams.append(
            (data, calibration_bins(conf, samples.iou), calibration_bins(samples.tracker_score, samples.iou))
        )
    for data, conf_bins, tracker_bins in diagrams:
        for name, bins in (("confidence", conf_bins), ("tracker score", tracker_bins)):
            print(f"\n{data}, {name}: reliability")
            print("\n".join(table_header(["mean score", "mean IoU", "boxes"])))
            for s, i, n in bins:
                print(table_row([f"{s:.2f}", f"{i:.2f}", n]))


if __name__ == "__main__":
    main()
