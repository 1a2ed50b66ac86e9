"""``assistant classifier train | eval``: the up / down / flat depth-profile SVM (Munoz et al. 2016,
Sec. 3.4) on labelled profile files.

Profile files (the format of ``../shared/data/stair-profiles``): xz-compressed (``.xz``) or plain
CSV, one row per frame, 376 depth values in metres (top of the image first; ``inf`` invalid) and a
one-hot label ``[up, down, flat]``. Every file is one sequence; all evaluation holds whole files
out.

``train`` fits the shipped model: features, (C, gamma) by cross-validation grouped by file, then
one fit on all files; the JSON records the command, the data files (with SHA-256) and the CV table.
``--data`` may be repeated (e.g. the real profiles and simulated ones written by ``export-sim``);
``--balance`` gives every source the same total weight; ``--extra-weight`` then scales the total
weight of the directories after the first (several factors: chosen by the grouped CV);
``--cv-score domains`` scores the CV by the mean of the first directory's and the other
directories' balanced accuracies, so the simulated sensor the pipeline runs on counts as much as
the real profile set in the choice.
``eval`` without ``--model`` runs the nested leave-one-sequence-out evaluation (the held-out
figure); with ``--model`` it applies that model unchanged to every file in ``--data``.

``export-sim`` (session 8) labels each simulated candidate by what its depth profile passes
through (:func:`midline_label`: its samples lie on at least two steps of a flight, from the
simulator's truth geometry), the profile being what the SVM classifies; ``--labels box`` keeps
the sessions-4-7 rule (30 % of the candidate's box inside the flight's image box). Two training
options were added and measured in session 8 (neither is used by the shipped model):
``--extra-stride`` (row stride of the simulated directories, whose rows are not consecutive
frames) and ``--sensor-column`` (a sensor indicator column, the kernel form of Daume III 2007's
feature augmentation, see :class:`~assistant.detect.classifier.StairClassifier`).

Session 9: ``--features upward_knee`` adds the knee descriptors
(:func:`~assistant.detect.profile.knee_features`) as a block measured on the pipeline's sensor
only; ``train --sensors`` names each --data directory's camera (default: the first is the real
profile set, ``real``, where the block is zero; the others ``pipeline``) and ``eval --sensor
real`` evaluates a model on the real set that way. Measured, not used by the shipped model
(``benchmarks/results/classifier_s9.json``).

Session 10: ``train --cv-split stratified`` makes the grouped CV's folds with
``StratifiedGroupKFold`` (:func:`~assistant.detect.classifier.group_folds`): GroupKFold could
hold every real sequence of a class out of a fold's training side, which made the real half of
the CV score near chance and chose C = 0.01. ``--cv-score worst`` scores a grid point by its
worse sensor (``benchmarks/results/classifier_s10.json``).

Session 13: three more feature kinds, measured nested and not used by the shipped model
(``benchmarks/results/classifier_s13_*.json``): ``invariant`` (only descriptors that read the
same on the real set and on its OAK-D re-quantised copies, with the floor-relative height block
:func:`~assistant.detect.profile.floor_height_features`), ``invariant_rs`` (that plus the spike
descriptors as a block of the real camera only) and ``upward_knee_qs`` (``upward_knee`` whose
spikes, on the pipeline's sensor, discount its disparity quantisation; :func:`featurize` gives
them :func:`oakd_inv_depth_step`, and ``train`` stores it in the model's meta).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import lzma
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from assistant.detect.classifier import (
    CV_SPLITS,
    DEFAULT_MODEL_PATH,
    StairClassifier,
    calibration_weights,
    fit_temperature,
    leave_one_sequence_out,
    out_of_fold_decisions,
    report,
    select_hyperparameters,
)
from assistant.detect.profile import (
    RAW_LENGTH,
    profile_features,
    profile_points,
    requantise_disparity,
    smooth_inverse_depth,
)
from assistant.errors import ImportFormatError, ModelError
from assistant.settings import load_rig
from assistant.types import CameraModel, StaircaseTruth

DEFAULT_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "stair-profiles"
NAMES = ("up", "down", "flat")
FEATURE_CHOICES = ("structure", "upward", "upward_knee", "upward_knee_dk", "upward_knee_qs",
                   "invariant", "invariant_rs", "steps", "shape", "raw")
SENSORS = ("pipeline", "real")


def load_profile_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read one profile file: ``X`` (n, 376) float64 metres (inf kept as inf) and ``y`` (n,) int
    (0 up, 1 down, 2 flat).

    Raises
    ------
    ImportFormatError
        When the file is unreadable, has the wrong number of columns, or a row's label is not
        one-hot.
    """
    p = Path(path)
    try:
        opener = lzma.open if p.suffix == ".xz" else open
        with opener(p, "rt") as fh:
            a = np.loadtxt(fh, delimiter=",", ndmin=2)
    except (OSError, lzma.LZMAError, EOFError) as exc:
        raise ImportFormatError(f"{p}: cannot read profile file ({exc})") from exc
    except ValueError as exc:
        raise ImportFormatError(f"{p}: not a numeric CSV ({exc})") from exc
    want = RAW_LENGTH + 3
    if a.shape[1] != want:
        raise ImportFormatError(f"{p}: rows have {a.shape[1]} values; expected {want} "
                                f"({RAW_LENGTH} depths + one-hot [up, down, flat])")
    onehot = a[:, RAW_LENGTH:]
    bad = np.where((onehot.sum(axis=1) != 1) | ~np.isin(onehot, (0.0, 1.0)).all(axis=1))[0]
    if bad.size:
        raise ImportFormatError(f"{p}: row {int(bad[0]) + 1} has label {onehot[bad[0]].tolist()}, "
                                "not one-hot [up, down, flat]")
    return a[:, :RAW_LENGTH], np.argmax(onehot, axis=1)


