"""Importers on the real data sets (skipped when absent) and on small generated folders."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from assistant.cli import main as cli_main
from assistant.errors import ImportFormatError
from assistant.sensing.importers import get_importer
from assistant.sensing.importers.pcd import import_pcd, read_pcd, recover_intrinsics
from assistant.sensing.importers.surdis import (
    ground_line_fit,
    import_surdis,
    map_scale_from_ground,
    scene_label,
    stereo_ground_line,
)
from assistant.sensing.importers.tum import associate, import_tum, parse_seconds_ns
from assistant.sensing.walk import WalkReader
from assistant.settings import load_rig
from assistant.types import LabelBox
from tests.conftest import real_data

# ------------------------------------------------------------------ SurDis


def test_ground_line_recovers_map_scale_and_pitch() -> None:
    """Eq. (1) forward with known k, h, theta; the fit must give them back."""
    fy, cy, b_m, h_m, theta, k = 350.0, 239.5, 0.03, 1.3, math.radians(19.0), 6.0
    v = np.arange(480, dtype=np.float64)[:, None] * np.ones((1, 752))
    d = (b_m / h_m) * (math.cos(theta) * (v - cy) + fy * math.sin(theta))
    m = (k * d).astype(np.float32)
    m[m <= 0] = 0.0
    a, b, rms = ground_line_fit(m, cy)
    k_fit, th_fit = map_scale_from_ground(a, b, fy, b_m, h_m)
    assert rms < 1e-4
    assert k_fit == pytest.approx(k, rel=1e-4)
    assert th_fit == pytest.approx(theta, abs=1e-5)


def test_stereo_ground_line_measures_disparity() -> None:
    """A textured pair whose right image is the left shifted by d(v) = 0.03 (v - cy) + 4 px."""
    rng = np.random.default_rng(2)
    h, w, cy = 480, 752, 239.5
    left = cv2.GaussianBlur(rng.integers(0, 256, (h, w)).astype(np.float32), (0, 0), 1.2)
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    d = 0.03 * (v - cy) + 4.0
    right = cv2.remap(left, u + d, v, cv2.INTER_LINEAR)  # x_r = x_l - d
    a, b, rms, n, rev = stereo_ground_line(left.astype(np.uint8), right.astype(np.uint8), cy)
    assert n >= 10 and not rev
    assert a == pytest.approx(0.03, abs=0.002) and b == pytest.approx(4.0, abs=0.2)
    assert rms < 0.1
    # the same pair stored in the opposite order, mirrored: same line, flagged reversed
    a2, b2, _, n2, rev2 = stereo_ground_line(right[:, ::-1].astype(np.uint8),
                                             left[:, ::-1].astype(np.uint8), cy)
    assert rev2 is False and a2 == pytest.approx(0.03, abs=0.002)
    a3, _, _, _, rev3 = stereo_ground_line(right.astype(np.uint8), left.astype(np.uint8), cy)
    assert rev3 is True and a3 == pytest.approx(0.03, abs=0.002)


def test_scene_label_prefers_down() -> None:
    box = LabelBox("mixed_gradient", 0, 0, 1, 1)
    assert scene_label([box]) == "none"
    assert scene_label([box, LabelBox("up_steps", 0, 0, 1, 1)]) == "up"
    assert scene_label([LabelBox("up_steps", 0, 0, 1, 1), LabelBox("down_steps", 0, 0, 1, 1)]
                       ) == "down"


def test_surdis_real(surdis_walk: tuple[Path, Path]) -> None:
    src, out = surdis_walk
    r = WalkReader(out, skip_bad=False)
    assert len(r) == 50 and r.report.skipped == ()
    assert r.meta.assumed_calibration and r.rig.assumed and r.rig.name == "surdis-assumed"
    assert r.meta.streams == ("depth", "disparity", "left", "right")
    assert r.frame_indices == tuple(range(18, 68))
    k = r.meta.extra["map_units_per_px"]
    assert r.meta.extra["map_units_per_px_method"].startswith("stereo")
    fit = r.meta.extra["ground_fit"]
    assert fit["stereo_frames"] >= 45
    assert 4.2 < k < 5.6  # map ground slope / the stereo pair's own ground slope, eq. (3)
    assert 0.85 < fit["camera_height_m_from_stereo_median"] < 1.2  # with the 30 mm baseline
    assert 15.0 < fit["pitch_deg_median"] < 23.0
    assert r.meta.extra["stereo_pair_reversed"] is True  # measured on surdis-21
    al = r.meta.extra["stereo_alignment"]  # the right image ~1.2 px low, ~0.5 % larger
    assert al["disparity_sign"] == 1 and al["pairs"] >= 5
    assert -1.5 < al["dy0_px"] < -0.9 and 0.002 < al["mag"] < 0.008
    # labels: a down-step in every frame except l_img_52
    labels = {i: r.frame_truth(i).label for i in r.frame_indices}
    assert [i for i, lab in labels.items() if lab != "down"] == [52]
    ft = r.frame_truth(21)
    assert LabelBox("down_steps", 346.0, 219.0, 720.0, 312.0) in ft.boxes  # VOC 347,220,721,313
    assert {b.label for b in ft.boxes} == {"down_steps", "mixed_gradient"}
    # content: images bit-exact, disparity = map / k, depth = f B / disparity
    f = r.frame(3)
    assert f.index == 21
    np.testing.assert_array_equal(
        f.left, cv2.imread(str(src / "left" / "l_img_21.png"), cv2.IMREAD_UNCHANGED))
    np.testing.assert_array_equal(
        f.right, cv2.imread(str(src / "right" / "r_img_21.png"), cv2.IMREAD_UNCHANGED))
    m = np.load(src / "maps.npz")["map_21"]
    ok = m > 0.5
    np.testing.assert_allclose(f.disparity_px[ok] * k, m[ok], atol=k / 512 + 1e-4)
    assert np.isnan(f.disparity_px[m <= 0]).all()
    fb = r.rig.camera.fx * r.rig.camera.baseline_m
    v, u = 440, 376
    assert f.depth_m[v, u] == pytest.approx(fb * k / m[v, u], abs=0.0006)
    # the ground at the bottom of the image is about a metre away
    assert 0.8 < float(np.nanmedian(f.depth_m[460:, 300:450])) < 1.5


def test_surdis_missing_maps(tmp_path: Path) -> None:
    src = tmp_path / "seq"
    (src / "left").mkdir(parents=True)
    (src / "right").mkdir()
    with pytest.raises(ImportFormatError, match=r"maps\.npz: missing"):
        import_surdis(src, tmp_path / "w")


# ------------------------------------------------------------------ KIT


def test_kit_real(tmp_path: Path) -> None:
    src = real_data("kit-negatives")
    out = tmp_path / "kit"
    res = get_importer("kit-disparity")(src, out, repeat=2)
    n_pairs = len(list(src.glob("*.rect.disp.png")))
    assert res.n_frames == 2 * n_pairs
    assert any("411d" in m and "not imported" in m for m in res.messages)
    r = WalkReader(out, skip_bad=False)
    assert len(r) == 2 * n_pairs
    assert r.walk_truth is not None and r.walk_truth.negative
    assert all(r.frame_truth(i).label == "none" for i in r.frame_indices)
    assert r.rig.name == "kit-negatives" and not r.meta.assumed_calibration
    seg = r.meta.extra["segments"][1]
    f = r.frame(seg["first_index"])
    dpng = cv2.imread(str(src / seg["file"]), cv2.IMREAD_UNCHANGED)
    expected = dpng.astype(np.float32) / 256.0
    expected[dpng == 0] = np.nan
    np.testing.assert_array_equal(f.disparity_px, expected)  # lossless
    v, u = np.argwhere(dpng > 0)[len(np.argwhere(dpng > 0)) // 2]
    fb = 468.266 * 0.1396954
    assert f.depth_m[v, u] == pytest.approx(fb / (dpng[v, u] / 256.0), abs=0.0006)
    gray = cv2.imread(str(src / seg["file"].replace(".disp.png", ".png")), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(f.left, gray)
    # the held frames are identical; stills are 1 s apart
    ts = r.timestamps_ns
    assert ts[1] - ts[0] == 100_000_000 and ts[2] - ts[1] == 1_100_000_000


# ------------------------------------------------------------------ PCD


def test_pcd_real(tmp_path: Path) -> None:
    src = real_data("cityu-pcd")
    res = import_pcd(src, tmp_path / "pcd")
    assert res.n_frames == 1
    r = WalkReader(tmp_path / "pcd", skip_bad=False)
    c = r.rig.camera
    assert (c.width, c.height) == (320, 240)
    assert c.fx == pytest.approx(262.5, abs=1e-3) and c.fy == pytest.approx(262.5, abs=1e-3)
    assert c.cx == pytest.approx(159.5, abs=1e-3) and c.cy == pytest.approx(119.5, abs=1e-3)
    assert r.meta.extra["recovered_intrinsics"]["rms_u_px"] < 1e-3
    pcd_file = next(src.glob("*.pcd"))
    assert r.timestamps_ns[0] == 1347691665_301914845
    # independent check against the text of the file: point (u, v) is data line v * 320 + u
    text = pcd_file.read_text().splitlines()
    start = next(i for i, s in enumerate(text) if s.startswith("DATA")) + 1
    f = r.frame(0)
    n_checked = 0
    for v, u in ((120, 160), (200, 100), (60, 250), (230, 10)):
        x, y, z, rgbf = text[start + v * 320 + u].split()
        if z == "nan":
            assert np.isnan(f.depth_m[v, u])
            continue
        assert f.depth_m[v, u] == pytest.approx(float(z), abs=0.0005 + 1e-6)
        bits = struct.unpack("<I", struct.pack("<f", float(rgbf)))[0]
        assert tuple(f.rgb[v, u]) == ((bits >> 16) & 255, (bits >> 8) & 255, bits & 255)
        n_checked += 1
    assert n_checked >= 2
    assert np.isfinite(f.depth_m).mean() > 0.5
    assert r.meta.streams == ("depth", "left", "rgb")
    np.testing.assert_array_equal(f.left, cv2.cvtColor(f.rgb, cv2.COLOR_RGB2GRAY))


def _write_pcd(path: Path, fx: float, fy: float, cx: float, cy: float, w: int, h: int,
               binary: bool) -> np.ndarray:
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    z = 1.0 + 0.01 * uu + 0.02 * vv
    z[0, 0] = np.nan
    x, y = (uu - cx) / fx * z, (vv - cy) / fy * z
    rgb_bits = ((uu.astype(np.uint32) * 7) << 16) | ((vv.astype(np.uint32) * 5) << 8) | 3
    rgbf = rgb_bits.astype(np.uint32).view(np.float32)
    head = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\n"
            f"COUNT 1 1 1 1\nWIDTH {w}\nHEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {w * h}\n"
            f"DATA {'binary' if binary else 'ascii'}\n")
    rec = np.stack([x.astype(np.float32), y.astype(np.float32), z.astype(np.float32), rgbf],
                   axis=-1).reshape(-1, 4)
    if binary:
        path.write_bytes(head.encode() + rec.astype("<f4").tobytes())
    else:
        body = "\n".join(" ".join(f"{v:.9g}" for v in row) for row in rec.tolist())
        path.write_text(head + body + "\n")
    return rgb_bits


@pytest.mark.parametrize("binary", [False, True])
def test_pcd_generated_intrinsics(tmp_path: Path, binary: bool) -> None:
    rgb_bits = _write_pcd(tmp_path / "cloud.pcd", 300.0, 310.0, 31.5, 20.0, 64, 40, binary)
    cloud = read_pcd(tmp_path / "cloud.pcd")
    intr = recover_intrinsics(cloud.xyz)
    assert (intr.fx, intr.fy, intr.cx, intr.cy) == pytest.approx((300, 310, 31.5, 20.0),
                                                                 abs=1e-3)
    assert cloud.rgb[3, 5].tolist() == [35, 15, 3]
    assert np.isnan(cloud.depth_m[0, 0])
    assert int(rgb_bits[3, 5]) == (35 << 16) | (15 << 8) | 3
    res = import_pcd(tmp_path / "cloud.pcd", tmp_path / "w", rig="oakd-chest")
    r = WalkReader(tmp_path / "w")
    assert res.n_frames == 1 and r.rig.camera.width == 64
    assert r.timestamps_ns[0] == 0 and any("timestamp" in m for m in res.messages)


def test_pcd_refuses_unorganized_and_truncated(tmp_path: Path) -> None:
    p = tmp_path / "u.pcd"
    p.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\n"
                 "HEIGHT 1\nPOINTS 3\nDATA ascii\n1 2 3\n1 2 3\n1 2 3\n")
    with pytest.raises(ImportFormatError, match="not organized"):
        read_pcd(p)
    _write_pcd(tmp_path / "t.pcd", 300.0, 300.0, 31.5, 20.0, 64, 40, binary=False)
    txt = (tmp_path / "t.pcd").read_text()
    (tmp_path / "t.pcd").write_text(txt[: len(txt) // 2])
    with pytest.raises(ImportFormatError, match="truncated"):
        read_pcd(tmp_path / "t.pcd")


# ------------------------------------------------------------------ TUM


def make_tum(root: Path) -> dict:
    """A tiny TUM-layout folder: 4 depth, 5 rgb (one depth has no partner), accelerometer."""
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rng = np.random.default_rng(7)
    d_ts = ["1305031102.160407", "1305031102.194330", "1305031102.226738", "1305031102.900000"]
    r_ts = ["1305031102.165407", "1305031102.199330", "1305031102.221738", "1305031102.275326",
            "1305031103.500000"]
    depth_imgs, rgb_imgs = [], []
    lines = ["# depth maps", "# file: 'rgbd_dataset_freiburg1_xyz.bag'", "# timestamp filename"]
    for t in d_ts:
        img = rng.integers(2000, 20000, (480, 640), dtype=np.uint16)
        img[:4, :4] = 0
        cv2.imwrite(str(root / "depth" / f"{t}.png"), img)
        depth_imgs.append(img)
        lines.append(f"{t} depth/{t}.png")
    (root / "depth.txt").write_text("\n".join(lines) + "\n")
    lines = ["# color images", "# timestamp filename"]
    for t in r_ts:
        img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
        cv2.imwrite(str(root / "rgb" / f"{t}.png"), img)
        rgb_imgs.append(img)
        lines.append(f"{t} rgb/{t}.png")
    (root / "rgb.txt").write_text("\n".join(lines) + "\n")
    acc = ["# accelerometer data", "# timestamp ax ay az"]
    acc_ts = [f"1305031102.{150000 + 10000 * k:06d}" for k in range(30)]
    for k, t in enumerate(acc_ts):
        acc.append(f"{t} {-0.1 * k:.4f} -9.8 0.3")
    (root / "accelerometer.txt").write_text("\n".join(acc) + "\n")
    return {"d_ts": d_ts, "r_ts": r_ts, "depth": depth_imgs, "rgb": rgb_imgs, "acc_ts": acc_ts}


def test_parse_seconds_and_associate() -> None:
    assert parse_seconds_ns("1305031102.175304", "x") == 1305031102_175304000
    assert parse_seconds_ns("12", "x") == 12_000_000_000
    with pytest.raises(ImportFormatError):
        parse_seconds_ns("12.3e4", "x")
    a = np.array([0, 100, 200, 1000])
    b = np.array([10, 95, 260, 205])
    assert associate(a, b, 20) == [(0, 0), (1, 1), (2, 3)]


def test_tum_generated(tmp_path: Path) -> None:
    src = tmp_path / "rgbd_dataset_tiny"
    info = make_tum(src)
    res = import_tum(src, tmp_path / "w")
    assert res.n_frames == 3
    assert any("no RGB image within" in m for m in res.messages)
    r = WalkReader(tmp_path / "w", skip_bad=False)
    assert len(r) == 3 and r.meta.streams == ("depth", "left", "rgb")
    assert r.meta.assumed_calibration and not r.meta.imu_has_gyro
    assert r.rig.camera.fx == 525.0
    assert r.timestamps_ns.tolist() == [parse_seconds_ns(t, "") for t in info["d_ts"][:3]]
    for pos in range(3):
        f = r.frame(pos)
        d = info["depth"][pos]
        np.testing.assert_allclose(f.depth_m, np.where(d > 0, d / 5000.0, np.nan),
                                   atol=0.0005 + 1e-6, equal_nan=True)
        np.testing.assert_array_equal(f.rgb, cv2.cvtColor(info["rgb"][pos], cv2.COLOR_BGR2RGB))
        np.testing.assert_array_equal(f.left, cv2.cvtColor(info["rgb"][pos], cv2.COLOR_BGR2GRAY))
    # IMU: every accelerometer sample is in the log, no gyro, split between frames
    assert len(r.imu) == 30
    assert r.imu[3].accel_mps2 == (-0.3, -9.8, 0.3)
    assert all(math.isnan(g) for g in r.imu[3].gyro_radps)
    frames = list(r)
    assert [len(f.imu) for f in frames] == [2, 3, 3]  # t <= .160407, (.160407, .194330], ...


def test_tum_cli_and_never_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    src = tmp_path / "tum"
    make_tum(src)
    out = tmp_path / "walk"
    assert cli_main(["import", "tum", str(src), str(out)]) == 0
    assert "wrote 3 frames" in capsys.readouterr().out
    assert cli_main(["import", "tum", str(src), str(out)]) == 1
    assert "already exists" in capsys.readouterr().err
    assert cli_main(["import", "tum", str(src), str(out), "--overwrite", "--rig",
                     str(Path(load_rig.__code__.co_filename).parent.parent / "profiles" / "rigs"
                         / "oakd-chest.toml")]) == 1  # 640x400 rig: size mismatch, refused
    assert "does not match the rig" in capsys.readouterr().err
    assert len(WalkReader(out)) == 3  # the failed import left the previous walk intact
    assert not out.with_name(out.name + ".importing").exists()
