"""Nested check of the feature-kind choice of the stair SVM (Munoz et al. 2016, Sec. 3.4).

The shipped feature kind (``structure``) was chosen by comparing results on held-out real
sequences, which makes those figures optimistic. This script repeats the choice *inside* each
outer fold: for every held-out real sequence, each candidate feature kind gets its own grouped
CV over the remaining training files (C, gamma as in :func:`select_hyperparameters`), the kind
with the best inner balanced accuracy is taken, refit on the whole training side, and the
held-out sequence is predicted. The held-out sequence never influences which kind is used.

Training side of each fold: the other real files (every ``--stride``-th row) plus every
``--also-train`` directory (sources balanced to equal total weight), as in
``assistant classifier eval --also-train``. ``--extra-weight W1 W2 ...`` multiplies the total
weight of the ``--also-train`` rows by each factor in turn (1 = equal to the real rows); the
factor is chosen with the kind by the same inner CV, so it too never sees the held-out sequence.
``--cv-score domains`` (session 6) scores each inner grid point by the mean of the real rows' and
the extra rows' balanced accuracies instead of all validation rows together, as
``assistant classifier train --cv-score domains`` does for the shipped model.

Usage::

    nice -n 15 .venv/bin/python benchmarks/eval_classifier_selection.py \\
        --data ../shared/data/stair-profiles --also-train out/classifier/sim-profiles-a \\
        --kinds steps structure --json benchmarks/results/classifier_selection.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from assistant.commands.classifier import NAMES, featurize, load_profile_dir
from assistant.detect.classifier import (
    StairClassifier,
    confusion_matrix,
    report,
    select_hyperparameters,
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="real profile directory")
    ap.add_argument("--also-train", type=Path, action="append", default=[],
                    help="extra training directories (always on the training side)")
    ap.add_argument("--kinds", nargs="+", default=["steps", "structure"])
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--inner", type=int, default=3,
                    help="folds of the inner grouped CV (0 = leave one file out; default 3)")
    ap.add_argument("--inner-scope", choices=("all", "real"), default="all",
                    help="'all': the inner folds split every training file, real and extra, and "
                         "score all of them (session 3); 'real': they split the real files "
                         "only, the --also-train files are on the training side of every inner "
                         "fold, and only real rows are scored")
    ap.add_argument("--extra-weight", type=float, nargs="+", default=[1.0],
                    help="factors of the --also-train rows' total weight (relative to the real "
                         "rows) to choose from by the inner CV (default: 1)")
    ap.add_argument("--cv-score", choices=("rows", "domains"), default="rows",
                    help="'rows' (sessions 3-5): an inner fold's score is the balanced accuracy of "
                         "all its validation rows; 'domains': the mean of the real rows' and the "
                         "--also-train rows' balanced accuracies, so the simulated sensor counts "
                         "as much as the real one in the choice (see select_hyperparameters)")
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    t0 = time.time()
    seqs = load_profile_dir(args.data)
    extras = []
    for d in args.also_train:
        extras += [(n, x[::args.stride], y[::args.stride]) for n, x, y in load_profile_dir(d)]
    feats = {}
    for k in args.kinds:
        f, y, g = featurize(seqs, k)
        fe, ye, ge = featurize(extras, k) if extras else (np.zeros((0, f.shape[1])),
                                                          np.zeros(0, int), np.zeros(0, int))
        feats[k] = (f, fe)
    ye = ye.astype(int)
    ge = ge + int(g.max()) + 1
    keep = np.zeros(len(y), bool)
    for gi in np.unique(g):
        keep[np.flatnonzero(g == gi)[::max(1, args.stride)]] = True
    pred = np.full(len(y), -1)
    pred_kind = {k: np.full(len(y), -1) for k in args.kinds}
    folds = []
    for held in np.unique(g):
        tr, te = (g != held) & keep, g == held
        src = np.concatenate([np.zeros(int(tr.sum()), int), np.ones(len(ye), int)])
        totals = np.bincount(src).astype(float)
        w0 = (totals.max() / np.maximum(totals, 1.0))[src]
        Y = np.concatenate([y[tr], ye])
        G = np.concatenate([g[tr], ge])
        best = None
        scores = {}
        for k in args.kinds:
            f, fe = feats[k]
            F = np.vstack([f[tr], fe])
            real_only = args.inner_scope == "real"
            best_k = None
            for ew in args.extra_weight:
                w = np.where(src == 1, w0 * ew, w0)
                c, gam, table = select_hyperparameters(
                    F, Y, G, feature_kind=k, sample_weight=w,  # type: ignore[arg-type]
                    n_splits=args.inner, always_train=(src == 1) if real_only else None,
                    score_groups=(src == 0) if real_only or args.inner <= 0 else None,
                    domains=src if args.cv_score == "domains" else None)
                s = max(r["balanced_accuracy"] for r in table)
                scores[f"{k} x{ew:g}" if len(args.extra_weight) > 1 else k] = s
                if best_k is None or s > best_k[0]:
                    best_k = (s, c, gam, ew, w)
            assert best_k is not None
            s, c, gam, ew, w = best_k
            # Every kind is also fitted and applied, for the per-kind (not nested) figures.
            clf_k = StairClassifier.fit(F, Y, C=c, gamma=gam, feature_kind=k,  # type: ignore[arg-type]
                                        sample_weight=w)
            pred_kind[k][te] = np.argmax(clf_k.decision_function(feats[k][0][te]), axis=1)
            if best is None or s > best[0]:
                best = (s, k, c, gam, ew)
        assert best is not None
        _, k, c, gam, ew = best
        pred[te] = pred_kind[k][te]
        folds.append({"file": seqs[int(held)][0], "chosen_kind": k, "C": c, "gamma": gam,
                      "extra_weight": ew, "inner_balanced_accuracy": scores,
                      "accuracy": float(np.mean(pred[te] == y[te])),
                      "confusion_row": np.bincount(pred[te], minlength=3).tolist(),
                      "accuracy_per_kind": {kk: float(np.mean(pred_kind[kk][te] == y[te]))
                                            for kk in args.kinds}})
        print(f"{seqs[int(held)][0]:>16}: kind {k:9s} C={c:g} gamma={gam:.4g} x{ew:g} "
              f"accuracy {folds[-1]['accuracy']:.3f}  inner {scores}", flush=True)
    rep = report(confusion_matrix(y, pred), NAMES)
    rep["per_kind_not_nested"] = {
        kk: report(confusion_matrix(y, pk), NAMES) for kk, pk in pred_kind.items()}
    rep.update({"mode": "leave-one-sequence-out; feature kind and (C, gamma) chosen by grouped "
                        "CV inside each fold", "kinds": args.kinds,
                "extra_weights": args.extra_weight, "train_stride": args.stride,
                "inner_cv": ("LeaveOneGroupOut" if args.inner <= 0 else
                             f"GroupKFold({args.inner})") + " by file",
                "inner_scope": args.inner_scope, "cv_score": args.cv_score,
                "also_train": [str(d) for d in args.also_train], "data_dir": str(args.data),
                "per_sequence": folds, "command": " ".join([Path(sys.argv[0]).name] +
                                                           sys.argv[1:]),
                "measured_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "seconds": round(time.time() - t0, 1)})
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(rep, indent=2) + "\n")
    print(f"{'truth/pred':>14} " + " ".join(f"{n:>6}" for n in NAMES) + "   accuracy")
    for i, n in enumerate(NAMES):
        print(f"{n:>14} " + " ".join(f"{v:>6d}" for v in rep["confusion"][i])
              + f"   {rep['per_class'][n]['accuracy']:.3f}")
    print(f"overall accuracy {rep['accuracy']:.3f}; wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
