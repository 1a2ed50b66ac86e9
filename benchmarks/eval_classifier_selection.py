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
``assistant classifier train --cv-score domains`` does for the shipped model. ``--cv-score worst``
(session 10) scores it by the lower of the two instead (``select_hyperparameters(...,
domain_score="min")``). ``--inner-split stratified`` (session 10) makes the inner folds with
``StratifiedGroupKFold`` (:func:`~assistant.detect.classifier.group_folds`): with GroupKFold, a
fold could hold every real sequence of a class out (held out open1: downst1-3 together), so its
real score was near chance at every grid point.
``--augment-smoothed W`` (session 11) adds, for every ``--also-train`` row, a copy whose
inverse depth is box-filtered over ``W`` rows
(:func:`~assistant.detect.profile.smooth_inverse_depth`) and featurised as the real sensor's (the
knee block of ``upward_knee`` zero): simulated geometry with the real set's smoothness. The
copies keep their source file's group (so an inner fold holds a file and its copy out
together), have total weight ``--augment-weight`` times the real rows', and are never scored
by the inner CV (they are training rows only).
``--augment-quantised`` (session 11) is the other direction: every real training row also
enters as a copy seen through the OAK-D's disparity model
(:func:`~assistant.detect.profile.requantise_disparity`, fx B of oakd-helmet, 1/8 px, 0.1 px
noise), featurised as the *pipeline's* sensor (knee block on), in its sequence's group, weight
``--quantised-weight`` times the real rows', never scored. Every run also reports
``oakd_transfer``: each held-out sequence requantised the same way and classified by its
fold's model as the pipeline would (sensor "pipeline"): how real stairs seen by the OAK-D fare.
``--sensor-norm none balanced`` (session 17) lets the inner CV also choose how the features are
standardised before the SVM's own scaler: ``none`` (one scaler over both sensors, as before) or
``balanced``, each sensor's rows (the real set's and the ``--also-train`` rows) by its own
class-balanced moments (:func:`~assistant.detect.classifier.standardise_by_sensor`, diagonal
moment matching), fitted on the fold's training side; the held-out real rows get the real
training rows' moments and the ``oakd_transfer`` rows the pipeline sensor's.

Session 7: the temporal filter. In each fold, the chosen model's softmax temperature is fitted
on *out-of-fold* decision values of the training side (grouped folds as the inner CV,
:func:`~assistant.detect.classifier.fit_temperature`); the held-out sequence's calibrated
posteriors are then run, in frame order, through the causal recursive Bayes filter of
:mod:`assistant.track.recognition_filter` (switch probability per frame from ``--filter-rate``
and ``--filter-fps``, fixed before any filtered figure was seen; the uniform belief at the
sequence's first frame). The JSON then holds both figures: ``accuracy`` etc. per profile (the
SVM alone, unchanged), and ``filtered`` per frame. Because every real sequence holds one class,
the filtered figure is also given on *spliced streams* (``filtered_spliced``): all held-out
sequences' posteriors concatenated in random orders and filtered without a reset, so every
class change costs what the filter's stickiness costs; the frames each change takes to be
followed are reported (``switch_latency_frames``), and a sensitivity table over the switch
probability (``filter_sensitivity``, reported, not used to choose).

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

from assistant.commands.classifier import (
    NAMES,
    featurize,
    load_profile_dir,
    oakd_fx_baseline_px_m,
    requantised_copies,
    smoothed_copies,
)
from assistant.detect.classifier import (
    CV_SPLITS,
    SENSOR_NORMS,
    StairClassifier,
    calibration_weights,
    confusion_matrix,
    fit_temperature,
    out_of_fold_decisions,
    report,
    select_hyperparameters,
    softmax_probabilities,
    standardise_by_sensor,
)
from assistant.track.recognition_filter import forward_filter, switch_probability

SENSITIVITY_H = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)


