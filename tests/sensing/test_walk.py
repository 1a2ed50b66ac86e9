"""Walk writer / reader: round trip, encoding edge cases, validation of corrupt walks."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistant.errors import WalkFormatError
from assistant.sensing.walk import (
    FORMAT_VERSION,
    WalkReader,
    WalkWriter,
    depth_from_png_mm,
    depth_to_png_mm,
    is_walk,
)
from assistant.types import (
    CameraModel,
    FrameBundle,
    FrameTruth,
    ImuSample,
    LabelBox,
    Mount,
    Rig,
    StaircaseTruth,
    StepTruth,
    WalkTruth,
)

W, H = 64, 48


def small_rig(**kw: object) -> Rig:
    return Rig(name="test-rig", camera=CameraModel(50.0, 51.0, 31.5, 23.5, W, H, 0.075),
               mount=Mount("chest", 1.3, 20.0), has_imu=True, has_rgb=True, **kw)  # type: ignore


def make_frame(i: int, rng: np.random.Generator, imu: tuple[ImuSample, ...] = ()) -> FrameBundle:
    depth = rng.uniform(0.3, 9.0, (H, W)).astype(np.float32)
    depth[0, :5] = np.nan
    disp = rng.uniform(0.5, 100.0, (H, W)).astype(np.float32)
    disp[1, :3] = np.nan
    return FrameBundle(
        index=i, timestamp_ns=1_000_000_000 + i * 66_666_667, depth_m=depth, disparity_px=disp,
        left=rng.integers(0, 256, (H, W), dtype=np.uint8),
        right=rng.integers(0, 256, (H, W), dtype=np.uint8),
        rgb=rng.integers(0, 256, (H, W, 3), dtype=np.uint8), imu=imu)


def make_truth(i: int, ts: int) -> FrameTruth:
    pose = np.eye(4)
    pose[:3, 3] = [0.1 * i, 1.0 / 3.0, 1.7]
    return FrameTruth(index=i, timestamp_ns=ts, pose_world_cam=pose,
                      gravity_cam=np.array([0.0, math.cos(0.3), math.sin(0.3)]),
                      in_view=(0,), in_range=(0,), first_step_distance_m={0: 3.0 - 0.1 * i},
                      steps_ahead={0: 7}, label="up",
                      boxes=(LabelBox("down_steps", 1.0, 2.5, 30.0, 40.0),))


def walk_truth() -> WalkTruth:
    step = StepTruth(0.17, 0.29, 1.2, np.array([[0.0, 3.0, 0.17], [1.2, 3.0, 0.17]]),
                     np.arange(24, dtype=np.float64).reshape(8, 3) / 7.0)
    st = StaircaseTruth(id=0, kind="fixed", direction="up", steps=(step, step), riser_m=0.17,
                        tread_m=0.29, width_m=1.2)
    return WalkTruth(scenario="straight-up", seed=42, staircases=(st,), notes="unit test")


def write_walk(path: Path, n: int = 5, streams=("depth", "disparity", "left", "right", "rgb"),
               truth: bool = True, seed: int = 0, overwrite: bool = False) -> list[FrameBundle]:
    rng = np.random.default_rng(seed)
    frames = []
    with WalkWriter(path, small_rig(), source="unit-test", streams=streams,
                    extra={"k": [1, 2]}, overwrite=overwrite) as w:
        for i in range(n):
            t0 = 1_000_000_000 + (i - 1) * 66_666_667
            imu = tuple(ImuSample(t0 + k * 5_000_000 + 1, (0.1 * k, -9.81, 0.2),
                                  (0.01, 0.02 * k, -0.03)) for k in range(13))
            imu = tuple(s for s in imu if s.timestamp_ns <= 1_000_000_000 + i * 66_666_667)
            f = make_frame(i, rng, imu)
            w.add_frame(f, make_truth(i, f.timestamp_ns) if truth else None)
            frames.append(f)
        if truth:
            w.set_walk_truth(walk_truth())
    return frames


def test_round_trip_all_streams(tmp_path: Path) -> None:
    p = tmp_path / "walk"
    frames = write_walk(p)
    assert is_walk(p)
    r = WalkReader(p, skip_bad=False)
    assert len(r) == 5
    assert r.meta.format_version == FORMAT_VERSION
    assert r.meta.closed and r.meta.n_frames == 5
    assert r.meta.extra == {"k": [1, 2]}
    assert r.rig == small_rig()
    assert r.report.skipped == () and not r.report.truncated_tail
    got = list(r)
    assert len(got) == 5
    for a, b in zip(frames, got, strict=True):
        assert a.index == b.index and a.timestamp_ns == b.timestamp_ns
        np.testing.assert_array_equal(a.left, b.left)
        np.testing.assert_array_equal(a.right, b.right)
        np.testing.assert_array_equal(a.rgb, b.rgb)
        assert b.depth_m.dtype == np.float32
        np.testing.assert_array_equal(np.isnan(a.depth_m), np.isnan(b.depth_m))
        np.testing.assert_allclose(b.depth_m, a.depth_m, atol=0.0005 + 1e-6, equal_nan=True)
        np.testing.assert_allclose(b.disparity_px, a.disparity_px, atol=1 / 512 + 1e-6,
                                   equal_nan=True)
    # random access equals iteration
    f3 = r.frame(3)
    np.testing.assert_array_equal(f3.left, got[3].left)
    assert f3.imu == got[3].imu
    assert r.frame(-1).index == 4
    with pytest.raises(IndexError):
        r.frame(5)


def test_imu_assigned_between_frames(tmp_path: Path) -> None:
    p = tmp_path / "walk"
    frames = write_walk(p)
    r = WalkReader(p)
    # IMU in the log: the union of all frames' samples, written once each, in order
    union = sorted({s for f in frames for s in f.imu}, key=lambda s: s.timestamp_ns)
    assert r.imu == tuple(union)
    prev = None
    for f in r:
        for s in f.imu:
            assert s.timestamp_ns <= f.timestamp_ns
            assert prev is None or s.timestamp_ns > prev
        prev = f.timestamp_ns
    assert sum(len(f.imu) for f in r) == len(union)


def test_truth_round_trip_exact(tmp_path: Path) -> None:
    p = tmp_path / "walk"
    write_walk(p)
    r = WalkReader(p)
    wt = r.walk_truth
    ref = walk_truth()
    assert wt is not None
    assert (wt.scenario, wt.seed, wt.notes) == (ref.scenario, ref.seed, ref.notes)
    s0, r0 = wt.staircases[0].steps[0], ref.staircases[0].steps[0]
    assert s0.corners_world.dtype == np.float64
    np.testing.assert_array_equal(s0.corners_world, r0.corners_world)  # exact, not close
    np.testing.assert_array_equal(s0.nosing_world, r0.nosing_world)
    ft = r.frame_truth(2)
    ref_ft = make_truth(2, ft.timestamp_ns)
    np.testing.assert_array_equal(ft.pose_world_cam, ref_ft.pose_world_cam)
    np.testing.assert_array_equal(ft.gravity_cam, ref_ft.gravity_cam)
    assert ft.first_step_distance_m == ref_ft.first_step_distance_m
    assert list(ft.first_step_distance_m) == [0]  # int keys restored
    assert ft.steps_ahead == {0: 7}
    assert ft.boxes == ref_ft.boxes and ft.label == "up" and ft.in_view == (0,)
    assert r.frame_truth(99) is None


def test_depth_encoding_nan_zero_and_clip() -> None:
    d = np.array([[np.nan, 0.0, -1.0, np.inf], [0.0004, 0.0006, 65.535, 65.536],
                  [1.2344, 1.2346, 70.0, 3.0]], dtype=np.float32)
    mm = depth_to_png_mm(d)
    assert mm.dtype == np.uint16
    assert mm.tolist() == [[0, 0, 0, 0], [0, 1, 65535, 0], [1234, 1235, 0, 3000]]
    back = depth_from_png_mm(mm)
    assert np.isnan(back[0]).all() and np.isnan(back[1, 0]) and np.isnan(back[1, 3])
    assert back[2, 3] == np.float32(3.0)


def test_writer_never_deletes_existing_data(tmp_path: Path) -> None:
    p = tmp_path / "walk"
    write_walk(p, n=2)
    with pytest.raises(WalkFormatError, match="already exists"):
        WalkWriter(p, small_rig(), source="x")
    assert len(WalkReader(p)) == 2
    other = tmp_path / "notes"
    other.mkdir()
    (other / "precious.txt").write_text("keep me")
    with pytest.raises(WalkFormatError, match="not a walk"):
        WalkWriter(other, small_rig(), source="x", overwrite=True)
    assert (other / "precious.txt").read_text() == "keep me"
    # overwrite=True replaces a walk
    write_walk(p, n=3, streams=("depth",), truth=False, overwrite=True)
    assert len(WalkReader(p)) == 3


def test_writer_refuses_bad_frames(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    with WalkWriter(tmp_path / "w", small_rig(), source="t", streams=("depth", "left")) as w:
        w.add_frame(make_frame(0, rng))
        with pytest.raises(WalkFormatError, match="not after"):
            w.add_frame(make_frame(0, rng))
        bad = make_frame(1, rng)
        with pytest.raises(WalkFormatError, match="shape"):
            w.add_frame(FrameBundle(1, bad.timestamp_ns, depth_m=bad.depth_m[:10], left=bad.left))
        with pytest.raises(WalkFormatError, match="missing"):
            w.add_frame(FrameBundle(1, bad.timestamp_ns, depth_m=bad.depth_m))
        w.add_frame(bad)
        w.count_dropped(2)
    r = WalkReader(tmp_path / "w", skip_bad=False)
    assert len(r) == 2 and r.meta.dropped_frames == 2
    assert r.frame(1).right is None and r.frame(1).rgb is None


# ------------------------------------------------------------------ corrupt walks


def _corrupt_walk(tmp_path: Path) -> Path:
    p = tmp_path / "walk"
    write_walk(p, n=6, streams=("depth", "left"), truth=False)
    return p


def test_missing_file_reported_and_skipped(tmp_path: Path) -> None:
    p = _corrupt_walk(tmp_path)
    (p / "frames" / "000002_left.png").unlink()
    r = WalkReader(p)
    assert len(r) == 5
    assert [i for i, _ in r.report.skipped] == [2]
    assert "000002_left.png" in r.report.skipped[0][1] and "missing" in r.report.skipped[0][1]
    assert [f.index for f in r] == [0, 1, 3, 4, 5]
    with pytest.raises(WalkFormatError, match=r"000002_left\.png.*frame 2.*missing"):
        WalkReader(p, skip_bad=False)


def test_wrong_size_frame(tmp_path: Path) -> None:
    import cv2

    p = _corrupt_walk(tmp_path)
    cv2.imwrite(str(p / "frames" / "000004_depth.png"), np.zeros((H, W + 1), np.uint16))
    r = WalkReader(p)
    assert [i for i, _ in r.report.skipped] == [4]
    assert "65x48" in r.report.skipped[0][1] and "expected 64x48" in r.report.skipped[0][1]
    with pytest.raises(WalkFormatError, match="frame 4"):
        WalkReader(p, skip_bad=False)


def test_unreadable_png_truncated_and_garbage(tmp_path: Path) -> None:
    p = _corrupt_walk(tmp_path)
    f1 = p / "frames" / "000001_depth.png"
    f1.write_bytes(f1.read_bytes()[:-40])  # truncated
    (p / "frames" / "000003_left.png").write_bytes(b"this is not a png at all" * 4)
    r = WalkReader(p)
    assert sorted(i for i, _ in r.report.skipped) == [1, 3]
    assert len(r) == 4
    # corrupt compressed data with an intact header and trailer: found when decoding
    f5 = p / "frames" / "000005_depth.png"
    data = bytearray(f5.read_bytes())
    data[60:200] = bytes(140)
    f5.write_bytes(bytes(data))
    r = WalkReader(p)
    assert len(r) == 4
    got = [f.index for f in r]
    assert got == [0, 2, 4]
    assert sorted(i for i, _ in r.report.skipped) == [1, 3, 5]
    assert "000005_depth.png" in dict(r.report.skipped)[5]
    r2 = WalkReader(p, skip_bad=True)
    with pytest.raises(WalkFormatError, match="000005_depth.png: frame 5"):
        r2.frame(3)


def test_non_monotonic_timestamps(tmp_path: Path) -> None:
    p = _corrupt_walk(tmp_path)
    idx = p / "frames.jsonl"
    lines = idx.read_text().splitlines(keepends=True)
    rec = json.loads(lines[3])
    rec["t"] = json.loads(lines[1])["t"]
    lines[3] = json.dumps(rec) + "\n"
    idx.write_text("".join(lines))
    r = WalkReader(p)
    assert [i for i, _ in r.report.skipped] == [3]
    assert "non-monotonic" in r.report.skipped[0][1] and "frames.jsonl:4" in r.report.skipped[0][1]
    with pytest.raises(WalkFormatError, match="non-monotonic"):
        WalkReader(p, skip_bad=False)


def test_nan_in_imu_log(tmp_path: Path) -> None:
    p = tmp_path / "walk"
    write_walk(p, n=3, streams=("depth",), truth=False)
    imu = p / "imu.csv"
    lines = imu.read_text().splitlines(keepends=True)
    parts = lines[4].split(",")
    parts[5] = "nan"
    lines[4] = ",".join(parts)
    imu.write_text("".join(lines))
    r = WalkReader(p)
    assert any("imu.csv:5" in m and "NaN" in m for m in r.report.messages)
    n_ok = len(lines) - 2
    assert len(r.imu) == n_ok
    assert all(all(math.isfinite(x) for x in s.gyro_radps) for s in r.imu)
    with pytest.raises(WalkFormatError, match="imu.csv:5"):
        WalkReader(p, skip_bad=False)


def test_cannot_open(tmp_path: Path) -> None:
    with pytest.raises(WalkFormatError, match="not a directory"):
        WalkReader(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(WalkFormatError, match="meta.json: missing"):
        WalkReader(tmp_path / "empty")
    p = _corrupt_walk(tmp_path)
    meta = json.loads((p / "meta.json").read_text())
    meta["format_version"] = FORMAT_VERSION + 1
    (p / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(WalkFormatError, match="format_version"):
        WalkReader(p)
    meta["format_version"] = FORMAT_VERSION
    meta["rig"]["camera"]["fx"] = 0
    (p / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(WalkFormatError, match="fx"):
        WalkReader(p)
    (p / "meta.json").write_text("{not json")
    with pytest.raises(WalkFormatError, match="meta.json"):
        WalkReader(p)
    assert not is_walk(p)


def test_partial_last_lines_are_truncated_tail(tmp_path: Path) -> None:
    p = _corrupt_walk(tmp_path)
    with open(p / "frames.jsonl", "a") as fh:
        fh.write('{"i": 6, "t": 99999999999, "files": {"dep')
    with open(p / "imu.csv", "a") as fh:
        fh.write("99999999999,0.1,0.")
    r = WalkReader(p, skip_bad=False)
    assert len(r) == 6 and r.report.truncated_tail
    assert any("incomplete last line" in m for m in r.report.messages)


def test_imu_numpy_floats_and_no_gyro(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    p = tmp_path / "w"
    with WalkWriter(p, small_rig(), source="t", streams=("left",), imu_has_gyro=False) as w:
        f = make_frame(0, rng)
        w.add_imu([ImuSample(5, tuple(np.float64([0.1, -9.81, 1 / 3])),  # type: ignore[arg-type]
                             (np.float32(1.0), 0.0, 0.0))])
        w.add_imu([ImuSample(6, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0))])  # rejected
        w.add_frame(f)
    r = WalkReader(p, skip_bad=False)
    assert not r.meta.imu_has_gyro
    assert len(r.imu) == 1
    s = r.imu[0]
    assert s.accel_mps2 == (0.1, -9.81, 1 / 3)
    assert all(math.isnan(g) for g in s.gyro_radps)
    assert r.meta.extra["imu_rejected"] == 1
    (s0,) = r.frame(0).imu
    assert (s0.timestamp_ns, s0.accel_mps2) == (5, s.accel_mps2)


def test_corrupt_truth_files(tmp_path: Path) -> None:
    p = tmp_path / "walk"
    write_walk(p, n=3)
    lines = (p / "truth_frames.jsonl").read_text().splitlines(keepends=True)
    rec = json.loads(lines[1])
    rec["label"] = "sideways"
    lines[1] = json.dumps(rec) + "\n"
    (p / "truth_frames.jsonl").write_text("".join(lines))
    t = json.loads((p / "truth.json").read_text())
    t["unknown_key"] = 1
    (p / "truth.json").write_text(json.dumps(t))
    r = WalkReader(p)
    assert len(r) == 3 and r.walk_truth is None
    assert r.frame_truth(1) is None and r.frame_truth(2) is not None
    assert any("truth_frames.jsonl:2" in m and "sideways" in m for m in r.report.messages)
    assert any("truth.json" in m and "unknown_key" in m for m in r.report.messages)
    with pytest.raises(WalkFormatError, match="truth"):
        WalkReader(p, skip_bad=False)


def test_disk_full_mid_line_does_not_corrupt_the_next_frame(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    from assistant.sensing import walk as walk_mod

    rng = np.random.default_rng(5)
    p = tmp_path / "w"
    real_write = walk_mod._AppendLog.write
    fail = {"armed": False}

    def flaky_write(self: object, text: str) -> None:
        if fail["armed"] and text.startswith('{"i":2'):
            fail["armed"] = False
            real_write(self, text[: len(text) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")
        real_write(self, text)

    monkeypatch.setattr(walk_mod._AppendLog, "write", flaky_write)
    with WalkWriter(p, small_rig(), source="t", streams=("left",)) as w:
        for i in range(4):
            fail["armed"] = i == 2
            if i == 2:
                with pytest.raises(OSError):
                    w.add_frame(make_frame(i, rng))
            else:
                w.add_frame(make_frame(i, rng))
    r = WalkReader(p)
    assert r.frame_indices == (0, 1, 3)
    assert len(r.report.skipped) == 1 and "not JSON" in r.report.skipped[0][1]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(min_value=-1.0, max_value=80.0, width=32)
                | st.sampled_from([math.nan, math.inf, -math.inf, 0.0005, 65.535]),
                min_size=1, max_size=64))
def test_depth_encoding_property(values: list[float]) -> None:
    d = np.asarray(values, dtype=np.float32).reshape(1, -1)
    back = depth_from_png_mm(depth_to_png_mm(d))
    for x, y in zip(d.ravel(), back.ravel(), strict=True):
        if np.isfinite(x) and 0.0005 < x < 65.5349:
            # at most half a millimetre off, plus the float32 resolution of the metres read
            # back (3.8e-6 m near 50 m: a fixed 1e-6 slack failed on 51.753498 -> 51.754)
            ulp = float(np.spacing(np.float32(x)))
            assert abs(float(y) - float(x)) <= 0.0005 + 2 * ulp
        elif not np.isfinite(x) or x <= 0.0 or x > 65.5356:
            assert np.isnan(y)  # invalid, never clipped or wrapped


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 3), st.integers(1, 4),
       st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=16, max_size=16))
def test_frame_truth_json_round_trip_property(i: int, n: int, vals: list[float]) -> None:
    from assistant.sensing.walk import to_jsonable, truth_from_jsonable

    pose = np.asarray(vals, dtype=np.float64).reshape(4, 4)
    ft = FrameTruth(index=i, timestamp_ns=10**18 + i, pose_world_cam=pose,
                    first_step_distance_m={k: vals[k] for k in range(n)},
                    steps_ahead={k: k for k in range(n)}, in_view=tuple(range(n)))
    text = json.dumps(to_jsonable(ft), allow_nan=True)
    back = truth_from_jsonable(FrameTruth, json.loads(text))
    np.testing.assert_array_equal(back.pose_world_cam, pose)  # NaN == NaN here, bits exact
    assert back.timestamp_ns == ft.timestamp_ns and back.in_view == ft.in_view
    assert list(back.first_step_distance_m) == list(range(n))
    assert back.steps_ahead == ft.steps_ahead


def test_bad_index_lines(tmp_path: Path) -> None:
    p = _corrupt_walk(tmp_path)
    idx = p / "frames.jsonl"
    lines = idx.read_text().splitlines(keepends=True)
    r1 = json.loads(lines[1])
    r1["files"]["left"] = "../../etc/passwd"
    lines[1] = json.dumps(r1) + "\n"
    r3 = json.loads(lines[3])
    r3["i"] = 2  # repeats the previous index
    lines[3] = json.dumps(r3) + "\n"
    lines[4] = "not json at all\n"
    lines[5] = json.dumps({"i": 5.5, "t": 1, "files": {}}) + "\n"
    idx.write_text("".join(lines))
    r = WalkReader(p)
    assert r.frame_indices == (0, 2)
    reasons = " | ".join(why for _, why in r.report.skipped)
    assert "outside the walk directory" in reasons and "index is not after" in reasons
    assert "frames.jsonl:5: index line is not JSON" in reasons
    assert "frames.jsonl:6: index line lacks" in reasons


def test_reader_stream_subset(tmp_path: Path) -> None:
    p = tmp_path / "walk"
    frames = write_walk(p, n=3)
    (p / "frames" / "000001_rgb.png").unlink()  # irrelevant to a depth + left reader
    r = WalkReader(p, streams=("left", "depth"), skip_bad=False)
    assert r.streams == ("depth", "left") and len(r) == 3
    f = r.frame(1)
    assert f.right is None and f.rgb is None and f.disparity_px is None
    np.testing.assert_array_equal(f.left, frames[1].left)
    assert len(WalkReader(p)) == 2
    with pytest.raises(WalkFormatError, match="requested"):
        WalkReader(p, streams=("depth", "thermal"))


def test_prefetching_iteration_matches(tmp_path: Path) -> None:
    p = tmp_path / "walk"
    write_walk(p, n=6, streams=("depth", "left"), truth=False)
    f3 = p / "frames" / "000003_depth.png"
    data = bytearray(f3.read_bytes())
    data[60:200] = bytes(140)  # corrupt inside, header and trailer intact
    f3.write_bytes(bytes(data))
    plain = list(WalkReader(p))
    r = WalkReader(p)
    ahead = list(r.frames(prefetch=2))
    assert [f.index for f in ahead] == [f.index for f in plain] == [0, 1, 2, 4, 5]
    for a, b in zip(plain, ahead, strict=True):
        np.testing.assert_array_equal(a.left, b.left)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
        assert [s.timestamp_ns for s in a.imu] == [s.timestamp_ns for s in b.imu]
    assert [i for i, _ in r.report.skipped] == [3]
    # abandoning the iterator early shuts the thread down
    it = WalkReader(p).frames(prefetch=3)
    next(it)
    it.close()
