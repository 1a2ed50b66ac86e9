"""OAK-D transfer of a finished nested run of ``eval_classifier_selection.py`` (session 11).

Each fold of the run is refitted at the hyper-parameters it chose (the run's JSON,
``per_sequence``: C, gamma, extra weight; the training side rebuilt as the run built it: every
``train_stride``-th real row of the other sequences plus the ``--also-train`` rows, sources
balanced), and its held-out real sequence is classified twice: as the run did (the real sensor;
this reproduces the run's figure, a check that the refit is the run's model) and seen through
the OAK-D's disparity model (:func:`~assistant.commands.classifier.requantised_copies`:
fx B of oakd-helmet, 1/8 px steps, 0.1 px noise) with the pipeline's features (knee block on).
The second figure says how real stair geometry fares under the pipeline's quantised depth. The
real set's camera (rows, pitch, intrinsics) is not the OAK-D's, so it is a diagnostic, not the
issue's figure. Runs made with ``--augment-*`` or a sensor column are not supported (their
JSON already holds ``oakd_transfer``).

Usage::

    nice -n 5 .venv/bin/python benchmarks/eval_classifier_transfer.py RUN.json \\
        --also-train DIR [--also-train DIR ...] --json OUT.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from assistant.commands.classifier import (
    NAMES,
    featurize,
    load_profile_dir,
    requantised_copies,
)
from assistant.detect.classifier import StairClassifier, confusion_matrix, report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="JSON of an eval_classifier_selection.py run")
    ap.add_argument("--also-train", type=Path, action="append", required=True,
                    help="the run's --also-train directories, in its order")
    ap.add_argument("--data", type=Path, default=None, help="real profiles (default: the run's)")
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    run = json.loads(args.run.read_text())
    if run.get("augment_smoothed") or run.get("augment_quantised") or run.get("sensor_columns"):
        raise SystemExit(f"{args.run}: made with augmentation or a sensor column; its JSON "
                         "already has oakd_transfer")
    kinds = run["kinds"]
    stride = int(run["train_stride"])
    es = int(run.get("extra_stride", stride))
    seqs = load_profile_dir(args.data or Path(run["data_dir"]))
    extras = []
    for d in args.also_train:
        extras += [(n, x[::es], y[::es]) for n, x, y in load_profile_dir(d)]
    feats = {}
    for k in kinds:
        f, y, g = featurize(seqs, k, "real")
        fq = featurize(requantised_copies(seqs), k, "pipeline")[0]
        fe, ye, _ = featurize(extras, k, "pipeline")
        feats[k] = (f, fq, fe)
    keep = np.zeros(len(y), bool)
    for gi in np.unique(g):
        keep[np.flatnonzero(g == gi)[::stride]] = True
    pred_q, pred_r = np.full(len(y), -1), np.full(len(y), -1)
    per = []
    for held, fold in zip(np.unique(g), run["per_sequence"], strict=True):
        f, fq, fe = feats[fold["chosen_kind"]]
        tr, te = (g != held) & keep, g == held
        src = np.r_[np.zeros(int(tr.sum()), int), np.ones(len(ye), int)]
        tot = np.bincount(src).astype(float)
        w = (tot.max() / tot)[src] * np.where(src == 1, fold["extra_weight"], 1.0)
        clf = StairClassifier.fit(np.vstack([f[tr], fe]), np.r_[y[tr], ye], C=fold["C"],
                                  gamma=fold["gamma"], feature_kind=fold["chosen_kind"],
                                  sample_weight=w)
        pred_q[te] = np.argmax(clf.decision_function(fq[te]), axis=1)
        pred_r[te] = np.argmax(clf.decision_function(f[te]), axis=1)
        per.append({"file": fold["file"], "real": float(np.mean(pred_r[te] == y[te])),
                    "real_in_run": fold["accuracy"],
                    "oakd": float(np.mean(pred_q[te] == y[te]))})
        print(f"{fold['file']:>16}: real {per[-1]['real']:.3f} (run {fold['accuracy']:.3f}) "
              f"oakd {per[-1]['oakd']:.3f}", flush=True)
    rep = {"run": str(args.run), "oakd_transfer": report(confusion_matrix(y, pred_q), NAMES),
           "real_refit": report(confusion_matrix(y, pred_r), NAMES), "per_sequence": per,
           "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:])}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(rep, indent=2) + "\n")
    r = rep["oakd_transfer"]
    print(f"oakd transfer {r['accuracy']:.3f} "
          + " ".join(f"{n} {r['per_class'][n]['accuracy']:.3f}" for n in NAMES)
          + f" {r['confusion']}; real refit {rep['real_refit']['accuracy']:.3f}")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
