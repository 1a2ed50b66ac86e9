"""Up / down / not-stairs recognition of depth profiles by an RBF SVM (Munoz et al. 2016, Sec. 3.4).

Munoz, Rong, Tian, "Depth-aware indoor staircase detection and recognition for the visually
impaired", ICME Workshops 2016: the depth profile along a candidate's midpoint line (Sec. 3.3) is
classified by a support vector machine with a radial-basis-function kernel, one-vs-rest over the
three classes upstairs, downstairs and negatives (corridors). The paper reports 92.7 % accuracy on
a random split of its own data.

Here the SVM is trained with scikit-learn (``sklearn.svm.SVC``, one binary machine per class,
one-vs-rest, balanced class weights), and then only its arrays are kept: feature scaler (mean,
scale), and per class the support vectors, dual coefficients and intercept, plus gamma. They are
saved as NPZ (arrays) + JSON (everything else, including how the model was made), never pickled,
and prediction is plain numpy:

    f_k(x) = sum_i alpha_ki * exp(-gamma * ||s_ki - x||^2) + b_k,   label = argmax_k f_k(x)

which reproduces ``SVC.decision_function`` (tested). Hyper-parameters (C, gamma) are chosen by
cross-validation grouped by sequence (:func:`select_hyperparameters`), never a random row split.
When the training rows come from two sensors (the real profile set and the simulated OAK-D
candidates the pipeline runs on), the CV can score each sensor's balanced accuracy separately
and average them (``domains``), so the choice serves both; scoring all rows together let the
real set's ten sequences pick a near-linear machine that called a third of the held-out
simulated negatives stairs (session 6).

Calibration (session 7): the one-vs-rest decision values are not probabilities. The model keeps
one softmax temperature ``T`` (Guo et al., "On calibration of modern neural networks", ICML 2017,
Sec. 4.2, temperature scaling; the multi-class form of Platt 1999 scaling), fitted by
:func:`fit_temperature` to minimise the negative log-likelihood of *out-of-fold* decision values
(:func:`out_of_fold_decisions`, the same grouped folds as the hyper-parameter search), so that
:meth:`StairClassifier.predict_proba` = softmax(f(x) / T) can be combined over frames by the
temporal filter (:mod:`assistant.track.recognition_filter`). ``T`` rescales all classes alike,
so the arg-max label is unchanged.

File I/O (:meth:`StairClassifier.save` / :meth:`StairClassifier.load`) happens once, when the
pipeline is built; per-frame calls (:meth:`StairClassifier.predict`,
:meth:`StairClassifier.classify`) are pure.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from assistant.detect.profile import FeatureKind, Sensor, profile_features
from assistant.errors import ModelError
from assistant.types import CameraModel, StairCandidate

#: Class names in model order. The real profile set calls "none" "flat".
LABELS: tuple[str, ...] = ("up", "down", "none")
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
DEFAULT_MODEL_PATH = MODELS_DIR / "stair_svm.json"
FORMAT = "stair-svm/1"


#: Hyper-parameter grid of the grouped CV: C, and gamma as a factor of 1 / n_features. It
#: reaches down to strong regularisation (small C, wide kernels): with only three or four
#: sequences per class, smooth boundaries generalise to unseen sequences far better.
DEFAULT_CS: tuple[float, ...] = (0.01, 0.03, 0.1, 0.3, 1.0, 10.0)
DEFAULT_GAMMA_FACTORS: tuple[float, ...] = (0.03, 0.1, 0.3, 1.0, 3.0)


def rbf_kernel(a: np.ndarray, b: np.ndarray, gamma: float) -> np.ndarray:
    """exp(-gamma * ||a_i - b_j||^2) for rows of ``a`` (n, d) and ``b`` (m, d): (n, m)."""
    aa = np.sum(a * a, axis=1)[:, None]
    bb = np.sum(b * b, axis=1)[None, :]
    d2 = np.maximum(aa + bb - 2.0 * (a @ b.T), 0.0)
    return np.exp(-gamma * d2)


@dataclass(frozen=True)
class BinarySvm:
    """One RBF machine of the one-vs-rest set: f(x) = dual_coef . K(support, x) + intercept."""

    support_vectors: np.ndarray  # (n_sv, d), in scaled feature space
    dual_coef: np.ndarray  # (n_sv,)
    intercept: float


@dataclass(frozen=True)
class StairClassifier:
    """A trained one-vs-rest RBF SVM over :data:`LABELS`.

    Attributes
    ----------
    feature_kind : {"raw", "shape", "steps", "structure", "upward", "upward_knee", "invariant",
                    "geometry"}
        Which :func:`~assistant.detect.profile.profile_features` the model expects.
    scaler_mean, scaler_scale : ndarray (d,)
        Standardisation applied before the kernel.
    gamma : float
        RBF width (1 / feature units^2, in scaled space).
    machines : tuple of BinarySvm, one per label
    labels : tuple of str
    meta : dict
        How the model was made (command, data, hyper-parameters, CV scores).
    temperature : float
        Softmax temperature of :meth:`predict_proba` (1 = the plain softmax of the decision
        values; fitted out of fold by :func:`fit_temperature`).
    domain_value : float or None
        Session 8, sensor-aware kernel: when set, the model's last feature is the *sensor
        column* (0 on the real profile set's camera, ``lambda`` on the pipeline's OAK-D, not
        standardised), and :meth:`features` appends this value (the OAK-D's) to every profile.
        Across sensors the RBF kernel is then scaled by exp(-gamma lambda^2): a shared model
        whose rows of the other sensor count less (the kernel form of the feature augmentation
        of Daume III, "Frustratingly easy domain adaptation", ACL 2007, Sec. 4). None: no
        sensor column (models before session 8).
    """

    feature_kind: FeatureKind
    scaler_mean: np.ndarray
    scaler_scale: np.ndarray
    gamma: float
    machines: tuple[BinarySvm, ...]
    labels: tuple[str, ...] = LABELS
    meta: dict = field(default_factory=dict)
    temperature: float = 1.0
    domain_value: float | None = None

    # ------------------------------------------------------------------ training
    @classmethod
    def fit(cls, features: np.ndarray, y: np.ndarray, *, C: float, gamma: float,
            feature_kind: FeatureKind, meta: dict | None = None,
            sample_weight: np.ndarray | None = None, return_sklearn: bool = False,
            n_unscaled: int = 0) -> Any:
        """Train on ``features`` (n, d) with integer labels ``y`` (n,) indexing :data:`LABELS`.

        ``sample_weight`` (n,) scales each sample's C (e.g. to balance two data sources).
        The last ``n_unscaled`` columns are not standardised (the sensor column,
        :attr:`domain_value`).
        Returns the classifier, or ``(classifier, [sklearn SVC per label])`` when
        ``return_sklearn`` (for tests that compare the numpy path with sklearn).
        """
        from sklearn.svm import SVC  # training only; prediction never imports sklearn

        x = np.asarray(features, dtype=np.float64)
        y = np.asarray(y)
        mean = x.mean(axis=0)
        scale = x.std(axis=0)
        scale = np.where(scale > 1e-12, scale, 1.0)
        if n_unscaled:
            mean[-n_unscaled:], scale[-n_unscaled:] = 0.0, 1.0
        xs = (x - mean) / scale
        machines, models = [], []
        for k in range(len(LABELS)):
            target = (y == k).astype(int)
            if target.min() == target.max():
                what = "absent" if target.max() == 0 else "alone"
                raise ValueError(f"class {LABELS[k]!r} is {what} in the training data; "
                                 "one-vs-rest needs both sides")
            m = SVC(C=C, kernel="rbf", gamma=gamma, class_weight="balanced")
            m.fit(xs, target, sample_weight=sample_weight)
            # sklearn: decision_function > 0 means classes_[1] (= 1, "is class k").
            machines.append(BinarySvm(np.asarray(m.support_vectors_, dtype=np.float64),
                                      np.asarray(m.dual_coef_[0], dtype=np.float64),
                                      float(m.intercept_[0])))
            models.append(m)
        clf = cls(feature_kind, mean, scale, float(gamma), tuple(machines), LABELS,
                  dict(meta or {}) | {"C": C, "gamma": gamma, "n_train": int(len(y))})
        return (clf, models) if return_sklearn else clf

    # ------------------------------------------------------------------ prediction
    def decision_function(self, features: np.ndarray) -> np.ndarray:
        """One-vs-rest decision values (n, n_labels), numpy only."""
        x = np.atleast_2d(np.asarray(features, dtype=np.float64))
        if x.shape[1] != self.scaler_mean.size:
            raise ModelError(f"model expects {self.scaler_mean.size} features "
                             f"({self.feature_kind!r}), got {x.shape[1]}")
        xs = (x - self.scaler_mean) / self.scaler_scale
        out = np.empty((xs.shape[0], len(self.machines)))
        for k, m in enumerate(self.machines):
            out[:, k] = rbf_kernel(xs, m.support_vectors, self.gamma) @ m.dual_coef + m.intercept
        return out

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        """Calibrated class posteriors (n, n_labels): softmax of the decision values divided by
        :attr:`temperature`."""
        return softmax_probabilities(self.decision_function(features), self.temperature)

    def predict(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Labels (n,) of str and scores (n,) in [0, 1] (the calibrated posterior,
        :meth:`predict_proba`, at the winning class)."""
        p = self.predict_proba(features)
        k = np.argmax(p, axis=1)
        return np.asarray(self.labels, dtype=object)[k], p[np.arange(len(k)), k]

    def features(self, profile_m: np.ndarray, *, camera: CameraModel | None = None,
                 rows_px: np.ndarray | None = None, cols_px: np.ndarray | None = None,
                 gravity_cam: np.ndarray | None = None,
                 sensor: Sensor = "pipeline") -> np.ndarray:
        """The feature vector this model expects for one profile (with the sensor column of
        the pipeline's camera, :attr:`domain_value`, when the model has one). ``sensor``: the
        camera the profile comes from, the pipeline's (default) or the real profile set's
        (``"real"``: its sensor column is 0, and the sensor-specific block of ``upward_knee``
        is zero)."""
        f = self._profile_features(profile_m, camera=camera, rows_px=rows_px, cols_px=cols_px,
                                   gravity_cam=gravity_cam, sensor=sensor)
        if self.domain_value is None:
            return f
        return np.append(f, self.domain_value if sensor == "pipeline" else 0.0)

    def _profile_features(self, profile_m: np.ndarray, *, camera: CameraModel | None,
                          rows_px: np.ndarray | None, cols_px: np.ndarray | None,
                          gravity_cam: np.ndarray | None,
                          sensor: Sensor = "pipeline") -> np.ndarray:
        if self.feature_kind == "geometry":
            if camera is None or rows_px is None:
                raise ModelError("this model uses gravity-frame features: pass the candidate with "
                                 "its camera model (classify(candidate, camera, gravity_cam))")
            return profile_features(profile_m, "geometry", rows_px=rows_px, cols_px=cols_px,
                                    fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy,
                                    gravity_cam=gravity_cam)
        if self.feature_kind == "upward_knee_qs":
            step = self.meta.get("inv_depth_step")
            if sensor == "pipeline" and step is None:
                raise ModelError("this upward_knee_qs model has no inv_depth_step in its meta "
                                 "(the pipeline sensor's inverse-depth resolution, 1/m): "
                                 "retrain it with `assistant classifier train`")
            return profile_features(profile_m, self.feature_kind, sensor=sensor,
                                    inv_depth_step=step)
        return profile_features(profile_m, self.feature_kind, sensor=sensor)

    def classify(self, candidate: StairCandidate | np.ndarray, camera: CameraModel | None = None,
                 gravity_cam: np.ndarray | None = None) -> StairCandidate | tuple[str, float]:
        """Label one candidate (returns a copy with ``label`` / ``score`` / ``class_probs``
        set), or one bare profile (returns ``(label, score)``)."""
        if isinstance(candidate, StairCandidate):
            rows = cols = None
            prof = np.asarray(candidate.profile_m, dtype=np.float64)
            if camera is not None:
                u0, v0, u1, v1 = candidate.midline_px
                t = np.linspace(0.0, 1.0, prof.size)
                cols, rows = u0 + t * (u1 - u0), v0 + t * (v1 - v0)
            f = self.features(prof, camera=camera, rows_px=rows, cols_px=cols,
                              gravity_cam=gravity_cam)
            p = self.predict_proba(f[None, :])[0]
            k = int(np.argmax(p))
            return dataclasses.replace(candidate, label=self.labels[k], score=float(p[k]),
                                       class_probs=tuple(float(v) for v in p))
        f = self.features(np.asarray(candidate, dtype=np.float64))
        lab, sc = self.predict(f[None, :])
        return str(lab[0]), float(sc[0])

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> tuple[Path, Path]:
        """Write ``<stem>.json`` (metadata) and ``<stem>.npz`` (arrays) beside each other."""
        p = Path(path)
        jpath, npath = p.with_suffix(".json"), p.with_suffix(".npz")
        arrays: dict[str, np.ndarray] = {"scaler_mean": self.scaler_mean,
                                         "scaler_scale": self.scaler_scale}
        for k, m in enumerate(self.machines):
            arrays[f"sv_{k}"] = m.support_vectors
            arrays[f"dual_{k}"] = m.dual_coef
        arrays["intercepts"] = np.array([m.intercept for m in self.machines])
        jpath.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(npath, **arrays)
        doc = {"format": FORMAT, "labels": list(self.labels), "feature_kind": self.feature_kind,
               "gamma": self.gamma, "n_features": int(self.scaler_mean.size),
               "temperature": self.temperature, "domain_value": self.domain_value,
               "arrays": npath.name, "meta": self.meta}
        jpath.write_text(json.dumps(doc, indent=2, default=_json_default) + "\n")
        return jpath, npath

    @classmethod
    def load(cls, path: str | Path) -> StairClassifier:
        """Read a model written by :meth:`save` (either file's path, or the common stem)."""
        p = Path(path)
        jpath = p.with_suffix(".json")
        try:
            doc = json.loads(jpath.read_text())
        except FileNotFoundError as exc:
            raise ModelError(f"{jpath}: classifier model not found; train one with "
                             "`assistant classifier train`") from exc
        except json.JSONDecodeError as exc:
            raise ModelError(f"{jpath}: not valid JSON ({exc}); retrain the model") from exc
        if doc.get("format") != FORMAT:
            raise ModelError(f"{jpath}: format {doc.get('format')!r} is not {FORMAT!r}; "
                             "retrain with `assistant classifier train`")
        npath = jpath.with_name(doc.get("arrays", jpath.with_suffix(".npz").name))
        try:
            with np.load(npath, allow_pickle=False) as z:
                arrs = {k: z[k] for k in z.files}
        except FileNotFoundError as exc:
            raise ModelError(f"{npath}: model arrays missing (expected beside {jpath.name})") \
                from exc
        except (ValueError, OSError) as exc:
            raise ModelError(f"{npath}: unreadable model arrays ({exc}); retrain") from exc
        labels = tuple(doc["labels"])
        try:
            machines = tuple(BinarySvm(arrs[f"sv_{k}"].astype(np.float64),
                                       arrs[f"dual_{k}"].astype(np.float64),
                                       float(arrs["intercepts"][k])) for k in range(len(labels)))
            mean, scale = arrs["scaler_mean"], arrs["scaler_scale"]
        except KeyError as exc:
            raise ModelError(f"{npath}: missing array {exc}; retrain the model") from exc
        if mean.size != int(doc["n_features"]) or any(
                m.support_vectors.shape[1] != mean.size for m in machines):
            raise ModelError(f"{npath}: array shapes disagree with {jpath.name}; retrain")
        dv = doc.get("domain_value")
        if dv is not None and (not isinstance(dv, (int, float)) or not math.isfinite(dv)):
            raise ModelError(f"{jpath}: domain_value {dv!r} is not a number; retrain")
        return cls(doc["feature_kind"], mean.astype(np.float64), scale.astype(np.float64),
                   float(doc["gamma"]), machines, labels, dict(doc.get("meta", {})),
                   _temperature(doc, jpath), None if dv is None else float(dv))


def _temperature(doc: dict, jpath: Path) -> float:
    """The model's softmax temperature; models saved before session 7 have none (plain
    softmax, 1.0)."""
    t = doc.get("temperature", 1.0)
    if not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0:
        raise ModelError(f"{jpath}: temperature {t!r} is not a positive number; retrain")
    return float(t)


def softmax_probabilities(decision: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """Row-wise softmax of ``decision`` (n, K) / ``temperature``: (n, K), rows sum to 1."""
    d = np.atleast_2d(np.asarray(decision, dtype=np.float64)) / float(temperature)
    e = np.exp(d - d.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def calibration_weights(y: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Sample weights for :func:`fit_temperature`: the training weights ``w`` (default 1) with
    every class of ``y`` given the same total (the SVM is class-balanced, so its posteriors are
    for a uniform class prior)."""
    out = np.ones(len(y)) if w is None else np.asarray(w, dtype=np.float64).copy()
    for k in np.unique(y):
        sel = y == k
        out[sel] /= out[sel].sum()
    return out


def fit_temperature(decision: np.ndarray, y: np.ndarray,
                    sample_weight: np.ndarray | None = None,
                    bounds: tuple[float, float] = (0.02, 50.0)) -> float:
    """Temperature scaling (Guo et al. 2017, Sec. 4.2): the ``T`` in ``bounds`` minimising the
    (weighted) mean negative log-likelihood of labels ``y`` (n,) under softmax(decision / T),
    ``decision`` (n, K) out-of-fold decision values. A bounded scalar search in log T."""
    from scipy.optimize import minimize_scalar

    d = np.asarray(decision, dtype=np.float64)
    yy = np.asarray(y, dtype=int)
    w = np.ones(len(yy)) if sample_weight is None else np.asarray(sample_weight, np.float64)
    w = w / w.sum()

    def nll(log_t: float) -> float:
        z = d / math.exp(log_t)
        z = z - z.max(axis=1, keepdims=True)
        lse = np.log(np.exp(z).sum(axis=1))
        return float(np.sum(w * (lse - z[np.arange(len(yy)), yy])))

    r = minimize_scalar(nll, bounds=(math.log(bounds[0]), math.log(bounds[1])),
                        method="bounded", options={"xatol": 1e-4})
    return float(math.exp(r.x))


def _fit_fold(features: np.ndarray, y: np.ndarray, rows: np.ndarray, C: float, gamma: float,
              feature_kind: FeatureKind, sample_weight: np.ndarray | None,
              n_unscaled: int = 0) -> StairClassifier | None:
    """The classifier fitted on the training ``rows`` of a fold (their sample weights, if
    any); None when those rows lack one of the classes (such a fold is not scored)."""
    if len(np.unique(y[rows])) < len(LABELS):
        return None
    return StairClassifier.fit(features[rows], y[rows], C=C, gamma=gamma,
                               feature_kind=feature_kind,
                               sample_weight=None if sample_weight is None
                               else sample_weight[rows], n_unscaled=n_unscaled)


#: How the grouped CV splits its sequences into folds: ``"group"`` (sessions 2-9:
#: ``GroupKFold``, folds balanced by row count only) or ``"stratified"`` (session 10:
#: ``StratifiedGroupKFold``, folds that also keep each class's share of rows).
CV_SPLITS: tuple[str, ...] = ("group", "stratified")


def group_folds(y: np.ndarray, groups: np.ndarray, n_splits: int, split: str = "group"
                ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Folds (train rows, validation rows) that hold whole groups (sequences) out.

    ``split="group"``: ``GroupKFold(n_splits)``, which balances the folds' row counts only.
    On the real profile set every sequence holds one class and a class has only two to four
    sequences, so it can put all of a class's sequences in one fold (held out open1: downst1-3
    together); that fold's training side then has no real example of the class, its real score
    is near chance whatever (C, gamma), and the grid search follows noise (session 10 found this
    behind the C = 0.01 choices of sessions 6 and 9). ``split="stratified"``:
    ``StratifiedGroupKFold(n_splits)`` (no shuffle, deterministic), which assigns groups to
    folds so each fold's class shares stay close to the whole set's (Kohavi 1995, "A study of
    cross-validation and bootstrap for accuracy estimation and model selection", IJCAI, Sec. 5:
    stratified CV lowers the variance of the estimate), so each class's sequences are spread
    over the folds. ``n_splits <= 0``: leave one group out (either split).

    Raises
    ------
    ValueError
        For an unknown ``split``, or fewer than two groups.
    """
    from sklearn.model_selection import GroupKFold, LeaveOneGroupOut, StratifiedGroupKFold

    if split not in CV_SPLITS:
        raise ValueError(f"split is {split!r}; expected one of {CV_SPLITS}")
    n_groups = len(np.unique(groups))
    if n_groups < 2:
        raise ValueError("grouped CV needs at least two sequences")
    if n_splits <= 0:
        splitter: Any = LeaveOneGroupOut()
    elif split == "stratified":
        splitter = StratifiedGroupKFold(n_splits=min(n_splits, n_groups))
    else:
        splitter = GroupKFold(n_splits=min(n_splits, n_groups))
    dummy = np.zeros((len(y), 1))
    return [(tr, te) for tr, te in splitter.split(dummy, y, groups)]


def out_of_fold_decisions(features: np.ndarray, y: np.ndarray, groups: np.ndarray, *, C: float,
                          gamma: float, n_splits: int = 3, feature_kind: FeatureKind = "steps",
                          sample_weight: np.ndarray | None = None,
                          n_unscaled: int = 0, split: str = "group") -> np.ndarray:
    """Decision values (n, K) of every row from a model that never saw its group:
    :func:`group_folds` (``n_splits``, ``split``) over ``groups`` (the folds of
    :func:`select_hyperparameters`), one fit per fold at (C, gamma). Rows of a fold whose
    training side lacks a class are NaN."""
    out = np.full((len(y), len(LABELS)), np.nan)
    for tr, te in group_folds(y, groups, max(n_splits, 1), split):
        clf = _fit_fold(features, y, tr, C, gamma, feature_kind, sample_weight, n_unscaled)
        if clf is not None:
            out[te] = clf.decision_function(features[te])
    return out


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# ---------------------------------------------------------------------------------------------
# Grouped model selection and evaluation
# ---------------------------------------------------------------------------------------------

def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray, n: int = 3) -> np.ndarray:
    """(n, n) counts, rows = truth, columns = prediction."""
    cm = np.zeros((n, n), dtype=np.int64)
    np.add.at(cm, (np.asarray(y_true, int), np.asarray(y_pred, int)), 1)
    return cm


def balanced_accuracy(cm: np.ndarray) -> float:
    rows = cm.sum(axis=1)
    ok = rows > 0
    return float(np.mean(np.diag(cm)[ok] / rows[ok]))


def worst_class_accuracy(cm: np.ndarray) -> float:
    """The lowest per-class accuracy (recall) of a confusion matrix (rows = truth), over the
    classes present: the score of a grid point under ``class_score="min"``."""
    rows = cm.sum(axis=1)
    ok = rows > 0
    return float(np.min(np.diag(cm)[ok] / rows[ok]))


#: Per-sensor standardisations of :func:`sensor_moments` (session 17): ``"none"`` (one scaler
#: over all rows, as before) or ``"balanced"`` (each sensor's class-balanced moments).
SENSOR_NORMS: tuple[str, ...] = ("none", "balanced")


def sensor_moments(features: np.ndarray, y: np.ndarray, n_classes: int = len(LABELS)
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Class-balanced location and scale of one sensor's feature columns (session 17).

    The location is the mean of the per-class means and the scale the square root of the mean
    of the per-class variances (the pooled within-class standard deviation, every class
    weighted equally), over the classes present. Standardising each sensor's rows by its own
    moments is first- and second-order (diagonal) moment matching between the sensors, the
    diagonal case of CORAL (Sun, Feng, Saenko, "Return of frustratingly easy domain
    adaptation", AAAI 2016, Sec. 3, eq. 1: align the source's second-order statistics to the
    target's), made per class-balanced statistics so that the sensors' different class
    shares (the simulated candidates hold 7 % "down", the real set 26 %) do not move the
    location. Why it matters here: the spike rate of :func:`~assistant.detect.profile.step_features`
    reads 25-28 per 100 rows on the OAK-D's quantised disparity and 0.5-2 on the real set's
    smooth depth, so one scaler over both sensors makes that column a sensor indicator whose
    within-real spread (flat 0.55, stairs 1.5) shrinks to under 0.1 standard deviations.

    Parameters
    ----------
    features : ndarray (n, d)
        One sensor's training rows.
    y : ndarray (n,) int
        Their labels (indices into :data:`LABELS`).
    n_classes : int
        Number of classes.

    Returns
    -------
    location, scale : ndarray (d,) each
        A column constant within every class gets scale 1 (and the constant's class-balanced
        mean as location), so a block that is zero on a sensor (the knee block of
        ``upward_knee`` on the real set) stays zero.

    Raises
    ------
    ValueError
        If ``features`` has no rows or ``y`` does not match it.
    """
    x = np.asarray(features, dtype=np.float64)
    y = np.asarray(y, int)
    if x.ndim != 2 or x.shape[0] == 0 or y.shape != (x.shape[0],):
        raise ValueError(f"sensor_moments needs (n, d) features with n >= 1 and (n,) labels; "
                         f"got {x.shape} and {y.shape}")
    present = [k for k in range(n_classes) if np.any(y == k)]
    loc = np.mean([x[y == k].mean(axis=0) for k in present], axis=0)
    var = np.mean([x[y == k].var(axis=0) for k in present], axis=0)
    scale = np.sqrt(var)
    return loc, np.where(scale > 1e-9, scale, 1.0)


def standardise_by_sensor(features: np.ndarray, y: np.ndarray, sensor: np.ndarray,
                          fit_rows: np.ndarray) -> tuple[np.ndarray, dict[int, tuple]]:
    """Each sensor's rows standardised by its own :func:`sensor_moments`, fitted on
    ``fit_rows`` of that sensor only (session 17).

    Parameters
    ----------
    features : ndarray (n, d)
    y : ndarray (n,) int
        Labels; only those of ``fit_rows`` are used.
    sensor : ndarray (n,) int
        The sensor of every row (e.g. 0 real profile set, 1 the pipeline's OAK-D).
    fit_rows : ndarray (n,) bool
        The rows whose moments are fitted (the training side; never a held-out row).

    Returns
    -------
    standardised features (n, d), and ``{sensor: (location, scale)}`` to apply to new rows of
    that sensor as ``(x - location) / scale``.

    Raises
    ------
    ValueError
        If a sensor present in ``sensor`` has no row in ``fit_rows``.
    """
    x = np.asarray(features, dtype=np.float64)
    sensor = np.asarray(sensor, int)
    fit_rows = np.asarray(fit_rows, bool)
    out = np.empty_like(x)
    moments: dict[int, tuple] = {}
    for s in np.unique(sensor):
        rows = sensor == s
        fit = rows & fit_rows
        if not fit.any():
            raise ValueError(f"sensor {int(s)} has no row to fit its moments on; every sensor "
                             "to be standardised needs training rows")
        loc, scale = sensor_moments(x[fit], np.asarray(y)[fit])
        out[rows] = (x[rows] - loc) / scale
        moments[int(s)] = (loc, scale)
    return out, moments


def _predict_idx(clf: StairClassifier, f: np.ndarray) -> np.ndarray:
    return np.argmax(clf.decision_function(f), axis=1)


def select_hyperparameters(features: np.ndarray, y: np.ndarray, groups: np.ndarray, *,
                           Cs: Sequence[float] = DEFAULT_CS,
                           gamma_factors: Sequence[float] = DEFAULT_GAMMA_FACTORS,
                           n_splits: int = 3, feature_kind: FeatureKind = "steps",
                           sample_weight: np.ndarray | None = None,
                           score_groups: np.ndarray | None = None,
                           always_train: np.ndarray | None = None,
                           domains: np.ndarray | None = None, n_unscaled: int = 0,
                           domain_score: str = "mean", split: str = "group",
                           class_score: str = "mean"
                           ) -> tuple[float, float, list[dict]]:
    """Choose (C, gamma) by cross-validation grouped by sequence, maximising balanced accuracy.

    ``gamma = factor / n_features`` (the "scale" rule on standardised features). Folds are
    :func:`group_folds` (``n_splits``, ``split``: ``"group"``, GroupKFold, or ``"stratified"``,
    StratifiedGroupKFold) over ``groups`` (whole sequences held out), never random rows;
    ``n_splits=0`` means leave-one-group-out (each sequence is one fold, like the outer
    evaluation). ``sample_weight`` (n,) is passed to every fit (e.g. source balancing).
    ``score_groups`` (n,) bool, optional: only these rows are scored in the validation folds
    (e.g. the real sequences, when simulated ones only help training); folds without a scored
    row are skipped.
    ``always_train`` (n,) bool, optional: these rows are on the training side of every fold and
    never validated (e.g. simulated walks that only help training); the folds split the other
    rows' groups only.
    ``domains`` (n,) int, optional: the data source of each row (e.g. 0 real sensor, 1
    simulated). Then a grid point's score is the mean over domains of that domain's balanced
    accuracy (averaged over the folds that validate rows of it), so every sensor counts
    equally whatever its number of rows or groups; without it, the score is the mean over folds
    of the balanced accuracy of all validated rows together.
    ``domain_score`` (with ``domains``): ``"mean"`` (session 6) or ``"min"`` (session 10): the
    grid point's score is the *worst* domain's balanced accuracy, so a choice one sensor pays
    for cannot be bought by the other (a max-min rule over the sensors, the worst-group
    objective of distributionally robust selection, Sagawa et al. 2020, "Distributionally robust
    neural networks", ICLR, eq. 1, applied to the grid search instead of the fit).
    ``n_unscaled``: the last columns that are not standardised (the sensor column).
    ``class_score``: how a validation fold's (or domain's) classes are combined: ``"mean"``,
    the balanced accuracy (mean per-class recall, sessions 2-10), or ``"min"`` (session 11),
    the worst class's recall (:func:`worst_class_accuracy`): issue 5 asks every class to reach
    85 %, so the choice is scored by the class that fails first (the worst-group objective of
    Sagawa et al. 2020, eq. 1, over classes instead of sensors).

    Returns
    -------
    C, gamma, table (one dict per grid point with its mean balanced accuracy, or mean worst-class
    accuracy with ``class_score="min"``, under the key ``balanced_accuracy``)
    """
    if domain_score not in ("mean", "min"):
        raise ValueError(f"domain_score is {domain_score!r}; expected 'mean' or 'min'")
    if class_score not in ("mean", "min"):
        raise ValueError(f"class_score is {class_score!r}; expected 'mean' or 'min'")
    fold_score = worst_class_accuracy if class_score == "min" else balanced_accuracy
    cand = (np.ones(len(y), bool) if always_train is None
            else ~np.asarray(always_train, bool))
    idx = np.flatnonzero(cand)
    fixed = np.flatnonzero(~cand)
    folds = [(np.concatenate([idx[tr], fixed]), idx[te])
             for tr, te in group_folds(y[idx], groups[idx], n_splits, split)]
    if score_groups is not None:
        scored = np.asarray(score_groups, bool)
        folds = [(tr, te[scored[te]]) for tr, te in folds if scored[te].any()]
    d = features.shape[1] - n_unscaled
    table = []
    best = (-1.0, 1.0, 1.0 / d)
    for c in Cs:
        for gf in gamma_factors:
            g = gf / d
            scores = []
            per_domain: dict[int, list[float]] = {}
            for tr, te in folds:
                clf = _fit_fold(features, y, tr, c, g, feature_kind, sample_weight, n_unscaled)
                if clf is None:
                    continue
                p = _predict_idx(clf, features[te])
                scores.append(fold_score(confusion_matrix(y[te], p)))
                if domains is not None:
                    dte = np.asarray(domains)[te]
                    for dm in np.unique(dte):
                        sel = dte == dm
                        per_domain.setdefault(int(dm), []).append(
                            fold_score(confusion_matrix(y[te][sel], p[sel])))
            if domains is not None and per_domain:
                scores = [float(np.mean(v)) for v in per_domain.values()]
            agg = np.min if domains is not None and domain_score == "min" else np.mean
            s = float(agg(scores)) if scores else float("nan")
            row = {"C": c, "gamma": g, "balanced_accuracy": s}
            if domains is not None:
                row["per_domain"] = {str(k): float(np.mean(v)) for k, v in per_domain.items()}
            table.append(row)
            if scores and s > best[0]:
                best = (s, c, g)
    return best[1], best[2], table


def leave_one_sequence_out(features: np.ndarray, y: np.ndarray, groups: np.ndarray, *,
                           feature_kind: FeatureKind = "steps",
                           Cs: Sequence[float] = DEFAULT_CS,
                           gamma_factors: Sequence[float] = DEFAULT_GAMMA_FACTORS,
                           inner_splits: int = 3, train_stride: int = 1,
                           sample_weight: np.ndarray | None = None,
                           inner_split: str = "group") -> dict:
    """Nested, grouped evaluation: each sequence is held out in turn; (C, gamma) are chosen by
    grouped CV on the remaining sequences only; the held-out sequence is then predicted.

    ``train_stride`` keeps every k-th training row (consecutive frames are near duplicates, so
    this loses little and makes the nested search k^2 times cheaper); every row of the held-out
    sequence is predicted. ``inner_splits`` as ``n_splits`` of :func:`select_hyperparameters`
    (0 = leave one of the remaining sequences out), ``inner_split`` as its ``split``.
    ``sample_weight`` (n,) weights the fits.

    Returns a dict with ``pred`` (n,), ``confusion`` (3x3), ``accuracy``, per-sequence accuracy and
    the chosen hyper-parameters per fold.
    """
    pred = np.full(len(y), -1)
    folds = []
    for g in np.unique(groups):
        tr, te = np.flatnonzero(groups != g)[::max(1, train_stride)], groups == g
        w = None if sample_weight is None else sample_weight[tr]
        c, gam, _ = select_hyperparameters(features[tr], y[tr], groups[tr], Cs=Cs,
                                           gamma_factors=gamma_factors, n_splits=inner_splits,
                                           feature_kind=feature_kind, sample_weight=w,
                                           split=inner_split)
        clf = StairClassifier.fit(features[tr], y[tr], C=c, gamma=gam, feature_kind=feature_kind,
                                  sample_weight=w)
        pred[te] = _predict_idx(clf, features[te])
        folds.append({"group": g.item() if hasattr(g, "item") else g, "C": c, "gamma": gam,
                      "accuracy": float(np.mean(pred[te] == y[te])), "n": int(te.sum())})
    cm = confusion_matrix(y, pred)
    return {"pred": pred, "confusion": cm, "accuracy": float(np.trace(cm) / max(cm.sum(), 1)),
            "balanced_accuracy": balanced_accuracy(cm), "folds": folds}


def report(cm: np.ndarray, names: Sequence[str] = ("up", "down", "flat")) -> dict:
    """JSON-ready summary: ``accuracy``, ``per_class.<name>.accuracy``, ``confusion``."""
    rows = cm.sum(axis=1)
    per = {}
    for k, name in enumerate(names):
        acc = float(cm[k, k] / rows[k]) if rows[k] else math.nan
        per[name] = {"accuracy": acc, "n": int(rows[k])}
    return {"accuracy": float(np.trace(cm) / max(cm.sum(), 1)), "per_class": per,
            "confusion": cm.tolist(), "confusion_rows": "truth", "confusion_cols": "prediction",
            "labels": list(names)}
