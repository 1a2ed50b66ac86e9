"""Depth-profile features (Munoz et al. 2016, Sec. 3.3): invalid depth, resampling, invariances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from assistant.detect.profile import (
    FLOOR_LENGTH,
    GEOM_SAMPLES,
    INVARIANT_LENGTH,
    INVARIANT_UPWARD_INDEX,
    KNEE_LENGTH,
    RAW_LENGTH,
    SHAPE_LENGTH,
    STEP_LENGTH,
    STRUCTURE_LENGTH,
    UPWARD_LENGTH,
    clean_profile,
    estimate_pitch_manhattan,
    fill_invalid,
    floor_height_features,
    floor_relative_height,
    geometry_curves,
    knee_features,
    pitch_to_gravity,
    profile_features,
    raw_features,
    requantise_disparity,
    resample,
    running_median,
    shape_features,
    smooth_inverse_depth,
    step_features,
    steps_features,
    structure_features,
    upward_features,
    upward_knee_features,
)

FY, CY, N = 400.0, 200.0, 400


def _polyline(stairs: str | None, riser: float, tread: float, start_m: float,
              n_steps: int = 10) -> np.ndarray:
    """(K, 2) vertices (forward, up) of the ground: floor, then a flight up / down."""
    pts = [(-1.0, 0.0), (start_m, 0.0)]
    if stairs is not None:
        s = 1.0 if stairs == "up" else -1.0
        x, y = start_m, 0.0
        for _ in range(n_steps):
            if s > 0:
                pts += [(x, y + riser), (x + tread, y + riser)]
            else:
                pts += [(x + tread, y), (x + tread, y - riser)]
            x, y = x + tread, y + s * riser
        pts.append((x + 30.0, y))
    else:
        pts.append((40.0, 0.0))
    return np.array(pts)


def column_profile(height_m: float, pitch_deg: float, stairs: str | None = None,
                   riser: float = 0.17, tread: float = 0.29, start_m: float = 2.0,
                   fy: float = FY, cy: float = CY, n: int = N, max_m: float = 15.0) -> np.ndarray:
    """Exact depth z along the centre column of a pinhole camera at ``height_m`` pitched down by
    ``pitch_deg`` over a floor (optionally a flight up / down starting ``start_m`` ahead): each
    pixel ray is intersected with the (forward, up) ground polyline; nearest hit wins."""
    p = math.radians(pitch_deg)
    off = np.arctan((np.arange(n) - cy) / fy)
    a = p + off  # ray angles below horizontal
    d = np.stack([np.cos(a), -np.sin(a)], axis=1)
    o = np.array([0.0, height_m])
    poly = _polyline(stairs, riser, tread, start_m)
    best = np.full(n, np.inf)
    for q0, q1 in zip(poly[:-1], poly[1:], strict=True):
        e = q1 - q0
        den = d[:, 0] * (-e[1]) - d[:, 1] * (-e[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            rhs = q0 - o
            t = (rhs[0] * (-e[1]) - rhs[1] * (-e[0])) / den
            u = (d[:, 0] * rhs[1] - d[:, 1] * rhs[0]) / den
        hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        best = np.where(hit & (t < best), t, best)
    z = best * np.cos(off)
    z[~np.isfinite(z) | (z > max_m)] = np.nan
    return z


def test_clean_profile_turns_every_invalid_value_into_nan() -> None:
    p = np.array([1.0, 0.0, np.inf, -2.0, np.nan, 30.0, 2.5])
    c = clean_profile(p, max_m=20.0)
    assert np.isnan(c[[1, 2, 3, 4, 5]]).all()
    assert c[0] == 1.0 and c[6] == 2.5


def test_fill_invalid_interpolates_and_handles_all_invalid() -> None:
    f = fill_invalid(np.array([np.nan, 1.0, np.nan, 3.0, np.nan]), 9.0)
    assert np.allclose(f, [1.0, 1.0, 2.0, 3.0, 3.0])
    assert np.allclose(fill_invalid(np.full(4, np.nan), 9.0), 9.0)


def test_raw_features_have_fixed_length_and_unit_range() -> None:
    p = np.linspace(5.0, 1.0, 480)
    p[::7] = np.inf
    p[3] = 0.0
    f = raw_features(p)
    assert f.shape == (RAW_LENGTH,) and np.isfinite(f).all()
    assert 0.0 < f.min() and f.max() <= 1.0
    assert np.allclose(resample(np.arange(5.0), 9), np.linspace(0, 4, 9))


def test_shape_features_survive_a_change_of_camera_height() -> None:
    a = column_profile(1.6, 25.0, "up")
    k = 1.25  # everything 25 % larger (camera height and stairs): every depth x 1.25
    b = column_profile(1.6 * k, 25.0, "up", riser=0.17 * k, tread=0.29 * k, start_m=2.0 * k)
    assert np.allclose(b, a * k, equal_nan=True)
    fa, fb = shape_features(a), shape_features(b)
    assert fa.shape == (SHAPE_LENGTH,)
    assert np.allclose(fa, fb, atol=1e-6)
    with pytest.raises(ValueError, match="at least 16"):
        shape_features(np.ones(5))


def test_geometry_curves_put_a_floor_at_zero_height_for_any_pitch() -> None:
    for pitch in (15.0, 30.0, 45.0):
        z = column_profile(1.5, pitch)
        d, h = geometry_curves(z, fx=FY, fy=FY, cx=320.0, cy=CY,
                               gravity_cam=pitch_to_gravity(math.radians(pitch)))
        assert d.size > 50
        assert np.max(np.abs(h)) < 0.03


def test_geometry_curves_show_the_steps_rise_and_drop() -> None:
    up = column_profile(1.5, 30.0, "up")
    down = column_profile(1.5, 30.0, "down")
    g = pitch_to_gravity(math.radians(30.0))
    _, hu = geometry_curves(up, fx=FY, fy=FY, cx=320.0, cy=CY, gravity_cam=g)
    _, hd = geometry_curves(down, fx=FY, fy=FY, cx=320.0, cy=CY, gravity_cam=g)
    assert hu.max() > 0.5
    assert hd.min() < -0.3
    fu = profile_features(up, "geometry", fx=FY, fy=FY, cx=320.0, cy=CY, gravity_cam=g)
    assert fu.ndim == 1 and fu.size > 2 * GEOM_SAMPLES and np.isfinite(fu).all()


def test_manhattan_pitch_estimate_recovers_the_pitch_of_a_stair_profile() -> None:
    for pitch in (10.0, 25.0, 40.0):
        z = column_profile(1.5, pitch, "up", start_m=1.0)
        v = np.arange(N, dtype=float)
        y = (v - CY) / FY * z
        est = estimate_pitch_manhattan(y, z, prior_rad=math.radians(25.0))
        assert math.degrees(est) == pytest.approx(pitch, abs=3.0)


def test_unknown_feature_kind_is_an_error() -> None:
    with pytest.raises(ValueError, match="unknown feature kind"):
        profile_features(np.ones(50), "wavelet")  # type: ignore[arg-type]


def test_running_median_matches_numpy_median_per_window() -> None:
    rng = np.random.default_rng(3)
    v = rng.normal(size=60)
    got = running_median(v, 7)
    padded = np.pad(v, 3, mode="edge")
    want = np.array([np.median(padded[i:i + 7]) for i in range(v.size)])
    assert np.allclose(got, want)


def test_step_features_see_the_treads_of_a_flight_and_not_a_floor_or_wall() -> None:
    up = column_profile(1.5, 25.0, "up", start_m=2.0)  # steps fill most of the column
    floor = column_profile(1.5, 30.0)
    wall = np.full(N, 2.0) + np.linspace(0.0, 0.2, N)  # near-constant depth: a wall ahead
    su, sf, sw = step_features(up), step_features(floor), step_features(wall)
    assert su.shape == (STEP_LENGTH,)
    # Treads and risers alternate: many spikes, and they carry much of the depth variation.
    assert su[0] > 1.0 and sf[0] < 0.5 and sw[0] < 0.5
    assert su[1] > 0.3 > max(sf[1], sw[1])
    f = profile_features(up, "steps")
    assert f.shape == (SHAPE_LENGTH + STEP_LENGTH,) and np.isfinite(f).all()
    assert np.allclose(f, steps_features(up))


def test_step_features_survive_a_change_of_camera_height_and_sampling() -> None:
    a = column_profile(1.6, 25.0, "up")
    k = 1.25
    b = column_profile(1.6 * k, 25.0, "up", riser=0.17 * k, tread=0.29 * k, start_m=2.0 * k,
                       max_m=15.0 * k)
    # near_m scaled too, so the same rows count as near
    assert np.allclose(step_features(a), step_features(b, near_m=6.0 * k, max_m=20.0 * k),
                       atol=1e-6)
    # a profile of 752 samples reads like its 376-sample version
    c = column_profile(1.6, 25.0, "up", fy=2 * FY, cy=2 * CY, n=2 * N)
    assert np.allclose(step_features(c), step_features(a), atol=0.6)


def test_step_features_of_far_or_empty_profiles_are_zero() -> None:
    assert np.allclose(step_features(np.full(100, np.inf)), 0.0)
    assert np.allclose(step_features(np.full(100, 12.0)), 0.0)
    with pytest.raises(ValueError, match="at least 16"):
        step_features(np.ones(5))


def test_structure_features_are_steps_without_the_reach_quantiles() -> None:
    down = column_profile(1.5, 25.0, "down", start_m=3.0)
    s, f = steps_features(down), structure_features(down)
    assert f.shape == (STRUCTURE_LENGTH,) == (11,)
    assert np.allclose(f[:9], s[:9]) and np.allclose(f[9:], s[13:])
    assert np.allclose(profile_features(down, "structure"), f)


def test_structure_features_survive_a_change_of_camera_height() -> None:
    k = 1.3
    for stairs in ("up", "down", None):
        a = column_profile(1.5, 25.0, stairs, start_m=3.0)
        b = column_profile(1.5 * k, 25.0, stairs, riser=0.17 * k, tread=0.29 * k,
                           start_m=3.0 * k, max_m=15.0 * k)
        fa = structure_features(a)
        fb = np.concatenate([shape_features(b, max_m=20.0 * k, far_m=10.0 * k)[:9],
                             step_features(b, near_m=6.0 * k, max_m=20.0 * k)])
        assert np.allclose(fa, fb, atol=1e-6), stairs


def test_structure_features_tell_a_drop_from_a_floor() -> None:
    # The largest upward log-depth jump of a flight seen from its top is large; a floor has none.
    down = structure_features(column_profile(1.5, 25.0, "down", start_m=3.0))
    floor = structure_features(column_profile(1.5, 25.0))
    assert down[1] > 0.2 > floor[1]


def test_upward_features_are_structure_without_the_downward_jump() -> None:
    down = column_profile(1.5, 25.0, "down", start_m=3.0)
    s, f = structure_features(down), upward_features(down)
    assert f.shape == (UPWARD_LENGTH,) == (10,)
    assert np.allclose(f[:4], s[:4]) and np.allclose(f[4:], s[5:])
    assert np.allclose(profile_features(down, "upward"), f)


def test_a_lintel_above_the_floor_is_a_downward_jump_that_upward_leaves_out() -> None:
    # Something near at the top of the column (a lintel, 2.5 m away, over a floor that runs on)
    # is a large downward jump: the descriptor ``upward`` drops. Everything else is shared.
    floor = column_profile(1.5, 25.0)
    lintel = floor.copy()
    lintel[:40] = 2.5
    s_floor, s_lintel = structure_features(floor), structure_features(lintel)
    assert s_lintel[4] > s_floor[4] + 0.3
    assert np.allclose(upward_features(lintel), np.delete(s_lintel, 4))


def test_knee_features_tell_a_face_an_incline_and_a_drop_apart() -> None:
    # Floor, then what it runs into: a vertical face (shelving, a wall) leaves the inverse depth
    # flat above the break (slope ratio ~ 0, no jump); an up flight is an incline (ratio between
    # 0 and 1); a drop seen from its top is a jump to a farther surface.
    floor = column_profile(1.5, 25.0)
    face = floor.copy()
    rows = np.arange(N)
    knee_row = 200
    face[rows < knee_row] = floor[knee_row]  # a fronto-parallel face from row 200 up
    up = column_profile(1.5, 25.0, "up", start_m=2.5)
    down = column_profile(1.5, 25.0, "down", start_m=3.0)
    kf, ku, kd, kfl = (knee_features(p) for p in (face, up, down, floor))
    assert kf.shape == (KNEE_LENGTH,) and np.isfinite(np.vstack([kf, ku, kd, kfl])).all()
    assert abs(kf[0]) < 0.1 and abs(kf[1]) < 0.05
    assert abs(kf[2] - knee_row / N) < 0.05
    assert 0.1 < ku[0] < 0.9
    assert kd[1] > 0.2 > max(abs(kf[1]), abs(kfl[1]))
    steep = knee_features(column_profile(1.5, 45.0))  # a floor that fills the whole column
    assert abs(steep[0] - 1.0) < 0.05 and abs(steep[1]) < 0.01  # one plane: one slope, no jump


def test_knee_features_survive_a_change_of_camera_height() -> None:
    a = knee_features(column_profile(1.2, 25.0, "up", start_m=2.0))
    b = knee_features(column_profile(1.2, 25.0, "up", start_m=2.0) * 1.4)  # every depth x1.4
    assert np.allclose(a, b, atol=1e-9)


def test_upward_knee_is_upward_plus_a_knee_block_zero_on_the_real_camera() -> None:
    down = column_profile(1.5, 25.0, "down", start_m=3.0)
    f = profile_features(down, "upward_knee")
    r = profile_features(down, "upward_knee", sensor="real")
    assert f.shape == r.shape == (UPWARD_LENGTH + KNEE_LENGTH,)
    assert np.allclose(f[:UPWARD_LENGTH], upward_features(down))
    assert np.allclose(f[UPWARD_LENGTH:], knee_features(down))
    assert np.allclose(r[:UPWARD_LENGTH], f[:UPWARD_LENGTH]) and not r[UPWARD_LENGTH:].any()
    with pytest.raises(ValueError, match="sensor"):
        profile_features(down, "upward_knee", sensor="zed")  # type: ignore[arg-type]


def test_upward_knee_dk_puts_each_sensors_knee_block_in_its_own_columns() -> None:
    down = column_profile(1.5, 25.0, "down", start_m=3.0)
    n = UPWARD_LENGTH + KNEE_LENGTH
    p = profile_features(down, "upward_knee_dk")
    r = profile_features(down, "upward_knee_dk", sensor="real")
    assert p.shape == r.shape == (UPWARD_LENGTH + 2 * KNEE_LENGTH,)
    assert np.allclose(p[:n], profile_features(down, "upward_knee"))  # pipeline: as upward_knee
    assert not p[n:].any() and not r[UPWARD_LENGTH:n].any()
    assert np.allclose(r[:UPWARD_LENGTH], upward_features(down))
    assert np.allclose(r[n:], knee_features(down)) and knee_features(down).any()
    with pytest.raises(ValueError, match="sensor"):
        profile_features(down, "upward_knee_dk", sensor="zed")  # type: ignore[arg-type]


def test_smooth_inverse_depth_keeps_planes_and_removes_disparity_quantisation() -> None:
    # A floor seen by the centre column: inverse depth linear in the row, so the box filter
    # leaves it unchanged away from the ends.
    z = column_profile(1.6, 30.0)
    ok = np.isfinite(z)
    sm = smooth_inverse_depth(z, 11)
    assert np.array_equal(np.isfinite(sm), ok)
    inner = np.flatnonzero(ok)[6:-6]
    assert np.allclose(sm[inner], z[inner], rtol=1e-9)
    # The same floor quantised like the OAK-D (1/8 px disparity: 0.0038 1/m steps): the spikes
    # of the step-edge detector are the quantisation's, and smoothing removes them.
    zq = z.copy()
    zq[ok] = 1.0 / (np.round(1.0 / z[ok] / 0.0038) * 0.0038)
    assert step_features(zq)[0] > 5.0
    assert step_features(smooth_inverse_depth(zq, 11))[0] < 1.0
    assert step_features(z)[0] < 1.0
    # a flight's risers survive as spikes (they span more than the window)
    up = column_profile(1.6, 30.0, "up", start_m=1.5)
    assert step_features(smooth_inverse_depth(up, 11))[0] > step_features(z)[0]
    # invalid samples stay invalid, window 1 is the cleaned profile, even windows are refused
    zn = z.copy()
    zn[[5, 50, 200]] = [np.inf, 0.0, np.nan]
    assert np.isnan(smooth_inverse_depth(zn, 11)[[5, 50, 200]]).all()
    assert np.array_equal(smooth_inverse_depth(zn, 1), clean_profile(zn), equal_nan=True)
    with pytest.raises(ValueError, match="odd"):
        smooth_inverse_depth(z, 10)


def test_requantise_disparity_puts_a_smooth_profile_on_the_oakd_disparity_grid() -> None:
    fb = 441.25 * 0.075  # oakd-helmet fx * baseline
    z = column_profile(1.6, 30.0, "down", start_m=2.0)
    ok = np.isfinite(z)
    q = requantise_disparity(z, fb, noise_px=0.0)
    assert np.array_equal(np.isfinite(q), ok)
    # every depth is fB / (k / 8) for an integer k: inverse depth on a 0.0038 1/m grid
    k = fb / q[ok] * 8.0
    assert np.allclose(k, np.round(k), atol=1e-6)
    assert np.max(np.abs(q[ok] - z[ok]) / z[ok] ** 2) <= 1.0 / (16 * fb) + 1e-9  # half a step
    # a smooth floor has no spikes, requantised it has many (as the simulated OAK-D's)
    floor = column_profile(1.6, 30.0)
    assert step_features(floor)[0] < 1.0 < 5.0 < step_features(
        requantise_disparity(floor, fb, noise_px=0.0))[0]
    # noise: reproducible from the generator, and it changes the profile
    a = requantise_disparity(z, fb, rng=np.random.default_rng(3))
    b = requantise_disparity(z, fb, rng=np.random.default_rng(3))
    assert np.array_equal(a, b, equal_nan=True) and not np.array_equal(a, q, equal_nan=True)
    with pytest.raises(ValueError, match="rng"):
        requantise_disparity(z, fb)
    with pytest.raises(ValueError, match="fx"):
        requantise_disparity(z, 0.0, noise_px=0.0)


@pytest.mark.parametrize(("height_m", "pitch_deg", "fy", "start_m"),
                         [(1.5, 25.0, 400.0, 2.0), (1.2, 35.0, 300.0, 1.5),
                          (1.7, 18.0, 520.0, 4.0)])
def test_floor_relative_height_reads_treads_in_camera_heights_on_any_rig(
        height_m: float, pitch_deg: float, fy: float, start_m: float) -> None:
    # H = 1 - q_floor / q is the height above the near floor in camera heights, whatever the
    # camera height, pitch and focal length: a floor reads 0, an up flight's treads k * riser / h.
    # (The bottom quarter of the line must see the floor before the flight: ``start_m``.)
    riser = 0.17
    fit = floor_relative_height(column_profile(height_m, pitch_deg, fy=fy))
    assert fit is not None
    h, res = fit
    assert res < 1e-9 and np.nanmax(np.abs(h)) < 1e-9
    fit = floor_relative_height(column_profile(height_m, pitch_deg, "up", riser=riser, fy=fy,
                                                start_m=start_m))
    assert fit is not None
    steps = fit[0][np.isfinite(fit[0])] * height_m / riser
    assert steps.min() > -1e-6  # nothing of an up flight lies below the floor
    assert steps.max() > 2.5  # at least three treads seen
    on_tread = np.abs(steps - np.round(steps)) < 0.01  # the rest lie on risers, in between
    assert np.mean(on_tread) > 0.3
    assert all(np.any(np.abs(steps - k) < 0.01) for k in range(4))  # floor and treads 1-3
    down = floor_relative_height(column_profile(height_m, pitch_deg, "down", riser=riser, fy=fy,
                                                start_m=start_m))
    assert down is not None
    hd = down[0][np.isfinite(down[0])] * height_m / riser
    assert hd.max() < 1e-6 and hd.min() < -0.9  # the lower treads lie below the floor


def test_floor_height_features_tell_up_from_down_and_survive_oakd_quantisation() -> None:
    rng = np.random.default_rng(3)
    for stairs, sign in (("up", 1.0), ("down", -1.0)):
        z = column_profile(1.5, 28.0, stairs, start_m=2.5)
        f = floor_height_features(z)
        assert f.shape == (FLOOR_LENGTH,)
        below, above, beyond = f[0], f[1], f[7]
        assert (above > 0.1 and below == 0.0) if sign > 0 else (below > 0.1 and above == 0.0)
        assert np.sign(beyond) == sign
        # the OAK-D's disparity model (1/8 px steps, 0.1 px noise) moves no descriptor by more
        # than 0.1 (camera heights; the far lower level, 8 m away, is the noisiest)
        zq = requantise_disparity(z, 441.25 * 0.075, noise_px=0.1, rng=rng)
        assert np.allclose(floor_height_features(zq), f, atol=0.1)
    flat = floor_height_features(column_profile(1.5, 28.0))
    assert flat[0] == flat[1] == 0.0 and np.allclose(flat[2:7], 0.0, atol=1e-9)


def test_floor_height_features_skip_invalid_depth_and_need_a_floor() -> None:
    z = column_profile(1.5, 28.0, "up", start_m=2.5)
    holes, nans = z.copy(), z.copy()
    holes[100:140], nans[100:140] = np.inf, np.nan
    holes[::9], nans[::9] = 0.0, np.nan  # 0 and inf are skipped like NaN, never read as depth
    b = floor_height_features(holes)
    assert np.isfinite(b).all() and np.array_equal(b, floor_height_features(nans))
    assert b[1] > 0.1 and b[0] == 0.0  # still an up flight
    assert not floor_height_features(np.full(64, np.nan)).any()
    assert floor_relative_height(np.r_[np.full(60, np.nan), np.ones(4)]) is None
    with pytest.raises(ValueError, match="16"):
        floor_height_features(np.ones(8))


def test_invariant_kind_has_no_sensor_block_and_drops_the_spike_descriptors() -> None:
    down = column_profile(1.5, 25.0, "down", start_m=3.0)
    f = profile_features(down, "invariant")
    assert f.shape == (INVARIANT_LENGTH,)
    assert np.array_equal(f, profile_features(down, "invariant", sensor="real"))
    n_up = len(INVARIANT_UPWARD_INDEX)
    assert n_up == UPWARD_LENGTH - STEP_LENGTH
    assert np.allclose(f[:n_up], upward_features(down)[:n_up])
    assert np.allclose(f[n_up:n_up + KNEE_LENGTH], knee_features(down))
    assert np.allclose(f[n_up + KNEE_LENGTH:], floor_height_features(down))


def test_quantisation_aware_spikes_count_edges_not_disparity_steps() -> None:
    # The OAK-D's 1/8 px disparity (fx B = 33.1 px m: 0.0038 1/m per step) makes every row
    # boundary of a floor a spike of the plain detector; discounting 3 steps removes them,
    # while the occlusion edges of a down flight (lower treads hidden behind each nosing) stay.
    fb = 441.25 * 0.075
    step = 0.125 / fb
    rng = np.random.default_rng(5)
    floor = requantise_disparity(column_profile(1.5, 30.0), fb, noise_px=0.1, rng=rng)
    down = requantise_disparity(column_profile(1.5, 30.0, "down", start_m=1.8), fb, noise_px=0.1,
                                rng=rng)
    assert step_features(floor)[0] > 5.0  # the quantisation's spikes
    assert step_features(floor, inv_depth_step=step)[0] < 0.5
    assert step_features(down, inv_depth_step=step)[0] > 1.0
    # a smooth sensor (step 0) keeps the descriptors exactly
    z = column_profile(1.5, 30.0, "down", start_m=1.8)
    assert np.array_equal(step_features(z, inv_depth_step=0.0), step_features(z))


def test_upward_knee_qs_is_upward_knee_on_the_real_camera_and_needs_the_step_on_the_oakd() -> None:
    z = column_profile(1.5, 25.0, "down", start_m=3.0)
    assert np.array_equal(profile_features(z, "upward_knee_qs", sensor="real"),
                          upward_knee_features(z, sensor="real"))
    f = profile_features(z, "upward_knee_qs", inv_depth_step=0.0038)
    n_up = UPWARD_LENGTH - STEP_LENGTH
    assert np.allclose(f[:n_up], upward_knee_features(z)[:n_up])
    assert np.allclose(f[UPWARD_LENGTH:], knee_features(z))
    with pytest.raises(ValueError, match="inv_depth_step"):
        profile_features(z, "upward_knee_qs")


def test_invariant_rs_keeps_the_spikes_on_the_real_camera_only() -> None:
    z = column_profile(1.5, 30.0, "down", start_m=1.8)
    real, oak = profile_features(z, "invariant_rs", sensor="real"), profile_features(z,
                                                                                     "invariant_rs")
    assert real.shape == oak.shape == (INVARIANT_LENGTH + STEP_LENGTH,)
    assert np.array_equal(real[:INVARIANT_LENGTH], profile_features(z, "invariant"))
    assert np.array_equal(oak[:INVARIANT_LENGTH], real[:INVARIANT_LENGTH])
    assert np.array_equal(real[INVARIANT_LENGTH:], step_features(z))
    assert real[INVARIANT_LENGTH] > 0.0 and not oak[INVARIANT_LENGTH:].any()


@pytest.mark.parametrize("kind", ["upward_knee", "upward_knee_qs", "invariant_rs"])
def test_profile_features_rejects_an_unknown_sensor(kind: str) -> None:
    # the sensor-dependent kinds name the bad sensor instead of computing the wrong block
    from assistant.detect.profile import profile_features

    p = np.linspace(1.0, 5.0, 200)
    with pytest.raises(ValueError, match="unknown sensor 'oakd'"):
        profile_features(p, kind, sensor="oakd", inv_depth_step=0.0038)
    assert profile_features(p, kind, sensor="real").ndim == 1
