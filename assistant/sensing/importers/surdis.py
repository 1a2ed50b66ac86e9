"""SurDis sequences (stereo pairs, disparity-like maps, PASCAL-VOC boxes) -> a walk.

Data: Leong & Lim, "SurDis: A Surface Discontinuity Dataset for Wearable Technology to Assist
Blind Navigation in Urban Environments", NeurIPS 2022 Datasets and Benchmarks. Layout (as in
``../shared/data/surdis-21``)::

    left/l_img_N.png   right/r_img_N.png   annotations/l_img_N.xml   maps.npz (key map_N)

SurDis publishes no calibration, so the rig is the *assumed* profile ``surdis-assumed`` (DUO MLX
baseline 30 mm as published, f = 350 px assumed; mount height and pitch measured as below; the
reasoning is in that profile and in docs/walk-format.md) and the walk's metadata says
``assumed_calibration: true``.

The maps are the dataset's own smoothed block-matching output in unknown units ("disparity-like",
0..48, larger = nearer), not metres. We convert them to disparity in pixels of the rig by one
scale factor ``k`` (map units per pixel of disparity), measured on the ground plane:

For a pinhole camera at height h above a ground plane, pitched down by theta, the disparity of a
ground pixel in row v is linear in v (the "v-disparity" ground line of Labayrade, Aubert & Tarel,
"Real time obstacle detection in stereovision on non flat road geometry through v-disparity
representation", IEEE IV 2002, Sec. 3)::

    d(v) = (B / h) * (cos(theta) * (v - c_y) + f_y * sin(theta))                        (1)

so a map m = k d has slope a = k B cos(theta) / h and intercept b = k B f_y sin(theta) / h at
v = c_y; hence tan(theta) = b / (a f_y). The maps are linear in v on the ground to 0.05 map
units RMS, as (1) predicts. ``k`` is then found in one of two ways, per frame, median over the
sequence (``extra.map_units_per_px_method`` says which):

- *stereo* (default): the same ground line measured on the stored left / right images
  themselves (phase correlation of row bands, :func:`stereo_ground_line`) has slope
  a_s = B cos(theta) / h in true pixels, so k = a / a_s (3) with no assumption on h or f; it
  also measures the camera height h = B cos(theta) / a_s (1.02 m on surdis-21);
- *assumed height* (if the images give no ground line): k = a h / (B cos(theta)) (2) with the
  rig profile's mount height.

The walk stores ``disparity_px = map / k`` (NaN where map <= 0) and
``depth_m = f_x B / disparity_px``; ``k`` and the fits are recorded in ``meta.json`` ``extra``,
so the original map is ``disparity_px * k``. On surdis-21 the stereo measurement also shows the
pair is stored in reversed order (the "right" image sees the scene displaced to the right);
``extra.stereo_pair_reversed`` records it for host stereo matching.

The pair is also about 1.2 px out of vertical alignment, with a 0.5 % magnification difference
between the two lenses; ``extra.stereo_alignment`` stores the measured correction
(:func:`assistant.detect.ground_parallax.estimate_pair_alignment`: phase correlation of textured
patches, ``dy = dy0 + mag (v - cy)``), which the ground-parallax drop detector takes as its
``PairAlignment``.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from assistant.errors import ImportFormatError
from assistant.sensing.importers import ImportResult, require_dir, resolve_rig, staged_walk
from assistant.sensing.walk import WalkWriter
from assistant.types import (
    CameraModel,
    FrameBundle,
    FrameTruth,
    LabelBox,
    Rig,
    SceneLabel,
    WalkTruth,
)

if TYPE_CHECKING:
    from assistant.detect.ground_parallax import PairAlignment

DEFAULT_RIG = "surdis-assumed"
_NUM = re.compile(r"l_img_(\d+)\.png$")
# SurDis class -> the scene label of a frame that shows it (a down-step outranks everything)
_LABEL_OF_CLASS: dict[str, SceneLabel] = {"down_steps": "down", "up_steps": "up"}


def ground_line_fit(map_: np.ndarray, cy: float, row_start: int | None = None,
                    col_fraction: float = 0.4) -> tuple[float, float, float]:
    """Fit the ground line m(v) = a (v - cy) + b of a disparity(-like) map, eq. (1).

    Parameters
    ----------
    map_ : ndarray, shape (H, W), float
        Disparity-like map (<= 0 or NaN invalid).
    cy : float
        Principal point row, pixels.
    row_start : int, optional
        First row used (default: 60 rows below ``cy``); the rows below it are assumed to show
        mostly ground, as for a walker looking ahead and down.
    col_fraction : float
        Width of the central column band used, as a fraction of W.

    Returns
    -------
    a, b, rms : float
        Slope (map units per row), value at row ``cy`` and RMS residual of the per-row medians.
    """
    h, w = map_.shape
    r0 = int(cy) + 60 if row_start is None else row_start
    c0, c1 = int(w * (0.5 - col_fraction / 2)), int(w * (0.5 + col_fraction / 2))
    band = np.where(map_[r0:, c0:c1] > 0, map_[r0:, c0:c1], np.nan)
    with np.errstate(all="ignore"):
        med = np.nanmedian(band, axis=1) if band.size else np.zeros(0)
    rows = np.arange(r0, h, dtype=np.float64)
    ok = np.isfinite(med)
    if ok.sum() < 10:
        return math.nan, math.nan, math.nan
    A = np.column_stack([rows[ok] - cy, np.ones(int(ok.sum()))])
    sol, *_ = np.linalg.lstsq(A, med[ok], rcond=None)
    rms = float(np.sqrt(np.mean((A @ sol - med[ok]) ** 2)))
    return float(sol[0]), float(sol[1]), rms


def map_scale_from_ground(a: float, b: float, fy: float, baseline_m: float,
                          height_m: float) -> tuple[float, float]:
    """Map units per pixel of disparity ``k`` and camera pitch (radians, down positive), eq. (2).

    ``a``, ``b`` come from :func:`ground_line_fit`; ``height_m`` is the (assumed) camera height.
    """
    theta = math.atan2(b, a * fy)
    return a * height_m / (baseline_m * math.cos(theta)), theta


def stereo_ground_line(left: np.ndarray, right: np.ndarray, cy: float,
                       row_start: int | None = None, band_px: int = 24,
                       col_fraction: float = 0.4,
                       min_response: float = 0.3) -> tuple[float, float, float, int, bool]:
    """Ground line d(v) = a (v - cy) + b of a stereo pair's disparity, measured directly.

    Each horizontal band of ``band_px`` rows (central ``col_fraction`` of the columns, from
    ``row_start``, default 50 rows below ``cy``, to the bottom, half-overlapping) is matched
    between left and right by phase correlation (Kuglin & Hines, "The phase correlation image
    alignment method", IEEE Conf. Cybernetics and Society 1975; ``cv2.phaseCorrelate`` with a
    Hann window), giving the band's dominant horizontal shift = its disparity in pixels. Bands
    whose correlation peak is below ``min_response`` are dropped; the line is fitted by least
    squares weighted with the peak response.

    The slope ``a`` does not depend on a constant disparity offset (imperfect rectification) nor
    on the focal length: by eq. (1), ``a = B cos(theta) / h``, which is what makes

        k = a_map / a_stereo                                                               (3)

    a measurement of the map scale that needs only the maps and the images.

    Returns
    -------
    a, b, rms, n_bands, reversed_pair
        Slope (px per row), value at row ``cy`` (px), weighted RMS residual (px), number of
        bands used (NaNs and 0 when fewer than 3 matched), and whether the pair is in reversed
        order: True when the "right" image shows the scene displaced to the *right*
        (x_r = x_l + d) instead of the usual x_r = x_l - d (the disparity is then the magnitude).
    """
    h, w = left.shape
    r0 = int(cy) + 50 if row_start is None else row_start
    c0, c1 = int(w * (0.5 - col_fraction / 2)), int(w * (0.5 + col_fraction / 2))
    win = cv2.createHanningWindow((c1 - c0, band_px), cv2.CV_32F)
    rows, shift, wts = [], [], []
    for top in range(r0, h - band_px + 1, band_px // 2):
        a = np.ascontiguousarray(left[top:top + band_px, c0:c1], dtype=np.float32)
        b = np.ascontiguousarray(right[top:top + band_px, c0:c1], dtype=np.float32)
        # phaseCorrelate(left, right) returns sx = -d for the usual order x_r = x_l - d
        # (checked on a synthetic pair in tests/sensing/test_importers.py)
        (sx, _sy), resp = cv2.phaseCorrelate(a, b, win)
        if resp >= min_response and sx != 0:
            rows.append(top + band_px / 2 - 0.5)
            shift.append(sx)
            wts.append(resp)
    reversed_pair = bool(shift) and float(np.median(shift)) > 0
    keep = [i for i, sx in enumerate(shift) if (sx > 0) == reversed_pair]
    rows = [rows[i] for i in keep]
    disp = [abs(shift[i]) for i in keep]
    wts = [wts[i] for i in keep]
    if len(rows) < 3:
        return math.nan, math.nan, math.nan, 0, reversed_pair
    v = np.asarray(rows) - cy
    d = np.asarray(disp)
    sw = np.sqrt(np.asarray(wts))
    A = np.column_stack([v, np.ones_like(v)])
    sol, *_ = np.linalg.lstsq(A * sw[:, None], d * sw, rcond=None)
    rms = float(np.sqrt(np.average((A @ sol - d) ** 2, weights=np.asarray(wts))))
    return float(sol[0]), float(sol[1]), rms, len(rows), reversed_pair


def frame_numbers(src: Path) -> list[int]:
    """The frame numbers N of a SurDis sequence folder's ``left/l_img_N.png`` images, sorted."""
    return sorted(int(m.group(1)) for p in (Path(src) / "left").iterdir()
                  if (m := _NUM.search(p.name)))