def spliced_streams(probs: np.ndarray, y: np.ndarray, g: np.ndarray, h: float,
                    n_orders: int = 20, seed: int = 0) -> dict:
    """Filter the held-out posteriors of all sequences concatenated in ``n_orders`` random
    orders (no reset at the joins): accuracy per order and over all, and the frames after each
    join until the filtered class first equals the new sequence's class."""
    rng = np.random.default_rng(seed)
    groups = np.unique(g)
    cms, lat, accs = np.zeros((3, 3), np.int64), [], []
    for _ in range(n_orders):
        order = rng.permutation(groups)
        idx = np.concatenate([np.flatnonzero(g == gi) for gi in order])
        post = forward_filter(probs[idx], h)
        fp = np.argmax(post, axis=1)
        cm = confusion_matrix(y[idx], fp)
        cms += cm
        accs.append(float(np.trace(cm) / cm.sum()))
        start = 0
        for j, gi in enumerate(order):
            n = int(np.sum(g == gi))
            if j > 0 and y[idx][start] != y[idx][start - 1]:
                hit = np.flatnonzero(fp[start:start + n] == y[idx][start])
                lat.append(int(hit[0]) if hit.size else n)
            start += n
    rep = report(cms, NAMES)
    rep["orders"] = n_orders
    rep["accuracy_per_order"] = {"min": min(accs), "median": float(np.median(accs)),
                                 "max": max(accs)}
    lat_a = np.asarray(lat, float)
    rep["switch_latency_frames"] = {"n_class_changes": int(lat_a.size),
                                    "median": float(np.median(lat_a)),
                                    "p90": float(np.percentile(lat_a, 90)),
                                    "max": float(lat_a.max())}
    return rep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="real profile directory")
    ap.add_argument("--also-train", type=Path, action="append", default=[],
                    help="extra training directories (always on the training side)")
    ap.add_argument("--kinds", nargs="+", default=["steps", "structure"])
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--extra-stride", type=int, default=None,
                    help="row stride of the --also-train files (default: --stride; 1 keeps "
                         "every simulated candidate: those files are not consecutive frames)")
    ap.add_argument("--inner", type=int, default=3,
                    help="folds of the inner grouped CV (0 = leave one file out; default 3)")
    ap.add_argument("--inner-scope", choices=("all", "real"), default="all",
                    help="'all': the inner folds split every training file, real and extra, and "
                         "score all of them (session 3); 'real': they split the real files "
                         "only, the --also-train files are on the training side of every inner "
                         "fold, and only real rows are scored")
    ap.add_argument("--inner-split", choices=CV_SPLITS, default="group",
                    help="how the inner CV splits its files into folds: 'group' (sessions 2-9, "
                         "GroupKFold) or 'stratified' (session 10, StratifiedGroupKFold: every "
                         "class's real sequences spread over the folds; see group_folds)")
    ap.add_argument("--extra-weight", type=float, nargs="+", default=[1.0],
                    help="factors of the --also-train rows' total weight (relative to the real "
                         "rows) to choose from by the inner CV (default: 1)")
    ap.add_argument("--cv-score", choices=("rows", "domains", "worst"), default="rows",
                    help="'rows' (sessions 3-5): an inner fold's score is the balanced accuracy of "
                         "all its validation rows; 'domains': the mean of the real rows' and the "
                         "--also-train rows' balanced accuracies, so the simulated sensor counts "
                         "as much as the real one in the choice (see select_hyperparameters); "
                         "'worst' (session 10): the lower of the two")
    ap.add_argument("--class-score", choices=("mean", "min"), default="mean",
                    help="how an inner fold's classes are combined: 'mean' (balanced accuracy, "
                         "sessions 2-10) or 'min' (session 11: the worst class's accuracy; "
                         "select_hyperparameters(..., class_score='min'))")
    ap.add_argument("--sensor-column", type=float, nargs="+", default=None,
                    help="append a sensor column (0 real, LAMBDA for the --also-train rows; as "
                         "'assistant classifier train --sensor-column'); several: chosen by the "
                         "inner CV with the rest. The held-out real rows get 0")
    ap.add_argument("--augment-smoothed", type=int, default=0, metavar="W",
                    help="add a copy of every --also-train row with its inverse depth "
                         "box-filtered over W rows, featurised as the real sensor's, in its "
                         "source file's group; training rows only, never scored by the inner CV "
                         "(session 11; 0 = off; assistant.detect.profile.SMOOTH_AUGMENT_WINDOW "
                         "is 11)")
    ap.add_argument("--augment-weight", type=float, default=1.0,
                    help="total weight of the --augment-smoothed copies relative to the real "
                         "rows' (default 1)")
    ap.add_argument("--augment-quantised", action="store_true",
                    help="add a copy of every real training row requantised like the OAK-D "
                         "(requantise_disparity), as the pipeline's sensor, in its sequence's "
                         "group; training rows only, never scored (session 11)")
    ap.add_argument("--quantised-weight", type=float, default=1.0,
                    help="total weight of the --augment-quantised copies relative to the real "
                         "rows' (default 1)")
    ap.add_argument("--sensor-norm", choices=SENSOR_NORMS, nargs="+", default=["none"],
                    help="how the features are standardised before the SVM's own scaler "
                         "(session 17): 'none' (as before) or 'balanced' (each sensor's rows, "
                         "real set and --also-train, by its own class-balanced moments fitted "
                         "on the fold's training side, standardise_by_sensor); several: chosen "
                         "by the inner CV with the rest. The held-out real rows get the real "
                         "training rows' moments, the oakd_transfer rows the pipeline's")
    ap.add_argument("--filter-rate", type=float, default=0.77,
                    help="class switching rate of the temporal filter, per second (the "
                         "pipeline's default, RecognitionFilterThresholds.switch_rate_per_s)")
    ap.add_argument("--filter-fps", type=float, default=15.0,
                    help="frame rate assumed for the profile sequences (their own is not "
                         "documented; the pipeline's walks run at 15 fps)")
    ap.add_argument("--save-decisions", type=Path, default=None,
                    help="write the held-out decision values, labels, files and temperatures "
                         "(NPZ)")
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    if "balanced" in args.sensor_norm and not args.also_train:
        ap.error("--sensor-norm balanced needs --also-train (the pipeline sensor's rows give "
                 "the moments of the oakd_transfer rows)")
    lams: list[float | None] = ([None] if args.sensor_column is None
                                else list(dict.fromkeys(args.sensor_column)))
    t0 = time.time()
    seqs = load_profile_dir(args.data)
    extras = []
    for d in args.also_train:
        es = max(1, args.stride if args.extra_stride is None else args.extra_stride)
        extras += [(n, x[::es], y[::es]) for n, x, y in load_profile_dir(d)]
    feats = {}
    fqs = {}  # the real rows requantised like the OAK-D, pipeline features (oakd_transfer)
    qseqs = requantised_copies(seqs)
    for k in args.kinds:
        f, y, g = featurize(seqs, k, "real")  # --data: the real profile set's camera
        fqs[k] = featurize(qseqs, k, "pipeline")[0]
        fe, ye, ge = featurize(extras, k, "pipeline") if extras else (np.zeros((0, f.shape[1])),
                                                          np.zeros(0, int), np.zeros(0, int))
        if args.augment_smoothed and extras:
            fa, ya, ga = featurize(smoothed_copies(extras, args.augment_smoothed), k, "real")
            fe = np.vstack([fe, fa])
        feats[k] = (f, fe)
    n_aug = 0
    if args.augment_smoothed and extras:
        # the copies: same labels, same groups (file index) as their sources
        n_aug = len(ye)
        ye, ge = np.concatenate([ye, ya]), np.concatenate([ge, ga])
    ye = ye.astype(int)
    ge = ge + int(g.max()) + 1
    keep = np.zeros(len(y), bool)
    for gi in np.unique(g):
        keep[np.flatnonzero(g == gi)[::max(1, args.stride)]] = True
    pred = np.full(len(y), -1)
    dec = np.full((len(y), 3), np.nan)
    probs = np.full((len(y), 3), np.nan)
    temps = np.full(len(y), np.nan)
    pred_kind = {k: np.full(len(y), -1) for k in args.kinds}
    pred_q_kind = {k: np.full(len(y), -1) for k in args.kinds}
    pred_q = np.full(len(y), -1)
    dec_kind: dict[str, np.ndarray] = {}
    folds = []
    for held in np.unique(g):
        tr, te = (g != held) & keep, g == held
        nq = int(tr.sum()) if args.augment_quantised else 0
        src = np.concatenate([np.zeros(int(tr.sum()), int), np.ones(len(ye) - n_aug, int),
                              np.full(n_aug, 2, int), np.full(nq, 3, int)])
        totals = np.bincount(src, minlength=4).astype(float)
        w0 = (totals.max() / np.maximum(totals, 1.0))[src]
        if n_aug:
            w0 = np.where(src == 2, w0 * args.augment_weight, w0)
        if nq:
            w0 = np.where(src == 3, w0 * args.quantised_weight, w0)
        scored = (src < 2) if n_aug or nq else None
        oak = (src == 1) | (src == 3)  # rows of the pipeline's sensor (the sensor column)
        Y = np.concatenate([y[tr], ye] + ([y[tr]] if nq else []))
        G = np.concatenate([g[tr], ge] + ([g[tr]] if nq else []))
        best = None
        scores = {}
        for k in args.kinds:
            f, fe = feats[k]
            F_raw = np.vstack([f[tr], fe] + ([fqs[k][tr]] if nq else []))
            real_only = args.inner_scope == "real"
            best_k = None
            # the moments come from the fold's training side only (labels included); once per
            # norm, whatever the extra weight
            normed = {sn: ((F_raw, None) if sn == "none" else
                           standardise_by_sensor(F_raw, Y, oak.astype(int),
                                                 np.ones(len(Y), bool)))
                      for sn in args.sensor_norm}
            for sn, ew in [(a, b) for a in args.sensor_norm for b in args.extra_weight]:
                F, mom = normed[sn]
                w = np.where(src == 1, w0 * ew, w0)  # the copies (src 2) keep augment_weight
                for lam in lams:
                    # the sensor column (0 real, lambda simulated), not standardised
                    Fl = F if lam is None else np.column_stack([F, lam * oak])
                    nu = 0 if lam is None else 1
                    sg = (src == 0) if real_only or args.inner <= 0 else None
                    if scored is not None:
                        sg = scored if sg is None else sg & scored
                    c, gam, table = select_hyperparameters(
                        Fl, Y, G, feature_kind=k, sample_weight=w,  # type: ignore[arg-type]
                        n_splits=args.inner, always_train=(src >= 1) if real_only else None,
                        score_groups=sg,
                        domains=(np.minimum(src, 1) if args.cv_score in ("domains", "worst")
                                 else None),
                        domain_score="min" if args.cv_score == "worst" else "mean", n_unscaled=nu,
                        split=args.inner_split, class_score=args.class_score)
                    s = max(r["balanced_accuracy"] for r in table)
                    key = f"{k} x{ew:g}" if len(args.extra_weight) > 1 else k
                    key += "" if len(args.sensor_norm) == 1 else f" norm {sn}"
                    key += "" if lam is None or len(lams) == 1 else f" sensor {lam:g}"
                    scores[key] = s
                    if best_k is None or s > best_k[0]:
                        best_k = (s, c, gam, ew, w, lam, sn, F, mom)
            assert best_k is not None
            s, c, gam, ew, w, lam, sn, F, mom = best_k
            nu = 0 if lam is None else 1
            Fl = F if lam is None else np.column_stack([F, lam * oak])
            # Every kind is also fitted and applied, for the per-kind (not nested) figures.
            clf_k = StairClassifier.fit(Fl, Y, C=c, gamma=gam, feature_kind=k,  # type: ignore[arg-type]
                                        sample_weight=w, n_unscaled=nu)
            fte = feats[k][0][te]  # the held-out real rows: the real camera's sensor value, 0
            fq = fqs[k][te]  # the held-out sequence through the OAK-D model, as the pipeline
            if mom is not None:
                fte = (fte - mom[0][0]) / mom[0][1]
                fq = (fq - mom[1][0]) / mom[1][1]
            dec_kind[k] = clf_k.decision_function(
                fte if lam is None else np.column_stack([fte, np.zeros(len(fte))]))
            pred_kind[k][te] = np.argmax(dec_kind[k], axis=1)
            pred_q_kind[k][te] = np.argmax(clf_k.decision_function(
                fq if lam is None else np.column_stack([fq, np.full(len(fq), lam)])), axis=1)
            if best is None or s > best[0]:
                best = (s, k, c, gam, ew, w, lam, sn, F)
        assert best is not None
        _, k, c, gam, ew, w, lam, sn, F = best
        nu = 0 if lam is None else 1
        pred[te] = pred_kind[k][te]
        pred_q[te] = pred_q_kind[k][te]
        dec[te] = dec_kind[k]
        # calibration: the temperature from out-of-fold decisions of the training side only
        if lam is not None:
            F = np.column_stack([F, lam * oak])
        oof = out_of_fold_decisions(F, Y, G, C=c, gamma=gam, n_splits=max(args.inner, 2),
                                    feature_kind=k, sample_weight=w,  # type: ignore[arg-type]
                                    n_unscaled=nu, split=args.inner_split)
        ok = np.all(np.isfinite(oof), axis=1)
        temp = fit_temperature(oof[ok], Y[ok], calibration_weights(Y[ok], w[ok]))
        temps[te] = temp
        probs[te] = softmax_probabilities(dec[te], temp)
        h = switch_probability(args.filter_rate, 1.0 / args.filter_fps)
        fpred = np.argmax(forward_filter(probs[te], h), axis=1)
        folds.append({"file": seqs[int(held)][0], "chosen_kind": k, "C": c, "gamma": gam,
                      "extra_weight": ew, "sensor_column": lam, "sensor_norm": sn,
                      "temperature": temp,
                      "filtered_accuracy": float(np.mean(fpred == y[te])),
                      "inner_balanced_accuracy": scores,
                      "accuracy": float(np.mean(pred[te] == y[te])),
                      "oakd_transfer_accuracy": float(np.mean(pred_q[te] == y[te])),
                      "confusion_row": np.bincount(pred[te], minlength=3).tolist(),
                      "accuracy_per_kind": {kk: float(np.mean(pred_kind[kk][te] == y[te]))
                                            for kk in args.kinds}})
        print(f"{seqs[int(held)][0]:>16}: kind {k:9s} C={c:g} gamma={gam:.4g} x{ew:g} "
              f"sensor {lam} norm {sn} "
              f"accuracy {folds[-1]['accuracy']:.3f} filtered {folds[-1]['filtered_accuracy']:.3f} "
              f"T={temp:.3g}  inner {scores}", flush=True)
    rep = report(confusion_matrix(y, pred), NAMES)
    h = switch_probability(args.filter_rate, 1.0 / args.filter_fps)
    fpred = np.full(len(y), -1)
    sens = {}
    for hh in sorted(set(SENSITIVITY_H) | {h}):
        fp = np.full(len(y), -1)
        for gi in np.unique(g):
            sel = g == gi
            fp[sel] = np.argmax(forward_filter(probs[sel], hh), axis=1)
        if hh == h:
            fpred = fp
        sp = spliced_streams(probs, y, g, hh)
        sens[f"{hh:.4g}"] = {"per_sequence_reset": float(np.mean(fp == y)),
                             "spliced": sp["accuracy"],
                             "spliced_per_class": {n: sp["per_class"][n]["accuracy"]
                                                   for n in NAMES},
                             "switch_latency_median_frames":
                                 sp["switch_latency_frames"]["median"]}
    nll = -np.mean(np.log(np.maximum(probs[np.arange(len(y)), y], 1e-12)))
    rep["calibration"] = {"method": "temperature scaling on out-of-fold training decisions "
                                    "(per fold)", "held_out_nll": float(nll),
                          "held_out_nll_uncalibrated": float(-np.mean(np.log(np.maximum(
                              softmax_probabilities(dec)[np.arange(len(y)), y], 1e-12))))}
    rep["filtered"] = report(confusion_matrix(y, fpred), NAMES)
    rep["oakd_transfer"] = report(confusion_matrix(y, pred_q), NAMES)
    rep["oakd_transfer"]["definition"] = (
        "each held-out real sequence requantised like the OAK-D (requantise_disparity: fx B "
        f"{oakd_fx_baseline_px_m():.2f} px m, 1/8 px, 0.1 px noise, seed per file) and classified "
        "by its fold's model with the pipeline's features (sensor 'pipeline'), per profile")
    rep["filtered"]["switch_prob_per_frame"] = h
    rep["filtered"]["definition"] = ("causal recursive Bayes filter over each held-out "
                                     "sequence's calibrated posteriors, uniform belief at its "
                                     "first frame")
    rep["filtered_spliced"] = spliced_streams(probs, y, g, h)
    rep["filter_sensitivity"] = sens
    rep["filter"] = {"rate_per_s": args.filter_rate, "fps": args.filter_fps,
                     "switch_prob_per_frame": h}
    rep["per_kind_not_nested"] = {
        kk: report(confusion_matrix(y, pk), NAMES) for kk, pk in pred_kind.items()}
    rep.update({"mode": "leave-one-sequence-out; feature kind and (C, gamma) chosen by grouped "
                        "CV inside each fold", "kinds": args.kinds,
                "extra_weights": args.extra_weight, "sensor_columns": args.sensor_column,
                "sensor_norms": args.sensor_norm,
                "train_stride": args.stride,
                "extra_stride": args.stride if args.extra_stride is None else args.extra_stride,
                "inner_cv": ("LeaveOneGroupOut" if args.inner <= 0 else
                             ("StratifiedGroupKFold" if args.inner_split == "stratified"
                              else "GroupKFold") + f"({args.inner})") + " by file",
                "inner_scope": args.inner_scope, "cv_score": args.cv_score,
                "class_score": args.class_score,
                "augment_quantised": bool(args.augment_quantised),
                "quantised_weight": args.quantised_weight if args.augment_quantised else None,
                "augment_smoothed": args.augment_smoothed,
                "augment_weight": args.augment_weight if args.augment_smoothed else None,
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
    print(f"overall accuracy {rep['accuracy']:.3f} (per profile)")
    for name, r in (("filtered, per sequence", rep["filtered"]),
                    ("filtered, spliced streams", rep["filtered_spliced"])):
        print(f"{name}: accuracy {r['accuracy']:.3f} "
              + " ".join(f"{n} {r['per_class'][n]['accuracy']:.3f}" for n in NAMES))
    r = rep["oakd_transfer"]
    print(f"held out, requantised like the OAK-D, as the pipeline: accuracy {r['accuracy']:.3f} "
          + " ".join(f"{n} {r['per_class'][n]['accuracy']:.3f}" for n in NAMES)
          + f" {r['confusion']}")
    print(f"switch latency (frames): {rep['filtered_spliced']['switch_latency_frames']}")
    if args.save_decisions is not None:
        args.save_decisions.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(args.save_decisions, decision=dec, y=y, group=g, temperature=temps,
                            files=np.array([n for n, _, _ in seqs]))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
