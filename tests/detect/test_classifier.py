"""RBF SVM up / down / none (Munoz et al. 2016, Sec. 3.4): the numpy predict path reproduces
sklearn, NPZ+JSON round trip without pickle, grouped evaluation, the CLI, and real held-out data."""

from __future__ import annotations

import dataclasses
import json
import lzma
from pathlib import Path

import numpy as np
import pytest

from assistant.commands import classifier as cmd
from assistant.detect.classifier import (
    DEFAULT_MODEL_PATH,
    LABELS,
    StairClassifier,
    confusion_matrix,
    leave_one_sequence_out,
    rbf_kernel,
    report,
    select_hyperparameters,
    sensor_moments,
    standardise_by_sensor,
    worst_class_accuracy,
)
from assistant.errors import ImportFormatError, ModelError
from assistant.types import CameraModel, StairCandidate, StaircaseTruth
from tests.conftest import real_data


def _blobs(n: int = 60, d: int = 5, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    centres = rng.normal(0, 3, (3, d))
    y = np.repeat(np.arange(3), n)
    return centres[y] + rng.normal(0, 1.2, (3 * n, d)), y


def test_rbf_kernel_matches_the_definition() -> None:
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(4, 3)), rng.normal(size=(5, 3))
    k = rbf_kernel(a, b, 0.7)
    ref = np.exp(-0.7 * ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    assert np.allclose(k, ref)


def test_numpy_decision_function_agrees_with_sklearn() -> None:
    x, y = _blobs()
    clf, models = StairClassifier.fit(x, y, C=3.0, gamma=0.2, feature_kind="shape",
                                      return_sklearn=True)
    xt, _ = _blobs(seed=5)
    xs = (xt - clf.scaler_mean) / clf.scaler_scale
    ours = clf.decision_function(xt)
    ref = np.stack([m.decision_function(xs) for m in models], axis=1)
    assert np.allclose(ours, ref, atol=1e-8)
    labels, scores = clf.predict(xt)
    assert set(labels) <= set(LABELS) and ((scores > 0) & (scores <= 1)).all()
    assert np.array_equal(labels, np.asarray(LABELS, dtype=object)[np.argmax(ref, axis=1)])


def test_save_load_round_trip_without_pickle(tmp_path: Path) -> None:
    x, y = _blobs()
    clf = StairClassifier.fit(x, y, C=1.0, gamma=0.3, feature_kind="shape", meta={"note": "t"})
    jpath, npath = clf.save(tmp_path / "m.json")
    with np.load(npath, allow_pickle=False) as z:  # plain arrays only
        assert "sv_0" in z.files and z["intercepts"].shape == (3,)
    doc = json.loads(jpath.read_text())
    assert doc["format"] == "stair-svm/1" and doc["meta"]["note"] == "t"
    back = StairClassifier.load(tmp_path / "m.npz")
    assert np.allclose(back.decision_function(x), clf.decision_function(x))


def test_broken_model_files_raise_model_error(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="not found"):
        StairClassifier.load(tmp_path / "absent.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        StairClassifier.load(tmp_path / "bad.json")
    x, y = _blobs()
    clf = StairClassifier.fit(x, y, C=1.0, gamma=0.3, feature_kind="shape")
    jpath, npath = clf.save(tmp_path / "m.json")
    npath.unlink()
    with pytest.raises(ModelError, match="arrays missing"):
        StairClassifier.load(jpath)
    with pytest.raises(ModelError, match="expects 5 features"):
        clf.decision_function(np.zeros((1, 7)))


def test_grouped_evaluation_holds_whole_groups_out() -> None:
    x, y = _blobs(n=40)
    groups = np.tile(np.repeat(np.arange(4), 10), 3)
    res = leave_one_sequence_out(x, y, groups, Cs=(1.0,), gamma_factors=(1.0,), inner_splits=2)
    assert res["confusion"].sum() == len(y)
    assert res["accuracy"] > 0.8 and len(res["folds"]) == 4
    # Training on every 2nd row still predicts every row of each held-out group.
    res2 = leave_one_sequence_out(x, y, groups, Cs=(1.0,), gamma_factors=(1.0,), inner_splits=2,
                                  train_stride=2)
    assert res2["confusion"].sum() == len(y) and res2["accuracy"] > 0.8
    rep = report(confusion_matrix(y, y), ("up", "down", "flat"))
    assert rep["accuracy"] == 1.0 and rep["per_class"]["flat"]["accuracy"] == 1.0


def test_inner_cv_keeps_always_train_rows_out_of_validation() -> None:
    # Rows marked always_train never form a validation fold: with them split off, the number of
    # folds is that of the other groups, and a grid point that fails only on them is not punished.
    x, y = _blobs(n=40)
    groups = np.tile(np.repeat(np.arange(4), 10), 3)
    extra = groups == 3
    c, g, table = select_hyperparameters(x, y, groups, Cs=(1.0,), gamma_factors=(1.0,),
                                         n_splits=0, always_train=extra)
    assert (c, g) == (1.0, 1.0 / x.shape[1]) and len(table) == 1
    assert table[0]["balanced_accuracy"] > 0.8
    with pytest.raises(ValueError, match="two sequences"):
        select_hyperparameters(x, y, groups, Cs=(1.0,), gamma_factors=(1.0,), n_splits=0,
                               always_train=groups >= 1)


def test_domain_score_weighs_each_sensor_equally() -> None:
    # Two sources: a large, easy one (domain 0) and a small one whose labels are noise for a
    # narrow kernel. With ``domains`` the score is the mean of the two domains' balanced
    # accuracies, each averaged over its folds, not the balanced accuracy of all rows together.
    x, y = _blobs(n=60)
    rng = np.random.default_rng(1)
    small = rng.normal(0, 3, (30, x.shape[1]))
    ys = rng.integers(0, 3, 30)
    xx, yy = np.vstack([x, small]), np.r_[y, ys]
    groups = np.r_[np.tile(np.repeat(np.arange(4), 15), 3), np.repeat([4, 5, 6], 10)]
    dom = np.r_[np.zeros(len(y), int), np.ones(30, int)]
    _, _, plain = select_hyperparameters(xx, yy, groups, Cs=(1.0,), gamma_factors=(1.0,),
                                         n_splits=3)
    _, _, table = select_hyperparameters(xx, yy, groups, Cs=(1.0,), gamma_factors=(1.0,),
                                         n_splits=3, domains=dom)
    per = table[0]["per_domain"]
    assert set(per) == {"0", "1"}
    assert table[0]["balanced_accuracy"] == pytest.approx((per["0"] + per["1"]) / 2)
    assert per["0"] > 0.8 > per["1"]  # the noise domain pulls the domain score down ...
    assert table[0]["balanced_accuracy"] < plain[0]["balanced_accuracy"]  # ... more than rows


def test_worst_domain_score_is_the_lower_domain() -> None:
    # domain_score="min": a grid point scores its worse sensor, so a choice one domain pays for
    # cannot be bought by the other; an unknown rule is refused.
    x, y = _blobs(n=60)
    rng = np.random.default_rng(1)
    small = rng.normal(0, 3, (30, x.shape[1]))
    xx, yy = np.vstack([x, small]), np.r_[y, rng.integers(0, 3, 30)]
    groups = np.r_[np.tile(np.repeat(np.arange(4), 15), 3), np.repeat([4, 5, 6], 10)]
    dom = np.r_[np.zeros(len(y), int), np.ones(30, int)]
    _, _, table = select_hyperparameters(xx, yy, groups, Cs=(1.0,), gamma_factors=(1.0,),
                                         n_splits=3, domains=dom, domain_score="min")
    per = table[0]["per_domain"]
    assert table[0]["balanced_accuracy"] == pytest.approx(min(per.values()))
    assert per["0"] > per["1"]
    with pytest.raises(ValueError, match="domain_score"):
        select_hyperparameters(xx, yy, groups, Cs=(1.0,), gamma_factors=(1.0,), n_splits=3,
                               domains=dom, domain_score="max")


def test_worst_class_score_is_the_lowest_class_recall_of_each_fold() -> None:
    # class_score="min": a grid point scores the mean over folds of each fold's worst class
    # recall, which is below its balanced accuracy when one class is harder; unknown rules
    # are refused.
    cm = np.array([[9, 1, 0], [4, 6, 0], [0, 0, 0]])
    assert worst_class_accuracy(cm) == pytest.approx(0.6)  # the absent class is skipped
    x, y = _blobs(n=60)
    rng = np.random.default_rng(2)
    hard = y == 2
    x[hard] = x[hard] * 0.3 + rng.normal(0, 2.5, (int(hard.sum()), x.shape[1]))
    groups = np.tile(np.repeat(np.arange(4), 15), 3)
    _, _, mean_t = select_hyperparameters(x, y, groups, Cs=(1.0,), gamma_factors=(1.0,),
                                          n_splits=3)
    _, _, min_t = select_hyperparameters(x, y, groups, Cs=(1.0,), gamma_factors=(1.0,),
                                         n_splits=3, class_score="min")
    assert min_t[0]["balanced_accuracy"] < mean_t[0]["balanced_accuracy"]
    # recomputed by hand from the same folds
    from assistant.detect.classifier import _fit_fold, _predict_idx, group_folds
    per_fold = []
    for tr, te in group_folds(y, groups, 3):
        clf = _fit_fold(x, y, tr, 1.0, 1.0 / x.shape[1], "steps", None)
        per_fold.append(worst_class_accuracy(confusion_matrix(y[te], _predict_idx(clf, x[te]))))
    assert min_t[0]["balanced_accuracy"] == pytest.approx(np.mean(per_fold))
    with pytest.raises(ValueError, match="class_score"):
        select_hyperparameters(x, y, groups, Cs=(1.0,), gamma_factors=(1.0,), n_splits=3,
                               class_score="max")


def test_stratified_folds_spread_each_class_over_the_folds() -> None:
    # The real profile set with open1 held out (rows per sequence, every sequence one class:
    # downst1-3, open2-3, upst1-4). GroupKFold balances rows only and puts downst1-3 in one
    # fold, whose training side then has no real "down" at all (session 10's finding);
    # StratifiedGroupKFold spreads them, one per fold.
    from assistant.detect.classifier import group_folds

    sizes = [(1, 286), (1, 383), (1, 527), (2, 925), (2, 751), (0, 202), (0, 323), (0, 253),
             (0, 261)]
    y = np.concatenate([np.full(n, c) for c, n in sizes])
    g = np.concatenate([np.full(n, i) for i, (_, n) in enumerate(sizes)])

    def downs_per_fold(split: str) -> list[int]:
        folds = group_folds(y, g, 3, split)
        for tr, te in folds:  # whole groups, disjoint, covering every row
            assert not set(g[tr]) & set(g[te])
        assert sorted(np.concatenate([te for _, te in folds]).tolist()) == list(range(len(y)))
        return sorted(len(set(g[te][y[te] == 1])) for _, te in folds)

    assert downs_per_fold("group") == [0, 0, 3]
    assert downs_per_fold("stratified") == [1, 1, 1]
    assert len(group_folds(y, g, 0, "stratified")) == len(sizes)  # 0: leave one group out
    with pytest.raises(ValueError, match="split"):
        group_folds(y, g, 3, "random")


def test_shipped_model_loads_and_classifies_a_candidate() -> None:
    clf = StairClassifier.load(DEFAULT_MODEL_PATH)
    assert "command" in clf.meta and clf.meta["data_files"]
    prof = np.linspace(6.0, 1.5, 376)
    lab, score = clf.classify(prof)
    assert lab in LABELS and 0 < score <= 1
    cand = StairCandidate(np.zeros((3, 4)), (320.0, 0.0, 320.0, 399.0), (0, 0, 10, 10), prof)
    out = clf.classify(cand)
    assert isinstance(out, StairCandidate) and out.label in LABELS


def _write_profiles(path: Path, label: int, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n):
        v = np.arange(376)
        if label == 0:
            z = 4.5 - 3.0 * v / 376 + rng.normal(0, 0.02, 376)
        elif label == 1:
            z = np.where(v < 180, 9.0, 2.5 - v / 376) + rng.normal(0, 0.02, 376)
        else:
            z = 2.0 / np.maximum((v - 120) / 256, 0.12) / 2 + rng.normal(0, 0.02, 376)
        z[rng.integers(0, 376, 5)] = np.inf
        onehot = np.eye(3)[label]
        rows.append(",".join(f"{x:.4f}" for x in np.concatenate([z, onehot])))
    with lzma.open(path, "wt") as fh:
        fh.write("\n".join(rows) + "\n")


def test_cli_train_and_eval_on_a_small_profile_directory(tmp_path: Path) -> None:
    data = tmp_path / "profiles"
    data.mkdir()
    for i in range(2):
        for lab, name in enumerate(("upst", "downst", "open")):
            _write_profiles(data / f"{name}{i}.txt.xz", lab, 12, seed=10 * i + lab)
    seqs = cmd.load_profile_dir(data)
    assert len(seqs) == 6 and seqs[0][1].shape == (12, 376)
    from assistant.cli import main

    model = tmp_path / "m.json"
    assert main(["classifier", "train", "--data", str(data), "--out", str(model)]) == 0
    assert model.exists() and model.with_suffix(".npz").exists()
    meta = json.loads(model.read_text())["meta"]
    assert len(meta["data_files"]) == 6 and "sha256" in meta["data_files"][0]
    out = tmp_path / "eval.json"
    assert main(["classifier", "eval", "--data", str(data), "--json", str(out),
                 "--model", str(model)]) == 0
    rep = json.loads(out.read_text())
    assert set(rep) >= {"accuracy", "per_class", "confusion"}
    assert set(rep["per_class"]) == {"up", "down", "flat"}
    assert rep["accuracy"] > 0.9


def _real_and_sim_dirs(tmp_path: Path, n_sim: int) -> tuple[Path, Path]:
    """Two real-like sequences per class (9 profiles each) and one simulated file per class
    (``n_sim`` profiles each), in directories ``real`` and ``sim``."""
    real, sim = tmp_path / "real", tmp_path / "sim"
    real.mkdir()
    sim.mkdir()
    for i in range(2):
        for lab, name in enumerate(("upst", "downst", "open")):
            _write_profiles(real / f"{name}{i}.txt.xz", lab, 9, seed=10 * i + lab)
    for lab, name in enumerate(("up", "down", "flat")):
        _write_profiles(sim / f"sim-{name}.txt.xz", lab, n_sim, seed=50 + lab)
    return real, sim


def test_cli_train_picks_the_feature_kind_by_cv_on_the_first_directory(tmp_path: Path) -> None:
    real, sim = _real_and_sim_dirs(tmp_path, 6)
    from assistant.cli import main

    model = tmp_path / "m.json"
    assert main(["classifier", "train", "--data", str(real), "--data", str(sim), "--balance",
                 "--features", "structure", "upward", "--cv-scope", "first",
                 "--out", str(model)]) == 0
    doc = json.loads(model.read_text())
    cv = doc["meta"]["grouped_cv"]
    assert set(cv["best_per_kind"]) == {"structure", "upward"}
    assert doc["feature_kind"] == max(cv["best_per_kind"], key=cv["best_per_kind"].get)
    assert "the other directories train in every fold" in cv["splits"]
    assert doc["n_features"] == (11 if doc["feature_kind"] == "structure" else 10)
    # the softmax temperature is fitted out of fold and saved with the model
    assert doc["temperature"] == doc["meta"]["calibration"]["temperature"] > 0


def test_cli_train_scores_the_cv_per_domain(tmp_path: Path) -> None:
    real, sim = _real_and_sim_dirs(tmp_path, 6)
    from assistant.cli import main

    model = tmp_path / "m.json"
    assert main(["classifier", "train", "--data", str(real), "--data", str(sim), "--balance",
                 "--features", "upward", "--cv-score", "domains", "--stride", "1",
                 "--out", str(model)]) == 0
    cv = json.loads(model.read_text())["meta"]["grouped_cv"]
    assert cv["score"] == "domains"
    for row in cv["table"]:  # real (0) and simulated (1) rows are both validated and scored
        if np.isfinite(row["balanced_accuracy"]):
            assert set(row["per_domain"]) == {"0", "1"}
            assert row["balanced_accuracy"] == pytest.approx(
                (row["per_domain"]["0"] + row["per_domain"]["1"]) / 2)


def test_cli_train_picks_the_extra_source_weight_by_cv(tmp_path: Path) -> None:
    real, sim = _real_and_sim_dirs(tmp_path, 30)
    from assistant.cli import main

    model = tmp_path / "m.json"
    assert main(["classifier", "train", "--data", str(real), "--data", str(sim), "--balance",
                 "--features", "upward", "--extra-weight", "1", "3", "--stride", "1",
                 "--out", str(model)]) == 0
    doc = json.loads(model.read_text())
    scores = doc["meta"]["grouped_cv"]["best_per_kind"]
    assert set(scores) == {"upward x1", "upward x3"}
    chosen = max(scores, key=scores.get)
    assert doc["meta"]["extra_weight"] == float(chosen.split("x")[1])
    # The factor really reaches the fit: the simulated rows' weight is the real rows' times it.
    one = tmp_path / "one.json"
    assert main(["classifier", "train", "--data", str(real), "--data", str(sim), "--balance",
                 "--features", "upward", "--extra-weight", "3", "--stride", "1",
                 "--out", str(one)]) == 0
    three = StairClassifier.load(one)
    assert json.loads(one.read_text())["meta"]["extra_weight"] == 3.0
    base = tmp_path / "base.json"
    assert main(["classifier", "train", "--data", str(real), "--data", str(sim), "--balance",
                 "--features", "upward", "--stride", "1", "--out", str(base)]) == 0
    plain = StairClassifier.load(base)
    assert plain.meta["extra_weight"] == 1.0
    x = np.vstack([m.support_vectors for m in plain.machines])
    assert not np.allclose(three.decision_function(x), plain.decision_function(x))


def test_bad_profile_files_are_reported(tmp_path: Path) -> None:
    p = tmp_path / "x.csv"
    p.write_text("1,2,3\n")
    with pytest.raises(ImportFormatError, match="expected 379"):
        cmd.load_profile_file(p)
    row = ",".join(["1.0"] * 376 + ["1", "1", "0"])
    p.write_text(row + "\n")
    with pytest.raises(ImportFormatError, match="not one-hot"):
        cmd.load_profile_file(p)
    with pytest.raises(ImportFormatError, match="no profile files"):
        cmd.load_profile_dir(tmp_path / "empty" if (tmp_path / "empty").mkdir() is None
                             else tmp_path)


@pytest.mark.slow
def test_real_profiles_held_out_by_sequence_beat_the_raw_baseline() -> None:
    """Nested leave-one-sequence-out on the 10 real sequences, 'structure' features, training
    on every 8th row (consecutive rows are near-duplicates; every 4th row reads 0.83, every 8th
    0.80, in a third of the time)."""
    seqs = cmd.load_profile_dir(real_data("stair-profiles"))
    f, y, g = cmd.featurize(seqs, "structure")
    res = leave_one_sequence_out(f, y, g, feature_kind="structure", train_stride=8)
    # The plain RBF SVM on the raw 376 values reaches about 0.60 with whole files held out;
    # 'steps' reached 0.77 and 'structure' 0.81 at stride 3 (issue 5 target 0.90, not met).
    assert res["accuracy"] > 0.76
    per_class = np.diag(res["confusion"]) / res["confusion"].sum(axis=1)
    assert per_class.min() > 0.65


def test_export_sim_columns_writes_labelled_full_columns(tmp_path: Path) -> None:
    """Full depth columns of simulated frames, in the real profile-file format, labelled from
    the truth boxes (a column through the flight is 'down', one beside it may be flat)."""
    paths = cmd.export_sim_columns(tmp_path, [0], ("approach-down",), frames_per_walk=2,
                                   columns=(0.5, 0.02))
    assert len(paths) == 1 and paths[0].name == "col-oakd-helmet-approach-down-0.txt.xz"
    x, y = cmd.load_profile_file(paths[0])
    assert x.shape == (4, 376) and set(y.tolist()) <= {1, 2}
    assert np.isfinite(x).mean() > 0.5 and (x[np.isfinite(x)] > 0).all()
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["columns"] == [0.5, 0.02] and man["files"] == [paths[0].name]


def test_temperature_scaling_recovers_a_known_temperature_and_keeps_the_labels(
        tmp_path: Path) -> None:
    from assistant.detect.classifier import fit_temperature, softmax_probabilities

    rng = np.random.default_rng(4)
    d = rng.normal(0, 2.0, (1500, 3))
    p_true = softmax_probabilities(d, 0.5)  # labels drawn from softmax(d / 0.5)
    y = (rng.random((len(d), 1)) > np.cumsum(p_true, axis=1)).sum(axis=1)
    assert abs(fit_temperature(d, y) - 0.5) < 0.1
    x, yb = _blobs()
    clf = StairClassifier.fit(x, yb, C=1.0, gamma=0.3, feature_kind="shape")
    hot = dataclasses.replace(clf, temperature=0.3)
    pa, pb = clf.predict_proba(x), hot.predict_proba(x)
    assert np.allclose(pa.sum(axis=1), 1.0) and np.array_equal(pa.argmax(1), pb.argmax(1))
    assert pb.max(axis=1).mean() > pa.max(axis=1).mean()  # a lower temperature is sharper
    hot.save(tmp_path / "m.json")
    assert StairClassifier.load(tmp_path / "m.json").temperature == 0.3


def test_out_of_fold_decisions_never_see_their_group() -> None:
    from assistant.detect.classifier import out_of_fold_decisions

    x, y = _blobs(n=30)
    g = np.tile(np.arange(6), 15)
    oof = out_of_fold_decisions(x, y, g, C=1.0, gamma=0.3, n_splits=3, feature_kind="shape")
    assert oof.shape == (len(y), 3) and np.isfinite(oof).all()
    assert np.mean(oof.argmax(1) == y) > 0.8


def test_classify_sets_the_calibrated_posterior_of_a_candidate() -> None:
    clf = StairClassifier.load(DEFAULT_MODEL_PATH)
    z = np.linspace(1.0, 6.0, 120)[::-1].copy()
    cand = StairCandidate(np.zeros((2, 4)), (10.0, 0.0, 10.0, 119.0), (0, 0, 20, 119), z)
    out = clf.classify(cand)
    assert out.class_probs is not None and abs(sum(out.class_probs) - 1.0) < 1e-9
    assert out.label == LABELS[int(np.argmax(out.class_probs))]
    assert out.score == max(out.class_probs)


def _up_flight(n: int = 6, riser: float = 0.17, tread: float = 0.3, width: float = 1.2,
               y0: float = 3.0) -> StaircaseTruth:
    """An ascending flight along +y from y = y0 (world x right, z up), steps' edges as the
    simulator writes them."""
    from assistant.sensing.simulate.scene import Placement, step_truth

    place = Placement((0.0, y0, 0.0), 0.0)
    steps = tuple(step_truth(place, -width / 2, width / 2, (i - 1) * tread, i * riser, riser,
                             i * tread, tread, width) for i in range(1, n + 1))
    return StaircaseTruth(id=0, kind="fixed", direction="up", steps=steps, riser_m=riser,
                          tread_m=tread, width_m=width)


def _camera_and_pose(height_m: float = 1.6, pitch_deg: float = 20.0
                     ) -> tuple[CameraModel, np.ndarray]:
    cam = CameraModel(fx=450.0, fy=450.0, cx=320.0, cy=200.0, width=640, height=400)
    p = np.radians(pitch_deg)
    T = np.eye(4)
    T[:3, 0] = (1.0, 0.0, 0.0)
    T[:3, 1] = (0.0, -np.sin(p), -np.cos(p))  # image down
    T[:3, 2] = (0.0, np.cos(p), -np.sin(p))  # forward, below the horizon
    T[:3, 3] = (0.0, 0.0, height_m)
    return cam, T


def _column_depth(cam: CameraModel, T: np.ndarray, st: StaircaseTruth, u: float,
                  n: int = 376) -> np.ndarray:
    """Exact depth (camera z) along image column ``u``, top first: the nearest of the floor
    (z = 0) and the flight's risers and treads."""
    v = np.linspace(0.0, cam.height - 1.0, n)
    rays = np.stack([np.full(n, (u - cam.cx) / cam.fx), (v - cam.cy) / cam.fy, np.ones(n)], 1)
    d = rays @ T[:3, :3].T  # world direction per unit camera depth
    c = T[:3, 3]
    best = np.full(n, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -c[2] / d[:, 2]
        best = np.where((t > 0), t, best)
        for s in st.steps:
            rc = s.corners_world[:4]
            x0, x1 = rc[:, 0].min(), rc[:, 0].max()
            yr, z0, z1 = rc[0, 1], rc[:, 2].min(), rc[:, 2].max()
            tc = s.corners_world[4:]
            ya, yb = tc[:, 1].min(), tc[:, 1].max()
            # the riser (plane y = yr, z0..z1) and the tread (plane z = z1, ya..yb)
            for t, axis, lo, hi in (((yr - c[1]) / d[:, 1], 2, z0, z1),
                                    ((z1 - c[2]) / d[:, 2], 1, ya, yb)):
                q = c + t[:, None] * d
                hit = ((t > 0) & (q[:, axis] >= lo) & (q[:, axis] <= hi)
                       & (q[:, 0] >= x0) & (q[:, 0] <= x1))
                best = np.where(hit & (t < best), t, best)
    return best


def test_flight_samples_are_the_treads_and_risers_only() -> None:
    st = _up_flight()
    pts = np.array([
        [0.0, 3.15, 0.17],  # first tread
        [0.0, 3.0, 0.08],  # first riser
        [0.2, 4.35, 0.85],  # fifth tread
        [0.0, 2.0, 0.0],  # floor a metre before the flight
        [0.0, 3.45, 0.70],  # half a metre above the second tread
        [0.9, 3.45, 0.34],  # at tread height beside the flight (a side wall or floor there)
        [np.nan, np.nan, np.nan],  # invalid depth
    ])
    on, step = cmd.flight_samples(pts, st, 0.03)
    assert on.tolist() == [True, True, True, False, False, False, False]
    assert step[0] == 1 and step[2] == 5  # the stretches between edges 1-2 and 5-6


def test_midline_label_reads_what_the_profile_crosses() -> None:
    """A column through the flight is 'up'; one beside it (floor only) and one that sees only
    the floor before the flight are not stairs, whatever box the candidate had."""
    st = _up_flight()
    cam, T = _camera_and_pose()
    mid = (cam.cx, 0.0, cam.cx, cam.height - 1.0)
    through = _column_depth(cam, T, st, cam.cx)
    assert np.isfinite(through).mean() > 0.8  # the top rows see the sky
    assert cmd.midline_label(through, mid, cam, T, [st]) == 0
    side = (600.0, 0.0, 600.0, cam.height - 1.0)
    assert cmd.midline_label(_column_depth(cam, T, st, 600.0), side, cam, T, [st]) == 2
    cam2, T2 = _camera_and_pose(pitch_deg=70.0)  # looking at the floor at the walker's feet
    near = _column_depth(cam2, T2, st, cam2.cx)
    assert cmd.midline_label(near, mid, cam2, T2, [st]) == 2
    assert cmd.midline_label(through, mid, cam, T, []) == 2


def test_cli_train_extra_stride_keeps_every_simulated_row(tmp_path: Path) -> None:
    real, sim = _real_and_sim_dirs(tmp_path, 6)
    from assistant.cli import main

    model = tmp_path / "m.json"
    assert main(["classifier", "train", "--data", str(real), "--data", str(sim), "--balance",
                 "--features", "upward", "--stride", "3", "--extra-stride", "1",
                 "--out", str(model)]) == 0
    meta = json.loads(model.read_text())["meta"]
    rows = {Path(f["file"]).parent.name: f["rows_used"] for f in meta["data_files"]}
    assert rows == {"real": 3, "sim": 6}
    assert meta["row_stride"] == 3 and meta["extra_row_stride"] == 1


def test_sensor_column_is_not_standardised_and_is_appended_at_prediction(
        tmp_path: Path) -> None:
    x, y = _blobs(n=30, d=4)
    dom = np.tile([0.0, 1.0], len(y) // 2)
    lam = 2.0
    f = np.column_stack([x, lam * dom])
    clf = StairClassifier.fit(f, y, C=1.0, gamma=0.25, feature_kind="upward", n_unscaled=1)
    assert clf.scaler_mean[-1] == 0.0 and clf.scaler_scale[-1] == 1.0
    # the column's support-vector values are the raw 0 / lambda
    assert set(np.unique(np.concatenate([m.support_vectors[:, -1] for m in clf.machines]))) \
        <= {0.0, lam}
    clf = dataclasses.replace(clf, domain_value=lam)
    jpath, _ = clf.save(tmp_path / "m.json")
    back = StairClassifier.load(jpath)
    assert back.domain_value == lam
    prof = np.linspace(6.0, 1.5, 376)
    plain = StairClassifier.fit(np.array([cmd.profile_features(p, "upward") for p in
                                          [prof * s for s in np.linspace(0.5, 2, 9)]]),
                                np.arange(9) % 3, C=1.0, gamma=0.1, feature_kind="upward")
    with_col = dataclasses.replace(plain, domain_value=0.5)
    assert plain.features(prof).size == 10 and with_col.features(prof).size == 11
    assert with_col.features(prof)[-1] == 0.5


def test_upward_knee_model_zeroes_its_knee_block_on_the_real_camera(tmp_path: Path) -> None:
    # The knee block of ``upward_knee`` is measured on the pipeline's sensor only: training
    # puts zeros there for the first --data directory (the real profile set), and a model's
    # features(..., sensor="real") (eval --sensor real) does the same; the pipeline's calls
    # (classify) measure it.
    from assistant.cli import main
    from assistant.detect.profile import KNEE_LENGTH, UPWARD_LENGTH

    real, sim = _real_and_sim_dirs(tmp_path, n_sim=9)
    model = tmp_path / "m.json"
    assert main(["classifier", "train", "--data", str(real), "--data", str(sim), "--balance",
                 "--features", "upward_knee", "--stride", "3", "--out", str(model)]) == 0
    meta = json.loads(model.read_text())["meta"]
    assert meta["sensors"] == {str(real): "real", str(sim): "pipeline"}
    clf = StairClassifier.load(model)
    assert clf.feature_kind == "upward_knee"
    # the standardised training rows: the real rows' knee block is the same constant
    f_real = np.array([cmd.profile_features(r, "upward_knee", sensor="real")
                       for _, x, _ in cmd.load_profile_dir(real) for r in x])
    assert not f_real[:, UPWARD_LENGTH:].any()
    prof = cmd.load_profile_dir(sim)[0][1][0]
    fp, fr = clf.features(prof), clf.features(prof, sensor="real")
    assert fp.size == fr.size == UPWARD_LENGTH + KNEE_LENGTH
    assert fp[UPWARD_LENGTH:].any() and not fr[UPWARD_LENGTH:].any()
    assert np.allclose(fp[:UPWARD_LENGTH], fr[:UPWARD_LENGTH])
    out = tmp_path / "eval.json"
    assert main(["classifier", "eval", "--data", str(real), "--json", str(out), "--model",
                 str(model), "--sensor", "real"]) == 0
    assert json.loads(out.read_text())["sensor"] == "real"
    with_col = dataclasses.replace(clf, domain_value=0.5)
    assert with_col.features(prof)[-1] == 0.5 and with_col.features(prof, sensor="real")[-1] == 0


def test_upward_knee_qs_model_carries_the_pipeline_sensors_disparity_step(tmp_path: Path) -> None:
    # upward_knee_qs (session 13): the spikes of the pipeline's rows discount the OAK-D's
    # disparity quantisation; the model stores the step it was trained with and classifies
    # pipeline profiles with it; a model without it is refused, not silently run with 0.
    from assistant.cli import main
    from assistant.detect.profile import STEP_LENGTH, UPWARD_LENGTH

    real, sim = _real_and_sim_dirs(tmp_path, n_sim=9)
    model = tmp_path / "m.json"
    assert main(["classifier", "train", "--data", str(real), "--data", str(sim), "--balance",
                 "--features", "upward_knee_qs", "--stride", "3", "--out", str(model)]) == 0
    clf = StairClassifier.load(model)
    step = clf.meta["inv_depth_step"]
    assert step == pytest.approx(cmd.oakd_inv_depth_step()) and 0.003 < step < 0.005
    prof = cmd.load_profile_dir(sim)[0][1][0]
    assert np.array_equal(clf.features(prof),
                          cmd.profile_features(prof, "upward_knee_qs", inv_depth_step=step))
    assert np.array_equal(clf.features(prof, sensor="real"),
                          cmd.profile_features(prof, "upward_knee", sensor="real"))
    assert clf.features(prof).size == UPWARD_LENGTH + 4 and STEP_LENGTH == 2
    bare = dataclasses.replace(clf, meta={k: v for k, v in clf.meta.items()
                                          if k != "inv_depth_step"})
    with pytest.raises(ModelError, match="inv_depth_step"):
        bare.features(prof)


def test_cli_train_smoothed_copies_train_in_their_source_group_and_are_never_scored(
        tmp_path: Path) -> None:
    # --augment-smoothed: every simulated profile gets a smoothed copy, featurised as the real
    # sensor's (knee block zero), in its source file's CV group, never scored by the CV.
    from assistant.cli import main
    from assistant.detect.profile import UPWARD_LENGTH, smooth_inverse_depth

    real, sim = _real_and_sim_dirs(tmp_path, n_sim=9)
    sims = cmd.load_profile_dir(sim)
    copies = cmd.smoothed_copies(sims, 11)
    assert [n for n, _, _ in copies] == [f"{n}~smoothed11" for n, _, _ in sims]
    assert all(np.array_equal(y0, y1) for (_, _, y0), (_, _, y1) in zip(sims, copies, strict=True))
    assert np.allclose(copies[0][1][3], smooth_inverse_depth(sims[0][1][3], 11), equal_nan=True)
    model = tmp_path / "m.json"
    args = ["classifier", "train", "--data", str(real), "--data", str(sim), "--balance",
            "--features", "upward_knee", "--stride", "3", "--extra-stride", "1",
            "--cv-score", "domains", "--cv-split", "stratified"]
    assert main(args + ["--augment-smoothed", "11", "--out", str(model)]) == 0
    doc = json.loads(model.read_text())
    aug = doc["meta"]["augment_smoothed"]
    assert aug["window_rows"] == 11 and aug["sensor"] == "real" and aug["rows"] == 27
    plain = tmp_path / "plain.json"
    assert main(args + ["--out", str(plain)]) == 0
    pdoc = json.loads(plain.read_text())
    assert pdoc["meta"]["augment_smoothed"] is None
    assert doc["meta"]["n_train"] == pdoc["meta"]["n_train"] + 27
    # the copies are never validated: the CV table's domains are the real and simulated ones
    for row in doc["meta"]["grouped_cv"]["table"]:
        if np.isfinite(row["balanced_accuracy"]):
            assert set(row["per_domain"]) == {"0", "1"}
    # the copies enter the fit as real-sensor rows: with them, the real rows' knee-block column
    # (zero) is shared by more rows, so its scaler mean moves towards zero
    clf, clf0 = StairClassifier.load(model), StairClassifier.load(plain)
    assert np.all(np.abs(clf.scaler_mean[UPWARD_LENGTH:])
                  < np.abs(clf0.scaler_mean[UPWARD_LENGTH:]))


def test_requantised_copies_are_the_oakd_view_of_each_file_and_reproducible(
        tmp_path: Path) -> None:
    from assistant.detect.profile import requantise_disparity

    real, _ = _real_and_sim_dirs(tmp_path, n_sim=3)
    seqs = cmd.load_profile_dir(real)
    a, b = cmd.requantised_copies(seqs), cmd.requantised_copies(seqs)
    assert [n for n, _, _ in a] == [f"{n}~oakd" for n, _, _ in seqs]
    for (_, x0, y0), (_, x1, y1), (_, x2, _) in zip(seqs, a, b, strict=True):
        assert np.array_equal(y0, y1) and x1.shape == x0.shape
        assert np.array_equal(x1, x2, equal_nan=True)  # seeded per file
    # the first file's first row is requantise_disparity with the file's generator
    want = requantise_disparity(seqs[0][1][0], cmd.oakd_fx_baseline_px_m(), noise_px=0.1,
                                rng=np.random.default_rng(611))
    assert np.array_equal(a[0][1][0], want, equal_nan=True)


def test_sensor_moments_are_class_balanced_and_keep_a_zero_block_zero() -> None:
    rng = np.random.default_rng(3)
    # class 0: 900 rows around 0, class 1: 100 rows around 10; within-class sd 1 and 3
    y = np.repeat([0, 1], [900, 100])
    x = np.column_stack([np.where(y == 0, 0.0, 10.0) + rng.normal(0, 1, y.size)
                         * np.where(y == 0, 1.0, 3.0), np.zeros(y.size)])
    loc, scale = sensor_moments(x, y)
    # the pooled mean would be ~1.0; the class-balanced location is the classes' midpoint
    assert loc[0] == pytest.approx(5.0, abs=0.3)
    assert scale[0] == pytest.approx(np.sqrt((1.0 + 9.0) / 2), rel=0.1)
    assert loc[1] == 0.0 and scale[1] == 1.0  # a block that is zero on a sensor stays zero
    with pytest.raises(ValueError, match="n >= 1"):
        sensor_moments(np.zeros((0, 2)), np.zeros(0, int))


def test_standardise_by_sensor_fits_each_sensor_on_its_training_rows_only() -> None:
    rng = np.random.default_rng(4)
    n = 300
    y = rng.integers(0, 3, n)
    sensor = np.repeat([0, 1], n // 2)
    # the two sensors read the same scene on different scales (offset 25, 10x spread)
    x = (y[:, None] + rng.normal(0, 0.3, (n, 2))) * np.where(sensor == 1, 10.0, 1.0)[:, None]
    x[sensor == 1] += 25.0
    fit = np.ones(n, bool)
    fit[:20] = False  # "held out" rows of sensor 0
    out, mom = standardise_by_sensor(x, y, sensor, fit)
    for s in (0, 1):
        loc, scale = sensor_moments(x[(sensor == s) & fit], y[(sensor == s) & fit])
        np.testing.assert_allclose(mom[s][0], loc)
        np.testing.assert_allclose(out[sensor == s], (x[sensor == s] - loc) / scale)
    # after it, the sensors' class means agree (they differ by 25 and a factor 10 before)
    for k in range(3):
        a, b = out[(sensor == 0) & (y == k)].mean(0), out[(sensor == 1) & (y == k)].mean(0)
        np.testing.assert_allclose(a, b, atol=0.25)
    # the rows outside fit_rows never move the moments
    x2 = x.copy()
    x2[:20] = 1e6
    _, mom2 = standardise_by_sensor(x2, y, sensor, fit)
    np.testing.assert_allclose(mom2[0][0], mom[0][0])
    with pytest.raises(ValueError, match="sensor 1 has no row"):
        standardise_by_sensor(x, y, sensor, sensor == 0)


def test_nested_selection_chooses_the_sensor_norm_inside_each_fold(tmp_path: Path) -> None:
    from benchmarks import eval_classifier_selection as ev

    real, sim = _real_and_sim_dirs(tmp_path, 6)
    out = tmp_path / "nested.json"
    assert ev.main(["--data", str(real), "--also-train", str(sim), "--kinds", "upward",
                    "--stride", "1", "--inner", "2", "--cv-score", "domains",
                    "--sensor-norm", "none", "balanced", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["sensor_norms"] == ["none", "balanced"]
    assert len(rep["per_sequence"]) == 6
    for fold in rep["per_sequence"]:
        assert fold["sensor_norm"] in ("none", "balanced")
        keys = fold["inner_balanced_accuracy"]
        assert {"upward norm none", "upward norm balanced"} <= set(keys)
        # the chosen norm is the inner CV's best (ties go to the first, "none")
        best = max(keys.values())
        assert keys[f"upward norm {fold['sensor_norm']}"] == best
        assert fold["sensor_norm"] == "balanced" or keys["upward norm none"] == best
    with pytest.raises(SystemExit):
        ev.main(["--data", str(real), "--kinds", "upward", "--sensor-norm", "balanced",
                 "--json", str(out)])