def read_gray_pair(src: Path, n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Frame ``n``'s left and right images (uint8 gray, as stored; None where a file is missing
    or unreadable)."""
    src = Path(src)
    return (cv2.imread(str(src / "left" / f"l_img_{n}.png"), cv2.IMREAD_GRAYSCALE),
            cv2.imread(str(src / "right" / f"r_img_{n}.png"), cv2.IMREAD_GRAYSCALE))


def measure_pair_alignment(src: Path, camera: CameraModel, numbers: list[int],
                           every: int = 5) -> PairAlignment:
    """The pair's vertical alignment (:func:`assistant.detect.ground_parallax.
    estimate_pair_alignment`) measured on every ``every``-th readable pair of the frames
    ``numbers`` of the sequence folder ``src``. Raises ValueError when no pair can be measured."""
    from assistant.detect.ground_parallax import estimate_pair_alignment

    def pairs() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for n in numbers[::every]:
            lp, rp = read_gray_pair(src, n)
            if lp is not None and rp is not None and lp.shape == rp.shape == (camera.height,
                                                                            camera.width):
                yield lp, rp

    return estimate_pair_alignment(pairs(), camera)


def read_voc(path: Path) -> list[LabelBox]:
    """The boxes of one PASCAL-VOC annotation file, as 0-based-pixel LabelBoxes."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ImportFormatError(f"{path}: not a readable PASCAL-VOC XML file ({exc})") from exc
    boxes = []
    for obj in root.iter("object"):
        name = obj.findtext("name")
        bb = obj.find("bndbox")
        if name is None or bb is None:
            raise ImportFormatError(f"{path}: an <object> lacks <name> or <bndbox>")
        try:
            xmin, ymin, xmax, ymax = (float(bb.findtext(k, "")) for k in
                                      ("xmin", "ymin", "xmax", "ymax"))
        except ValueError as exc:
            raise ImportFormatError(f"{path}: object {name!r}: bad box coordinates") from exc
        # VOC pixel coordinates are 1-based; LabelBox is 0-based (pixel centres at integers)
        boxes.append(LabelBox(name.strip(), xmin - 1.0, ymin - 1.0, xmax - 1.0, ymax - 1.0))
    return boxes


_read_voc = read_voc  # old private name, still used by tests/detect/test_drops.py


def scene_label(boxes: list[LabelBox]) -> SceneLabel:
    """The frame's scene label from its boxes: "down" if a down-step is boxed, else "up" if an
    up-step is, else "none"."""
    labels = {_LABEL_OF_CLASS.get(b.label) for b in boxes}
    for lab in ("down", "up"):
        if lab in labels:
            return lab  # type: ignore[return-value]
    return "none"


def import_surdis(src: str | Path, out: str | Path, *, rig: str | Path | Rig | None = None,
                  overwrite: bool = False, map_scale: float | None = None) -> ImportResult:
    """Convert a SurDis sequence folder into a walk.

    Parameters
    ----------
    src : path
        Folder with ``left/``, ``right/``, ``maps.npz`` and (optionally) ``annotations/``.
    out : path
        Walk directory to write.
    rig : profile name, path or Rig, optional
        Default ``surdis-assumed``.
    map_scale : float, optional
        Map units per pixel of disparity; default: fitted on the ground plane, eq. (2).

    Returns
    -------
    ImportResult
    """
    src = require_dir(Path(src), "a SurDis sequence (left/, right/, maps.npz, annotations/)")
    rig_obj = resolve_rig(rig, DEFAULT_RIG)
    cam = rig_obj.camera
    if cam.baseline_m <= 0:
        raise ImportFormatError(f"rig {rig_obj.name!r}: baseline_m must be > 0 to turn "
                                "disparity into depth")
    for sub in ("left", "right"):
        require_dir(src / sub, f"the {sub} images of a SurDis sequence")
    maps_path = src / "maps.npz"
    if not maps_path.is_file():
        raise ImportFormatError(f"{maps_path}: missing; a SurDis sequence has its maps there")
    try:
        maps = np.load(maps_path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ImportFormatError(f"{maps_path}: not a readable NPZ file ({exc})") from exc
    messages: list[str] = []
    numbers = frame_numbers(src)
    if not numbers:
        raise ImportFormatError(f"{src / 'left'}: no l_img_N.png images")
    frames_in: list[int] = []
    for n in numbers:
        missing = [str(p) for p in (src / "right" / f"r_img_{n}.png",) if not p.is_file()]
        if f"map_{n}" not in maps.files:
            missing.append(f"{maps_path}[map_{n}]")
        if missing:
            messages.append(f"frame {n}: skipped, missing {', '.join(missing)}")
            continue
        frames_in.append(n)
    if not frames_in:
        raise ImportFormatError(f"{src}: no frame has left, right and map")

    # ---- map scale. Preferred: ratio of the ground-line slopes of the map and of the stereo
    # pair's own disparity, eq. (3); fallback: eq. (2) with the rig's assumed camera height.
    map_fits, k_stereo, k_height, heights, pitches = [], [], [], [], []
    reversed_votes: list[bool] = []
    map_of: dict[int, np.ndarray] = {}  # each NPZ member decompressed once
    for n in frames_in:
        m = map_of[n] = maps[f"map_{n}"].astype(np.float32)
        if m.shape != (cam.height, cam.width):
            raise ImportFormatError(f"{maps_path}[map_{n}]: shape {m.shape}, rig {rig_obj.name!r} "
                                    f"expects {(cam.height, cam.width)}")
        a, b, rms = ground_line_fit(m, cam.cy)
        if not (math.isfinite(a) and a > 0 and rms < 1.0):
            continue
        map_fits.append(rms)
        k_h, theta = map_scale_from_ground(a, b, cam.fy, cam.baseline_m, rig_obj.mount.height_m)
        k_height.append(k_h)
        pitches.append(math.degrees(theta))
        left, right = read_gray_pair(src, n)
        if left is None or right is None or left.shape != m.shape or right.shape != m.shape:
            continue
        a_st, _b_st, rms_st, n_bands, rev = stereo_ground_line(left, right, cam.cy)
        if math.isfinite(a_st) and a_st > 0 and n_bands >= 6 and rms_st < 0.5:
            reversed_votes.append(rev)
            k_stereo.append(a / a_st)
            heights.append(cam.baseline_m * math.cos(theta) / a_st)
    # ---- vertical misalignment of the pair (rows), measured on every 5th pair; host stereo and
    # the ground-parallax drop detector (assistant/detect/ground_parallax.py) need it
    try:
        al = measure_pair_alignment(src, cam, frames_in)
        alignment: dict | None = {
            "dy0_px": al.dy0_px, "mag": al.mag, "disparity_sign": al.disparity_sign,
            "pairs": al.pairs,
            "method": ("phase correlation of textured patches, IRLS fit dy = dy0 + mag (v - cy) "
                       "per pair, median over every 5th pair (ground_parallax."
                       "estimate_pair_alignment); the right image row cy + (1 + mag)(v - cy) + "
                       "dy0 matches the left row v, the same magnification assumed along u")}
    except ValueError as exc:
        alignment = None
        messages.append(f"stereo alignment: not measured ({exc})")
    if map_scale is not None:
        if not map_scale > 0:
            raise ImportFormatError(f"map_scale must be > 0, got {map_scale}")
        k_used, method = float(map_scale), "given by the user (--map-scale)"
    elif len(k_stereo) >= 5:
        k_used = float(np.median(k_stereo))
        method = (f"stereo: median over {len(k_stereo)} frames of (map ground-line slope) / "
                  "(ground-line slope of the left/right pair's own disparity, phase correlation)")
    elif k_height:
        k_used = float(np.median(k_height))
        method = (f"assumed height: median over {len(k_height)} frames of eq. (2) with the rig's "
                  f"assumed camera height {rig_obj.mount.height_m} m (stereo slope fit failed)")
        messages.append("map scale: the stereo pair gave no usable ground line; used the rig's "
                        f"assumed camera height {rig_obj.mount.height_m} m instead")
    else:
        raise ImportFormatError(f"{maps_path}: no map shows a ground plane to fit the map "
                                "scale on; pass map_scale (--map-scale) explicitly")
    extra = {
        "dataset": "SurDis (Leong & Lim, NeurIPS 2022 D&B), CC BY-NC-SA 4.0",
        "sequence": src.name,
        "disparity_from_map": "disparity_px = map / map_units_per_px (map <= 0 -> invalid)",
        "depth_from_disparity": "depth_m = fx * baseline_m / disparity_px",
        "map_units_per_px": k_used,
        "map_units_per_px_method": method,
        "ground_fit": {
            "frames": len(map_fits),
            "map_rms_units_median": float(np.median(map_fits)) if map_fits else None,
            "pitch_deg_median": float(np.median(pitches)) if pitches else None,
            "stereo_frames": len(k_stereo),
            "k_stereo_median": float(np.median(k_stereo)) if k_stereo else None,
            "k_stereo_range": [min(k_stereo), max(k_stereo)] if k_stereo else None,
            "camera_height_m_from_stereo_median": float(np.median(heights)) if heights else None,
            "k_assumed_height_median": float(np.median(k_height)) if k_height else None,
            "assumed_height_m": rig_obj.mount.height_m,
        },
        "stereo_pair_reversed": (sum(reversed_votes) > len(reversed_votes) / 2
                                 if reversed_votes else None),
        "stereo_alignment": alignment,
        "stereo_pair_note": ("stereo_pair_reversed = true: the 'right' image shows the scene "
                             "displaced to the RIGHT (x_r = x_l + d), i.e. the pair is stored in "
                             "the opposite order to the usual convention; host stereo matching "
                             "must mirror both images (and the result) to keep the left image "
                             "as reference, or use the stored disparity"),
        "source_frames": frames_in,
        "boxes": "PASCAL-VOC boxes of the left image, converted to 0-based pixels (VOC - 1)",
    }
    fb = cam.fx * cam.baseline_m
    dt_ns = round(1e9 / rig_obj.fps)
    ann_dir = src / "annotations"
    if not ann_dir.is_dir():
        messages.append(f"{ann_dir}: missing; the walk has no box labels")
    notes = ("SurDis sequence; ASSUMED calibration (profile "
             f"{rig_obj.name}); disparity = map / {k_used:.4f}; labels from VOC boxes")
    n_written = 0
    with staged_walk(out, overwrite) as staged:
        with WalkWriter(staged, rig_obj, source="import:surdis",
                        streams=("depth", "disparity", "left", "right"), notes=notes,
                        assumed_calibration=True, extra=extra, overwrite=False) as w:
            w.set_walk_truth(WalkTruth(scenario=f"surdis:{src.name}", seed=None, negative=False,
                                       notes="SurDis VOC box labels per frame; no step geometry"))
            for n in frames_in:
                left = cv2.imread(str(src / "left" / f"l_img_{n}.png"), cv2.IMREAD_UNCHANGED)
                right = cv2.imread(str(src / "right" / f"r_img_{n}.png"), cv2.IMREAD_UNCHANGED)
                bad = [p for p, im in (("left", left), ("right", right))
                       if im is None or im.dtype != np.uint8 or im.shape != (cam.height, cam.width)]
                if bad:
                    messages.append(f"frame {n}: skipped, unreadable or not "
                                    f"{cam.width}x{cam.height} 8-bit gray: {bad}")
                    continue
                m = map_of.pop(n)
                with np.errstate(divide="ignore", invalid="ignore"):
                    disp = np.where(m > 0, m / np.float32(k_used), np.nan).astype(np.float32)
                    depth = (np.float32(fb) / disp).astype(np.float32)
                xml = ann_dir / f"l_img_{n}.xml"
                boxes = read_voc(xml) if xml.is_file() else []
                if ann_dir.is_dir() and not xml.is_file():
                    messages.append(f"frame {n}: no annotation file {xml.name} "
                                    "(treated as no boxes)")
                ts = n * dt_ns
                w.add_frame(FrameBundle(n, ts, depth_m=depth, disparity_px=disp, left=left,
                                        right=right),
                            FrameTruth(n, ts, label=scene_label(boxes), boxes=tuple(boxes)))
                n_written += 1
            w.set_extra("import_messages", messages)
    return ImportResult(Path(out), n_written, tuple(messages))