def load_profile_dir(directory: str | Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """All profile files of a directory (``*.txt.xz``, ``*.xz``, ``*.csv``, ``*.txt``), sorted by
    name: a list of ``(file_name, X (n, 376), y (n,))``."""
    d = Path(directory)
    if not d.is_dir():
        raise ImportFormatError(f"{d}: not a directory of profile files")
    files = sorted(p for p in d.iterdir()
                   if p.is_file() and (p.suffix in (".xz", ".csv") or p.name.endswith(".txt")))
    if not files:
        raise ImportFormatError(f"{d}: no profile files (*.txt.xz, *.csv, *.txt)")
    return [(p.name, *load_profile_file(p)) for p in files]


def featurize(seqs: list[tuple[str, np.ndarray, np.ndarray]], kind: str,
              sensor: str | Sequence[str] = "pipeline"
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features, labels and group index (one group per file) of loaded sequences. ``sensor``:
    the camera of every sequence, or one per sequence (``"pipeline"`` or ``"real"``; only the
    ``upward_knee`` kind depends on it)."""
    sensors = [sensor] * len(seqs) if isinstance(sensor, str) else list(sensor)
    step = oakd_inv_depth_step() if kind == "upward_knee_qs" else None
    feats, ys, gs = [], [], []
    for gi, ((_name, x, y), sen) in enumerate(zip(seqs, sensors, strict=True)):
        feats.append(np.array([profile_features(row, kind, sensor=sen,  # type: ignore[arg-type]
                                                inv_depth_step=step)
                               for row in x]))
        ys.append(y)
        gs.append(np.full(len(y), gi))
    return np.vstack(feats), np.concatenate(ys), np.concatenate(gs)


def smoothed_copies(seqs: list[tuple[str, np.ndarray, np.ndarray]], window: int
                    ) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Every sequence with each profile's inverse depth box-filtered over ``window`` rows
    (:func:`~assistant.detect.profile.smooth_inverse_depth`), in the same order, labels
    unchanged: the simulated OAK-D's profiles with the real profile set's smoothness, for
    training augmentation (``--augment-smoothed``; featurise them as the ``"real"`` sensor).
    Names get a ``~smoothedW`` suffix."""
    return [(f"{n}~smoothed{window}",
             np.array([smooth_inverse_depth(row, window) for row in x]), y)
            for n, x, y in seqs]


def oakd_fx_baseline_px_m(rig: str = "oakd-helmet") -> float:
    """fx (px) times stereo baseline (m) of a rig profile (``profiles/rigs``; default the
    pipeline's OAK-D on a helmet): the disparity model of :func:`requantised_copies`."""
    cam = load_rig(rig).camera
    return cam.fx * cam.baseline_m


def oakd_inv_depth_step(rig: str = "oakd-helmet", subpixel_bits: int = 3) -> float:
    """Inverse-depth resolution (1/m) of a rig's stereo camera with ``subpixel_bits`` fractional
    disparity bits (the OAK-D's 3): ``2^-bits / (fx B)``, 0.0038 1/m for oakd-helmet. The
    pipeline sensor's value of the ``upward_knee_qs`` features."""
    return 2.0 ** -subpixel_bits / oakd_fx_baseline_px_m(rig)


def requantised_copies(seqs: list[tuple[str, np.ndarray, np.ndarray]], *,
                       fx_baseline_px_m: float | None = None, noise_px: float = 0.1,
                       seed: int = 611) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Every sequence with each profile seen through the OAK-D's disparity model
    (:func:`~assistant.detect.profile.requantise_disparity`: 1/8 px steps, ``noise_px`` noise
    drawn from ``seed`` + the file's index, so a copy is the same in every run), same order and
    labels: the real profile set's geometry as the pipeline's sensor would report it (featurise
    the copies as ``"pipeline"``). ``fx_baseline_px_m``: default
    :func:`oakd_fx_baseline_px_m`. Names get a ``~oakd`` suffix."""
    fb = oakd_fx_baseline_px_m() if fx_baseline_px_m is None else fx_baseline_px_m
    out = []
    for i, (n, x, y) in enumerate(seqs):
        rng = np.random.default_rng(seed + i)
        out.append((f"{n}~oakd", np.array([requantise_disparity(
            row, fb, noise_px=noise_px, rng=rng) for row in x]), y))
    return out


def _sha256(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


SIM_SCENARIOS = ("approach-up", "approach-down", "escalator-up", "escalator-down", "corridor",
                 "shelving", "tiles", "crossing")
_SIM_LABEL = {"up": 0, "escalator_up": 0, "down": 1, "escalator_down": 1}


def _profile_row(prof: np.ndarray, label: int) -> str:
    """One line of a profile file: the values (4 decimals), then the one-hot up/down/flat."""
    return (",".join(f"{x:.4f}" for x in prof)
            + "," + ",".join(str(int(i == label)) for i in range(3)))


def _write_profiles(path: Path, rows: list[str]) -> Path:
    """Write profile lines as one xz-compressed file (the stair-profiles format)."""
    with lzma.open(path, "wt") as fh:
        fh.write("\n".join(rows) + "\n")
    return path


def flight_samples(points_world: np.ndarray, staircase: StaircaseTruth,
                   tol_m: np.ndarray | float = 0.03, margin_m: float = 0.03
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Which profile samples lie on a flight's treads and risers (truth geometry).

    The treads and risers of a flight (fixed, or the inclined part of an escalator, whose steps
    move along it) lie in a slab under its *nosing line*: in the flight's vertical plane, the
    polyline through the step edges (``StepTruth.nosing_world``), between that line and one
    riser below it. A sample is on the flight when it lies across the flight's width
    (``margin_m`` inside the ends of the edges: side walls are not the flight), along it (from
    half a tread before the first edge to half a tread after the last) and in that slab widened
    by ``tol_m``.

    Parameters
    ----------
    points_world : ndarray (N, 3)
        Profile samples in the world frame (z up), metres; NaN rows are never on the flight.
    staircase : StaircaseTruth
    tol_m : float or ndarray (N,)
        Height tolerance of each sample, metres (the caller widens it with the range).
    margin_m : float
        Metres inside either end of the step edges.

    Returns
    -------
    on : ndarray (N,) bool
        Sample on the flight.
    step : ndarray (N,) int
        Index of the stretch between step edges the sample lies in (0 before the first edge);
        meaningful where ``on``.
    """
    p = np.asarray(points_world, dtype=np.float64)
    edges = np.array([s.nosing_world for s in staircase.steps])  # (n, 2, 3)
    if len(edges) == 0:
        return np.zeros(len(p), bool), np.zeros(len(p), int)
    a0 = edges[0, 0]
    e_w = (edges[0, 1] - a0) * np.array([1.0, 1.0, 0.0])
    width = float(np.linalg.norm(e_w))
    e_w = e_w / max(width, 1e-9)
    e_s = np.array([-e_w[1], e_w[0], 0.0])
    mids = edges.mean(axis=1)
    s_edge = (mids - a0) @ e_s
    if len(edges) > 1 and s_edge[-1] < s_edge[0]:
        e_s, s_edge = -e_s, -s_edge
    order = np.argsort(s_edge)
    s_edge, z_edge = s_edge[order], mids[order, 2]
    rel = p - a0
    w, s = rel @ e_w, rel @ e_s
    ext = 0.5 * float(staircase.tread_m)
    slope = (np.diff(z_edge) / np.maximum(np.diff(s_edge), 1e-9) if len(s_edge) > 1
             else np.zeros(1))
    line = np.interp(s, s_edge, z_edge)
    line = np.where(s < s_edge[0], z_edge[0] + slope[0] * (s - s_edge[0]), line)
    line = np.where(s > s_edge[-1], z_edge[-1] + slope[-1] * (s - s_edge[-1]), line)
    with np.errstate(invalid="ignore"):
        on = ((w > margin_m) & (w < width - margin_m)
              & (s > s_edge[0] - ext) & (s < s_edge[-1] + ext)
              & (p[:, 2] > line - float(staircase.riser_m) - tol_m) & (p[:, 2] < line + tol_m))
    return on, np.searchsorted(s_edge, np.nan_to_num(s))


#: A profile shows a flight when its samples lie on at least this many of its steps.
MIN_STEPS_CROSSED = 2
#: ... with at least this many samples on each of them.
MIN_SAMPLES_PER_STEP = 3


def midline_label(profile_m: np.ndarray, midline_px: tuple[float, float, float, float],
                  camera: CameraModel, T_world_cam: np.ndarray,
                  staircases: Sequence[StaircaseTruth], *, tol_m: float = 0.03,
                  tol_per_m2: float = 0.005) -> int:
    """Truth class of a candidate's depth profile from what its midline passes through.

    The profile (``profile_m``, metres along the midline from ``midline_px`` = (u0, v0, u1, v1),
    sampled as ``hough.sample_profile`` does) is lifted to the world with the camera model and
    the true pose; it shows a flight when its samples lie on the treads or risers of at least
    :data:`MIN_STEPS_CROSSED` of that flight's steps (stretches between two step edges;
    :func:`flight_samples`, height tolerance ``tol_m + tol_per_m2 * z^2``), each with
    :data:`MIN_SAMPLES_PER_STEP` samples. The label
    is that flight's class (0 up, 1 down, escalators by their direction of travel); with
    several, the flight with most samples; else 2 (not stairs). This is what the classifier
    sees: the profile, not the box of the candidate's lines.
    """
    from assistant.detect.hough import profile_pixels

    z = np.asarray(profile_m, dtype=np.float64)
    z = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    u0, v0, u1, v1 = midline_px
    u, v = profile_pixels((u0, v0), (u1, v1), z.size)
    pc = profile_points(z, v, u, camera.fx, camera.fy, camera.cx, camera.cy)
    T = np.asarray(T_world_cam, dtype=np.float64)
    pw = pc @ T[:3, :3].T + T[:3, 3]
    tol = tol_m + tol_per_m2 * np.nan_to_num(z) ** 2
    best, best_n = 2, 0
    for st in staircases:
        on, step = flight_samples(pw, st, tol)
        # stretches 1 .. n-1 lie between two step edges (treads and their risers); 0 and n
        # are the floors (or landing) before the first and after the last edge
        counts = np.bincount(step[on], minlength=len(st.steps) + 1)[1:len(st.steps)]
        if int(np.sum(counts >= MIN_SAMPLES_PER_STEP)) >= MIN_STEPS_CROSSED and on.sum() > best_n:
            best, best_n = _SIM_LABEL.get(st.kind, _SIM_LABEL.get(st.direction, 2)), int(on.sum())
    return best


def export_sim(out: Path, seeds: list[int], scenarios: tuple[str, ...] = SIM_SCENARIOS,
               frames_per_walk: int = 8, labels: str = "midline") -> list[Path]:
    """Write the depth profiles of Hough candidates on simulated frames as profile files (one
    file per walk, the format of ``../shared/data/stair-profiles``).

    Frames: ``frames_per_walk`` evenly spaced over the walk (stair scenarios: from 30 % on, and
    only frames whose truth has a flight in view). ``labels``: ``"midline"`` (session 8, the
    default) labels a candidate by what its profile passes through (:func:`midline_label`:
    the samples of its midline lie on at least two steps of a flight); ``"box"`` (sessions 4-7)
    labels it with the flight in view when more than 30 % of its box lies in the truth box (the
    image box of all the flight's step corners, which also covers the walls beside it, while
    a profile from floor tiles below it may cross the steps). Candidates come from the
    pipeline's own ``find_candidates`` with the true gravity roll and the default (oakd-helmet)
    settings.
    """
    from assistant.detect.hough import find_candidates
    from assistant.pipeline import roll_from_gravity
    from assistant.sensing.simulate import SimOptions, make_walk
    from assistant.settings import load_settings

    st = load_settings()
    cam, th = st.rig.camera, st.thresholds.candidates
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for scen in scenarios:
        stairs = scen.startswith(("approach", "escalator"))
        for seed in seeds:
            walk = make_walk(scen, seed, options=SimOptions(render_right=False, render_rgb=False))
            lo = 0.3 if stairs else 0.05
            ks = np.unique(np.linspace(lo * walk.n_frames, 0.95 * (walk.n_frames - 1),
                                       frames_per_walk).astype(int))
            rows = []
            for k in ks:
                fb, ft = walk.frame(int(k))
                if stairs and ft.label == "none":
                    continue
                roll = roll_from_gravity(ft.gravity_cam)
                for c in find_candidates(fb.left, fb.depth_m, cam, th, roll_rad=roll):
                    lab = 2
                    if labels == "midline":
                        lab = midline_label(c.profile_m, c.midline_px, cam, ft.pose_world_cam,
                                            walk.truth.staircases)
                    elif ft.label != "none" and ft.boxes:
                        b = ft.boxes[0]
                        u0, v0, u1, v1 = c.bbox_px
                        iw = min(u1, b.u_max) - max(u0, b.u_min)
                        ih = min(v1, b.v_max) - max(v0, b.v_min)
                        if iw > 0 and ih > 0 and iw * ih > 0.3 * (u1 - u0) * (v1 - v0):
                            lab = _SIM_LABEL.get(ft.label, 2)
                    prof = np.where(np.isfinite(c.profile_m), c.profile_m, np.inf)
                    rows.append(_profile_row(profile_resample(prof, RAW_LENGTH), lab))
            if rows:
                written.append(_write_profiles(out / f"sim-{scen}-{seed}.txt.xz", rows))
            print(f"{scen} seed {seed}: {len(rows)} candidates", flush=True)
    manifest = {"made_by": "assistant classifier export-sim", "seeds": list(seeds),
                "scenarios": list(scenarios), "frames_per_walk": frames_per_walk,
                "rig": st.rig.name, "labels": labels, "files": [p.name for p in written]}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return written


def export_sim_columns(out: Path, seeds: list[int], scenarios: tuple[str, ...] = SIM_SCENARIOS,
                       frames_per_walk: int = 24, rigs: tuple[str, ...] = ("oakd-helmet",),
                       columns: tuple[float, ...] = (0.5,)) -> list[Path]:
    """Write depth *columns* of simulated frames as profile files (the format of
    ``../shared/data/stair-profiles``, which holds one full depth column per frame).

    Unlike :func:`export_sim` (profiles of Hough candidates only, so few down flights), every
    rendered frame gives one profile per entry of ``columns`` (image column as a fraction of the
    width): the full-height column at that ``u``, resampled (nearest sample, invalid kept
    invalid) to :data:`RAW_LENGTH` values. Its label is the flight in view (up / down,
    escalators included) when the truth box of that flight spans the column and its range,
    otherwise flat. ``rigs`` (rig profile names) vary camera height, pitch and intrinsics.
    Frames: ``frames_per_walk`` evenly spaced from 5 % to 95 % of each walk.
    """
    from assistant.sensing.simulate import SimOptions, make_walk
    from assistant.settings import load_rig

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for rig_name in rigs:
        rig = load_rig(rig_name)
        w_px = rig.camera.width
        for scen in scenarios:
            for seed in seeds:
                walk = make_walk(scen, seed, rig=rig,
                                 options=SimOptions(render_right=False, render_rgb=False))
                ks = np.unique(np.linspace(0.05 * walk.n_frames, 0.95 * (walk.n_frames - 1),
                                           frames_per_walk).astype(int))
                rows = []
                for k in ks:
                    fb, ft = walk.frame(int(k))
                    if fb.depth_m is None:
                        continue
                    for frac in columns:
                        u = int(round(frac * (w_px - 1)))
                        lab = 2
                        if ft.label != "none":
                            for b in ft.boxes:
                                if b.u_min <= u <= b.u_max and b.v_max - b.v_min >= 8:
                                    lab = _SIM_LABEL.get(ft.label, 2)
                                    break
                        col = np.asarray(fb.depth_m[:, u], dtype=np.float64)
                        col = np.where(np.isfinite(col) & (col > 0), col, np.inf)
                        rows.append(_profile_row(profile_resample(col, RAW_LENGTH), lab))
                if rows:
                    written.append(_write_profiles(
                        out / f"col-{rig_name}-{scen}-{seed}.txt.xz", rows))
                print(f"{rig_name} {scen} seed {seed}: {len(rows)} columns", flush=True)
    manifest = {"made_by": "assistant classifier export-sim --columns", "seeds": list(seeds),
                "scenarios": list(scenarios), "frames_per_walk": frames_per_walk,
                "rigs": list(rigs), "columns": list(columns), "files": [p.name for p in written]}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return written


def profile_resample(profile: np.ndarray, n: int) -> np.ndarray:
    """Nearest-sample resampling that keeps ``inf`` (invalid) samples invalid."""
    p = np.asarray(profile, dtype=np.float64)
    if p.size == n:
        return p
    idx = np.rint(np.linspace(0, p.size - 1, n)).astype(int)
    return p[idx]


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    t = sub.add_parser("train", help="fit the SVM on labelled profile files and save it")
    t.add_argument("--data", type=Path, action="append", default=None,
                   help="directory of profile files (repeat to combine sources; default: "
                        f"{DEFAULT_DATA})")
    t.add_argument("--balance", action="store_true",
                   help="weight the samples so every --data directory has the same total weight")
    t.add_argument("--out", type=Path, default=DEFAULT_MODEL_PATH,
                   help="model path (.json; the .npz is written beside it)")
    t.add_argument("--features", choices=FEATURE_CHOICES, nargs="+", default=["structure"],
                   help="feature kind (see assistant/detect/profile.py); with several, the one "
                        "with the best grouped-CV score is used (as in "
                        "benchmarks/eval_classifier_selection.py)")
    t.add_argument("--extra-weight", type=float, nargs="+", default=[1.0],
                   help="with --balance: factors of the total weight of the directories after "
                        "the first (1 = equal to the first); with several, the one with the best "
                        "grouped-CV score is used, as the kind is (default: 1)")
    t.add_argument("--cv-scope", choices=("all", "first"), default="all",
                   help="'all': the grouped CV that picks C, gamma (and the kind) splits every "
                        "file; 'first': it splits the files of the first --data directory only, "
                        "the other directories train in every fold and are not scored")
    t.add_argument("--cv-score", choices=("rows", "domains", "worst"), default="rows",
                   help="'rows': a CV fold's score is the balanced accuracy of all its validation "
                        "rows; 'domains': the mean of the first --data directory's and the other "
                        "directories' balanced accuracies (the real sensor and the simulated one "
                        "count equally in the choice of C, gamma, kind and extra weight); "
                        "'worst' (session 10): the lower of the two")
    t.add_argument("--cv-class-score", choices=("mean", "min"), default="mean",
                   help="how a CV fold's classes are combined: 'mean' (balanced accuracy) or "
                        "'min' (session 11: the worst class's accuracy; issue 5 asks every "
                        "class to reach 85 %%)")
    t.add_argument("--cv-split", choices=CV_SPLITS, default="group",
                   help="how the grouped CV splits the files into folds: 'group' (GroupKFold, "
                        "sessions 2-9) or 'stratified' (StratifiedGroupKFold, session 10: "
                        "each class's sequences spread over the folds; see "
                        "assistant.detect.classifier.group_folds)")
    t.add_argument("--sensor-column", type=float, nargs="+", default=None,
                   help="append a sensor column (0 on the first --data directory's camera, "
                        "LAMBDA on the others', the pipeline's; not standardised): the RBF "
                        "kernel between the sensors is scaled by exp(-gamma LAMBDA^2). Several: "
                        "chosen by the grouped CV with the rest; 0 = one shared model. The "
                        "model appends LAMBDA to every profile it classifies")
    t.add_argument("--sensors", choices=SENSORS, nargs="+", default=None,
                   help="the camera of each --data directory, in order (default: 'real' for "
                        "the first, the real profile set, and 'pipeline' for the others, the "
                        "simulated OAK-D); the upward_knee kind's knee block is zero on 'real'")
    t.add_argument("--augment-smoothed", type=int, default=0, metavar="W",
                   help="session 11: add a copy of every profile of the directories after the "
                        "first with its inverse depth box-filtered over W rows "
                        "(assistant.detect.profile.smooth_inverse_depth; 11 is "
                        "SMOOTH_AUGMENT_WINDOW), featurised as the real sensor's, in its source "
                        "file's CV group; the copies only train, the CV never scores them "
                        "(0 = off)")
    t.add_argument("--augment-weight", type=float, default=1.0,
                   help="with --augment-smoothed and --balance: total weight of the copies "
                        "relative to the first directory's (default 1)")
    t.add_argument("--heldout", action="store_true",
                   help="also run the nested leave-one-sequence-out evaluation and store it")
    t.add_argument("--stride", type=int, default=3,
                   help="train on every N-th row of each file (consecutive frames are near "
                        "duplicates; default 3)")
    t.add_argument("--extra-stride", type=int, default=None,
                   help="row stride of the directories after the first (default: --stride). "
                        "Simulated candidate files hold 8-12 frames spread over a walk, not "
                        "consecutive frames: 1 keeps them all")
    x = sub.add_parser("export-sim", help="write profiles of Hough candidates on simulated walks")
    x.add_argument("--out", type=Path, required=True, help="directory to write profile files to")
    x.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    x.add_argument("--frames", type=int, default=8, help="frames per walk")
    x.add_argument("--labels", choices=("midline", "box"), default="midline",
                   help="truth of a candidate: 'midline' (default), the flight whose steps its "
                        "profile crosses; 'box', the flight in view when 30 %% of the candidate's "
                        "box lies in the flight's truth box (sessions 4-7)")
    x.add_argument("--columns", action="store_true",
                   help="write full depth columns of every sampled frame (labelled from the "
                        "truth boxes) instead of Hough-candidate profiles")
    x.add_argument("--rigs", nargs="+", default=["oakd-helmet"],
                   help="rig profiles to simulate with --columns (camera height / pitch vary)")
    x.add_argument("--scenarios", nargs="+", default=list(SIM_SCENARIOS),
                   help="simulated scenarios to export")
    x.add_argument("--column-fractions", type=float, nargs="+", default=[0.5],
                   help="with --columns: image columns as fractions of the width")
    e = sub.add_parser("eval", help="confusion matrix and per-class accuracy on profile files")
    e.add_argument("--data", type=Path, default=DEFAULT_DATA, help="directory of profile files")
    e.add_argument("--json", type=Path, required=True, help="write the result here")
    e.add_argument("--model", type=Path, default=None,
                   help="evaluate this model unchanged; without it, leave-one-sequence-out")
    e.add_argument("--features", choices=FEATURE_CHOICES, default="structure",
                   help="feature kind for the leave-one-sequence-out evaluation")
    e.add_argument("--sensor", choices=SENSORS, default="pipeline",
                   help="camera of the --data profiles: 'pipeline' (the OAK-D and its "
                        "simulation, default) or 'real' (the real profile set: pass it for "
                        "../shared/data/stair-profiles; the --also-train directories are "
                        "'pipeline'). Only the upward_knee kind depends on it")
    e.add_argument("--also-train", type=Path, action="append", default=None,
                   help="profile directory always added to the training side of every fold "
                        "(e.g. simulated profiles); sources balanced as in train --balance")
    e.add_argument("--inner", type=int, default=3,
                   help="folds of the inner grouped CV that picks C and gamma (0 = leave one "
                        "training file out; default 3)")
    e.add_argument("--stride", type=int, default=3,
                   help="training rows of every fold: every N-th row of each file (default 3); "
                        "every row of the held-out file is predicted")


def _print_cm(title: str, rep: dict) -> None:
    print(title)
    print(f"{'truth/pred':>14} " + " ".join(f"{n:>6}" for n in NAMES) + "   accuracy")
    for k, n in enumerate(NAMES):
        row = rep["confusion"][k]
        print(f"{n:>14} " + " ".join(f"{v:>6d}" for v in row)
              + f"   {rep['per_class'][n]['accuracy']:.3f}")
    print(f"overall accuracy {rep['accuracy']:.3f}")


def _heldout(seqs: list, kind: str, stride: int = 1, inner: int = 3,
             sensor: str | Sequence[str] = "pipeline") -> dict:
    f, y, g = featurize(seqs, kind, sensor)
    res = leave_one_sequence_out(f, y, g, feature_kind=kind,  # type: ignore[arg-type]
                                 train_stride=stride, inner_splits=inner)
    rep = report(res["confusion"], NAMES)
    rep["mode"] = "leave-one-sequence-out (nested grouped CV for C, gamma)"
    rep["inner_cv"] = _inner_name(inner)
    rep["feature_kind"] = kind
    rep["balanced_accuracy"] = res["balanced_accuracy"]
    rep["train_stride"] = stride
    rep["per_sequence"] = [dict(fd, file=seqs[fd["group"]][0],
                                confusion_row=_row(res["pred"][g == fd["group"]], 3))
                           for fd in res["folds"]]
    return rep


def _split_name(split: str, n: int) -> str:
    """The folds of :func:`~assistant.detect.classifier.group_folds`, as the model JSON says."""
    return ("StratifiedGroupKFold" if split == "stratified" else "GroupKFold") + f"({n}) by file"


def _inner_name(inner: int) -> str:
    return "LeaveOneGroupOut by file" if inner <= 0 else f"GroupKFold({inner}) by file"


def _row(pred: np.ndarray, n: int) -> list[int]:
    """Counts of each predicted class index (one confusion row of a single-class file)."""
    return np.bincount(np.asarray(pred, int), minlength=n).tolist()


def _heldout_with_extra(seqs: list, extras: list[list], kind: str, stride: int = 1,
                        inner: int = 3, sensor: str = "real") -> dict:
    """Leave one file of ``seqs`` out at a time; the other files plus every ``extras`` source
    train (sources balanced to equal total weight); (C, gamma) by grouped CV on the training
    side only (``inner`` folds, 0 = leave one file out; with weights as in the final fit).
    With ``inner=0`` only the files of ``seqs`` are validation folds (the extras always
    train), so (C, gamma) are chosen for the data the figure is about. Training rows: every
    ``stride``-th row of each file (extras included), as in ``train --stride``; every row of
    the held-out file is predicted."""
    from assistant.detect.classifier import confusion_matrix

    f, y, g = featurize(seqs, kind, sensor)
    ef, ey, eg, es = [], [], [], []
    offset = int(g.max()) + 1
    for si, ex in enumerate(extras):
        ex = [(n, x[::max(1, stride)], yy[::max(1, stride)]) for n, x, yy in ex]
        xf, xy, xg = featurize(ex, kind, "pipeline")
        ef.append(xf)
        ey.append(xy)
        eg.append(xg + offset)
        es.append(np.full(len(xy), si + 1))
        offset += int(xg.max()) + 1
    ef_, ey_, eg_, es_ = (np.vstack(ef), np.concatenate(ey), np.concatenate(eg),
                          np.concatenate(es))
    pred = np.full(len(y), -1)
    folds = []
    keep = np.zeros(len(y), bool)
    for gi in np.unique(g):
        keep[np.flatnonzero(g == gi)[::max(1, stride)]] = True
    for held in np.unique(g):
        tr = (g != held) & keep
        te = g == held
        F = np.vstack([f[tr], ef_])
        Y = np.concatenate([y[tr], ey_])
        G = np.concatenate([g[tr], eg_])
        src = np.concatenate([np.zeros(int(tr.sum()), int), es_])
        totals = np.bincount(src).astype(float)
        w = (totals.max() / np.maximum(totals, 1.0))[src]
        c, gamma, _ = select_hyperparameters(
            F, Y, G, feature_kind=kind, n_splits=inner, sample_weight=w,  # type: ignore[arg-type]
            score_groups=(src == 0) if inner <= 0 else None)
        clf = StairClassifier.fit(F, Y, C=c, gamma=gamma, feature_kind=kind,  # type: ignore[arg-type]
                                  sample_weight=w)
        pred[te] = np.argmax(clf.decision_function(f[te]), axis=1)
        folds.append({"file": seqs[int(held)][0], "C": c, "gamma": gamma,
                      "accuracy": float(np.mean(pred[te] == y[te])), "n": int(te.sum()),
                      "confusion_row": _row(pred[te], 3)})
    rep = report(confusion_matrix(y, pred), NAMES)
    rep["mode"] = ("leave-one-sequence-out with extra training sources "
                   "(nested grouped CV for C, gamma)")
    rep["inner_cv"] = _inner_name(inner)
    rep["feature_kind"] = kind
    rep["train_stride"] = stride
    rep["per_sequence"] = folds
    return rep


def run(args: argparse.Namespace) -> int:
    if args.action == "export-sim":
        if args.columns:
            paths = export_sim_columns(args.out, list(args.seeds), tuple(args.scenarios),
                                       frames_per_walk=args.frames, rigs=tuple(args.rigs),
                                       columns=tuple(args.column_fractions))
        else:
            paths = export_sim(args.out, list(args.seeds), tuple(args.scenarios),
                               frames_per_walk=args.frames, labels=args.labels)
        print(f"wrote {len(paths)} profile files to {args.out}")
        return 0
    if args.action == "train":
        dirs = list(args.data) if args.data else [DEFAULT_DATA]
        real_first = len(dirs) > 1 or Path(dirs[0]).resolve() == DEFAULT_DATA.resolve()
        sensor_of = (list(args.sensors) if args.sensors else
                     ["real" if di == 0 and real_first else "pipeline" for di in range(len(dirs))])
        if len(sensor_of) != len(dirs):
            raise ImportFormatError(f"--sensors names {len(sensor_of)} cameras for "
                                    f"{len(dirs)} --data directories; give one per directory")
        seqs, source = [], []
        for di, d in enumerate(dirs):
            got = load_profile_dir(d)
            seqs += [(str(Path(d) / n), x, yy) for n, x, yy in got]
            source += [di] * len(got)
        t0 = time.time()
        strides = [max(1, args.stride if src == 0 or args.extra_stride is None
                       else args.extra_stride) for src in source]
        seqs = [(n, x[::k], yy[::k]) for (n, x, yy), k in zip(seqs, strides, strict=True)]
        kinds = list(dict.fromkeys(args.features))
        weights = None
        first = None
        best: tuple | None = None
        kind_scores = {}
        extra_ws = list(dict.fromkeys(args.extra_weight)) if args.balance else [1.0]
        lams: list[float | None] = ([None] if args.sensor_column is None
                                    else list(dict.fromkeys(args.sensor_column)))
        aug_src = len(dirs)  # the source index of the smoothed copies
        aug_of = [i for i, s in enumerate(source) if s > 0] if args.augment_smoothed else []
        for kind in kinds:
            f, y, g = featurize(seqs, kind, [sensor_of[s] for s in source])
            src = np.asarray(source)[g]
            scored = None
            if aug_of:
                # copies of the later directories' files, real sensor, in their source's group
                fa, ya, ga = featurize(smoothed_copies([seqs[i] for i in aug_of],
                                                       args.augment_smoothed), kind, "real")
                f = np.vstack([f, fa])
                y = np.concatenate([y, ya])
                g = np.concatenate([g, np.asarray(aug_of)[ga]])
                src = np.concatenate([src, np.full(len(ya), aug_src)])
                scored = src != aug_src
            if args.cv_scope == "first" and len(dirs) > 1:
                first = src == 0
            for ew in extra_ws:
                if args.balance and len(dirs) > 1:
                    totals = np.bincount(src).astype(float)
                    weights = (totals.max() / totals)[src] * np.where(
                        src == aug_src, args.augment_weight if aug_of else ew,
                        np.where(src > 0, ew, 1.0))
                for lam in lams:
                    # the sensor column: 0 on the first directory's camera, lambda on the others'
                    oak = (src > 0) & (src != aug_src)  # the copies are the real sensor's
                    fl = f if lam is None else np.column_stack([f, lam * oak])
                    nu = 0 if lam is None else 1
                    c, gamma, table = select_hyperparameters(
                        fl, y, g, feature_kind=kind,  # type: ignore[arg-type]
                        sample_weight=weights, n_unscaled=nu,
                        always_train=None if first is None else ~first,
                        score_groups=(first if scored is None else
                                      scored if first is None else first & scored),
                        domains=((src > 0).astype(int) if args.cv_score in ("domains", "worst")
                                 else None),
                        domain_score="min" if args.cv_score == "worst" else "mean",
                        split=args.cv_split, class_score=args.cv_class_score)
                    key = kind if len(extra_ws) == 1 else f"{kind} x{ew:g}"
                    key += "" if lam is None or len(lams) == 1 else f" sensor {lam:g}"
                    kind_scores[key] = max(r["balanced_accuracy"] for r in table)
                    if best is None or kind_scores[key] > best[0]:
                        best = (kind_scores[key], kind, fl, y, g, c, gamma, table, weights, ew,
                                lam)
        assert best is not None
        _, kind, f, y, g, c, gamma, table, weights, extra_w, lam = best
        nu = 0 if lam is None else 1
        manifests = {str(d): json.loads((Path(d) / "manifest.json").read_text())
                     for d in dirs if (Path(d) / "manifest.json").exists()}
        meta = {
            "command": "assistant classifier " + " ".join(sys.argv[2:]) if len(sys.argv) > 2
            else "assistant classifier train",
            "data_dir": [str(d) for d in dirs],
            "data_manifests": manifests,
            "balanced_sources": bool(weights is not None),
            "extra_weight": float(extra_w) if weights is not None else None,
            "sensor_column": lam,
            "sensors": dict(zip([str(d) for d in dirs], sensor_of, strict=True)),
            "augment_smoothed": ({"window_rows": args.augment_smoothed,
                                  "weight": args.augment_weight,
                                  "rows": int(np.sum(g >= 0) - sum(len(yy) for _, _, yy in seqs)),
                                  "sensor": "real",
                                  "of": [str(d) for d in dirs[1:]]}
                                 if aug_of else None),
            "row_stride": int(args.stride),
            "extra_row_stride": int(args.stride if args.extra_stride is None
                                    else args.extra_stride),
            "data_files": [{"file": n, "rows_used": int(len(yy)),
                            "sha256": _sha256(Path(n))} for n, _, yy in seqs],
            "labels_in_data": list(NAMES),
            "grouped_cv": {"score": args.cv_score, "class_score": args.cv_class_score,
                           "splits": _split_name(args.cv_split, 3)
                           + (f" of {dirs[0]} (the other directories train in every fold)"
                              if first is not None else ""),
                           "table": table, "best_per_kind": kind_scores},
            "trained_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        if kind == "upward_knee_qs":  # the pipeline sensor's resolution its spikes discount
            meta["inv_depth_step"] = oakd_inv_depth_step()
        if args.heldout:
            meta["heldout"] = _heldout(seqs, kind,  # rows already strided
                                       sensor=[sensor_of[s] for s in source])
        # calibration (session 7): softmax temperature from out-of-fold decisions, grouped by
        # file as the CV above, every class (and, with --balance, every source) weighted alike
        oof = out_of_fold_decisions(f, y, g, C=c, gamma=gamma, n_splits=3,
                                    feature_kind=kind,  # type: ignore[arg-type]
                                    sample_weight=weights, n_unscaled=nu,
                                    split=args.cv_split)
        ok = np.all(np.isfinite(oof), axis=1)
        temperature = fit_temperature(oof[ok], y[ok], calibration_weights(y, weights)[ok])
        meta["calibration"] = {"method": "temperature scaling (Guo et al. 2017) on out-of-fold "
                                         f"decision values, {_split_name(args.cv_split, 3)}, "
                                         "classes weighted equally", "temperature": temperature,
                               "rows": int(ok.sum())}
        clf = StairClassifier.fit(f, y, C=c, gamma=gamma, feature_kind=kind,  # type: ignore[arg-type]
                                  meta=meta, sample_weight=weights, n_unscaled=nu)
        clf = dataclasses.replace(clf, temperature=temperature, domain_value=lam)
        jpath, npath = clf.save(args.out)
        print(f"trained on {len(y)} profiles from {len(seqs)} files: C={c:g} gamma={gamma:.4g} "
              f"features={kind} extra weight x{extra_w:g} sensor column {lam} "
              f"temperature {temperature:.3g} "
              f"(CV per choice {kind_scores}) "
              f"({time.time() - t0:.0f} s)")
        if args.heldout:
            _print_cm("held-out (leave one sequence out):", meta["heldout"])
        print(f"wrote {jpath} and {npath}")
        return 0
    # eval
    seqs = load_profile_dir(args.data)
    if args.model is not None:
        try:
            clf = StairClassifier.load(args.model)
        except ModelError:
            raise
        allx = np.vstack([x for _, x, _ in seqs])
        ally = np.concatenate([y for _, _, y in seqs])
        feats = np.array([clf.features(row, sensor=args.sensor) for row in allx])
        pred = np.argmax(clf.decision_function(feats), axis=1)
        from assistant.detect.classifier import confusion_matrix
        rep = report(confusion_matrix(ally, pred), NAMES)
        rep["mode"] = f"fixed model {args.model}"
        rep["feature_kind"] = clf.feature_kind
        rep["sensor"] = args.sensor
    elif args.also_train:
        rep = _heldout_with_extra(seqs, [load_profile_dir(d) for d in args.also_train],
                                  args.features, args.stride, args.inner, args.sensor)
        rep["also_train"] = [str(d) for d in args.also_train]
    else:
        rep = _heldout(seqs, args.features, args.stride, args.inner, args.sensor)
    rep["data_dir"] = str(args.data)
    rep["files"] = [n for n, _, _ in seqs]
    rep["command"] = "assistant classifier " + " ".join(sys.argv[2:])
    rep["measured_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(rep, indent=2) + "\n")
    _print_cm(rep["mode"] + ":", rep)
    print(f"wrote {args.json}")
    return 0
