"""Digging paths of section 3.1: full bucket, constant speed, face geometry, derivative rule, path files."""
import math

import numpy as np
import pytest

from excavator_ros.model import trajectories as tr
from excavator_ros.model.config import load_config
from excavator_ros.model.trajectories import PathError, TipPath

# Measured agreement of the spline rule with the exact derivatives at 1 kHz: velocity ~4e-12 m/s,
# acceleration ~2e-8 m/s^2 (peak accelerations are ~0.1 m/s^2). The bounds leave two decades of headroom.
VEL_TOL = 1e-9
ACC_TOL = 2e-6


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def paths(cfg):
    return {profile: tr.paper_path(cfg, profile) for profile in tr.PROFILES}


def test_profiles_are_the_configured_ones(cfg):
    assert set(tr.PROFILES) == set(cfg.digging.profiles)


@pytest.mark.parametrize("profile", tr.PROFILES)
def test_cut_volume_fills_the_bucket(cfg, paths, profile):
    volume = tr.cut_area(cfg, paths[profile].xz)[-1] * cfg.bucket.width_m
    assert volume == pytest.approx(cfg.bucket.capacity_m3, rel=1e-6)


@pytest.mark.parametrize("profile", tr.PROFILES)
def test_path_enters_at_the_toe_and_ends_on_the_face(cfg, paths, profile):
    path = paths[profile]
    s, d = tr.xz_to_face(cfg, path.xz)
    np.testing.assert_allclose(path.xz[0], cfg.muck_pile.toe_xz_m, atol=1e-12)
    assert abs(d[-1]) < 1e-9
    assert s[-1] == pytest.approx(cfg.digging.profiles[profile].face_length_m, rel=1e-12)
    assert np.all(d >= -1e-12), "the tip stays inside the pile between entry and exit"
    assert np.all(np.diff(s) > 0.0)


@pytest.mark.parametrize("profile", tr.PROFILES)
def test_tip_speed_is_constant(cfg, paths, profile):
    path = paths[profile]
    chords = np.linalg.norm(np.diff(path.xz, axis=0), axis=1)
    # Chords of a constant-speed curve sampled evenly in time are equal up to curvature^2 * h^3 effects.
    assert chords.max() / chords.min() - 1.0 < 1e-6
    speed = np.linalg.norm(path.derivatives().vel, axis=1)
    expected = path.arc_length / path.duration
    np.testing.assert_allclose(speed, expected, rtol=1e-7)


def test_all_paths_end_at_the_same_time_with_the_configured_sampling(cfg, paths):
    duration = cfg.digging.standard_duration_s
    count = round(duration * cfg.digging.sample_rate_hz) + 1
    for path in paths.values():
        assert path.t[0] == 0.0 and path.t[-1] == duration
        assert path.t.shape == (count,)
        np.testing.assert_allclose(np.diff(path.t), 1.0 / cfg.digging.sample_rate_hz, rtol=1e-9)


def test_deep_is_deeper_and_shorter_than_medium_than_shallow(cfg, paths):
    depths = [tr.depth_beneath_face(cfg, paths[p].xz).max() for p in ("deep", "medium", "shallow")]
    lengths = [paths[p].arc_length for p in ("deep", "medium", "shallow")]
    assert depths[0] > depths[1] > depths[2]
    assert lengths[0] < lengths[1] < lengths[2]


@pytest.mark.parametrize("profile", tr.PROFILES)
def test_depth_follows_the_half_sine_with_the_full_bucket_amplitude(cfg, paths, profile):
    length, depth = tr.profile_shape(cfg, profile)
    assert cfg.bucket.width_m * 2.0 * depth * length / math.pi == pytest.approx(cfg.bucket.capacity_m3)
    s, d = tr.xz_to_face(cfg, paths[profile].xz)
    np.testing.assert_allclose(d, depth * np.sin(math.pi * s / length), atol=1e-12)


@pytest.mark.parametrize("profile", tr.PROFILES)
def test_spline_derivatives_match_the_analytic_ones(paths, profile):
    path = paths[profile]
    numeric, exact = path.derivatives(), path.analytic
    assert np.abs(numeric.vel - exact.vel).max() < VEL_TOL
    assert np.abs(numeric.acc - exact.acc).max() < ACC_TOL
    assert np.abs(numeric.phid - exact.phid).max() < VEL_TOL
    assert np.abs(numeric.phidd - exact.phidd).max() < ACC_TOL


def test_analytic_derivatives_match_finite_differences_of_a_fine_path(cfg):
    fine = tr.paper_path(cfg, "deep", rate_hz=20000.0)
    h = fine.t[1] - fine.t[0]
    vel_fd = (fine.xz[2:] - fine.xz[:-2]) / (2 * h)
    acc_fd = (fine.xz[2:] - 2 * fine.xz[1:-1] + fine.xz[:-2]) / h ** 2
    np.testing.assert_allclose(vel_fd, fine.analytic.vel[1:-1], atol=1e-9)
    np.testing.assert_allclose(acc_fd, fine.analytic.acc[1:-1], atol=1e-5)


def test_pitch_turns_linearly_from_start_to_end(cfg, paths):
    for profile, path in paths.items():
        spec = cfg.digging.profiles[profile]
        assert path.phi[0] == pytest.approx(spec.pitch_start_rad)
        assert path.phi[-1] == pytest.approx(spec.pitch_end_rad)
        np.testing.assert_allclose(np.diff(path.phi, 2), 0.0, atol=1e-12)


def test_duration_scales_time_not_geometry(cfg):
    slow = tr.paper_path(cfg, "medium", duration=10.0, rate_hz=100.0)
    fast = tr.paper_path(cfg, "medium", duration=5.0, rate_hz=200.0)
    np.testing.assert_allclose(slow.xz, fast.xz, atol=1e-12)
    np.testing.assert_allclose(fast.analytic.vel, 2.0 * slow.analytic.vel, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(fast.analytic.acc, 4.0 * slow.analytic.acc, rtol=1e-12, atol=1e-15)


def test_resample_keeps_the_path(cfg, paths):
    path = paths["medium"]
    coarse = path.resample(100.0)
    assert coarse.t.shape == (round(path.duration * 100.0) + 1,)
    np.testing.assert_allclose(coarse.xz, path.xz[::10], atol=1e-12)
    np.testing.assert_allclose(coarse.phi, path.phi[::10], atol=1e-12)
    with pytest.raises(PathError, match="rate_hz"):
        path.resample(0.0)


def test_face_frame_round_trip_and_depth(cfg):
    rng = np.random.default_rng(1)
    s, d = rng.uniform(0.0, 7.0, 50), rng.uniform(-2.0, 2.0, 50)
    s_back, d_back = tr.xz_to_face(cfg, tr.face_to_xz(cfg, s, d))
    np.testing.assert_allclose(s_back, s, atol=1e-12)
    np.testing.assert_allclose(d_back, d, atol=1e-12)
    toe = np.asarray(cfg.muck_pile.toe_xz_m)
    height = cfg.muck_pile.bench_height_m
    inside = tr.face_to_xz(cfg, np.array(2.0), np.array(0.7))
    assert tr.depth_beneath_face(cfg, inside) == pytest.approx(0.7)
    assert tr.depth_beneath_face(cfg, tr.face_to_xz(cfg, np.array(2.0), np.array(-0.7))) == 0.0  # in the air
    assert tr.depth_beneath_face(cfg, toe + [20.0, height + 0.1]) == 0.0     # above the bench top
    assert tr.depth_beneath_face(cfg, toe + [3.0, -0.1]) == 0.0              # below the ground
    assert tr.face_length(cfg) == pytest.approx(height / math.sin(cfg.muck_pile.face_angle_rad))


def test_cut_area_of_a_rectangle_in_face_coordinates(cfg):
    corners = tr.face_to_xz(cfg, np.array([1.0, 1.0, 3.0, 3.0]), np.array([0.0, 0.5, 0.5, 0.0]))
    np.testing.assert_allclose(tr.cut_area(cfg, corners), [0.0, 0.0, 1.0, 1.0], atol=1e-12)
    back = corners[::-1]       # travelling the other way along the face takes the area off again
    assert tr.cut_area(cfg, back)[-1] == pytest.approx(-1.0)


def test_contact_needs_more_than_the_tolerance_behind_the_face(cfg):
    """Depth counts only beyond muck_pile.contact_tolerance_m; the paper paths' end points are on the face."""
    tol = cfg.muck_pile.contact_tolerance_m
    assert tol > 0.0
    d = np.array([-tol, 0.5 * tol, tol, 2.0 * tol, 0.3])
    xz = tr.face_to_xz(cfg, np.full(d.shape, 2.0), d)
    np.testing.assert_array_equal(tr.depth_beneath_face(cfg, xz) > 0.0, d > tol)
    face = tr.FaceFrame.from_config(cfg)
    for point in xz:                                 # the plain-float form (force condition) agrees
        s_point, d_point = face.coordinates(float(point[0]), float(point[1]))
        assert face.depth(float(point[1]), d_point) == tr.depth_beneath_face(cfg, point)
    for profile in tr.PROFILES:
        ends = tr.paper_path(cfg, profile, rate_hz=50.0).xz[[0, -1]]
        np.testing.assert_array_equal(tr.depth_beneath_face(cfg, ends), 0.0)


def test_sample_times_are_bounded_by_the_config_limits(cfg):
    digging = cfg.digging
    end = 2.0 + digging.standard_duration_s
    t = tr.sample_times(cfg, 2.0, end)
    assert (t[0], t[-1]) == (2.0, end)
    assert t.size == tr.sample_count(digging.standard_duration_s, digging.sample_rate_hz)
    assert tr.sample_times(cfg, 0.0, digging.max_duration_s, rate_hz=1.0).size == round(digging.max_duration_s) + 1
    with pytest.raises(PathError, match=rf"duration = {2.0 * digging.max_duration_s} s: longer than "
                                        rf"digging.max_duration_s = {digging.max_duration_s:g} s"):
        tr.sample_times(cfg, 0.0, 2.0 * digging.max_duration_s)
    too_fast = 2.0 * digging.max_samples / digging.standard_duration_s
    with pytest.raises(PathError, match=rf"rate_hz = {too_fast}: .* more than digging.max_samples = "
                                        rf"{digging.max_samples}"):
        tr.sample_times(cfg, 0.0, digging.standard_duration_s, too_fast)
    with pytest.raises(PathError, match="max_samples"):
        tr.sample_times(cfg, 0.0, digging.standard_duration_s, 1e308)   # the product overflows to inf


def test_resample_and_path_files_are_bounded_by_the_config_limits(cfg, tmp_path):
    digging = cfg.digging
    path = tr.paper_path(cfg, "medium", rate_hz=10.0)
    with pytest.raises(PathError, match="max_samples"):
        path.resample(2.0 * digging.max_samples / path.duration, cfg)
    target = tmp_path / "long.csv"
    target.write_text(f"t,x,z,pitch\n0,11,0,0\n{2.0 * digging.max_duration_s},12,0,0\n")
    with pytest.raises(PathError, match=r"long.csv: duration .* longer than digging.max_duration_s"):
        tr.load_path_file(target, cfg)


def test_paper_path_rejects_bad_arguments(cfg):
    with pytest.raises(PathError, match="profile 'steep'"):
        tr.paper_path(cfg, "steep")
    with pytest.raises(PathError, match="duration = -1.0"):
        tr.paper_path(cfg, "deep", duration=-1.0)
    with pytest.raises(PathError, match="rate_hz = nan"):
        tr.paper_path(cfg, "deep", rate_hz=float("nan"))


# ------------------------------------------------------------------------------------------ path files

@pytest.mark.parametrize("suffix", [".csv", ".yaml"])
def test_save_load_round_trip_is_exact(cfg, tmp_path, suffix):
    path = tr.paper_path(cfg, "shallow", rate_hz=50.0)
    target = tmp_path / f"path{suffix}"
    tr.save_path_file(target, path)
    loaded = tr.load_path_file(target)
    np.testing.assert_array_equal(loaded.t, path.t)
    np.testing.assert_array_equal(loaded.xz, path.xz)
    np.testing.assert_array_equal(loaded.phi, path.phi)


def test_save_refuses_to_overwrite(cfg, tmp_path):
    target = tmp_path / "path.csv"
    target.write_text("keep me")
    with pytest.raises(FileExistsError):
        tr.save_path_file(target, tr.paper_path(cfg, "deep", rate_hz=10.0))
    assert target.read_text() == "keep me"


def test_yaml_list_of_points(tmp_path):
    target = tmp_path / "points.yml"
    target.write_text("- {t: 0.0, x: 11.0, z: 0.0, pitch: -0.3}\n- {t: 1.0, x: 12.0, z: 0.5, pitch: 0.0}\n"
                      "- {t: 2.0, x: 12.5, z: 1.5, pitch: 0.4}\n")
    path = tr.load_path_file(target)
    np.testing.assert_array_equal(path.t, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(path.xz[:, 1], [0.0, 0.5, 1.5])
    assert path.derivatives().vel.shape == (3, 2)


def test_csv_columns_in_any_order(tmp_path):
    target = tmp_path / "order.csv"
    target.write_text("pitch,z,x,t\n0.1,0.0,11.0,0.0\n0.2,1.0,12.0,1.0\n")
    path = tr.load_path_file(target)
    np.testing.assert_array_equal(path.xz, [[11.0, 0.0], [12.0, 1.0]])
    np.testing.assert_array_equal(path.phi, [0.1, 0.2])


BAD_FILES = {
    "empty.csv": ("", "empty"),
    "header_only.csv": ("t,x,z,pitch\n", "no points"),
    "single.csv": ("t,x,z,pitch\n0,11,0,0\n", "single point"),
    "decreasing.csv": ("t,x,z,pitch\n0,11,0,0\n1,12,0,0\n1,13,0,0\n", r"t\[2\] = 1.0: must be greater"),
    "nan.csv": ("t,x,z,pitch\n0,11,0,0\n1,nan,0,0\n", r"x\[1\] = nan: must be finite"),
    "inf.csv": ("t,x,z,pitch\n0,11,0,0\n1,12,inf,0\n", r"z\[1\] = inf: must be finite"),
    "word.csv": ("t,x,z,pitch\n0,11,0,0\n1,twelve,0,0\n", r"x\[1\] = 'twelve': must be a number"),
    "short_row.csv": ("t,x,z,pitch\n0,11,0,0\n1,12,0\n", "point 1 has 3 values"),
    "unknown.csv": ("t,x,y,z,pitch\n0,11,0,0,0\n1,12,0,0,0\n", "column 'y': unknown"),
    "missing.csv": ("t,x,z\n0,11,0\n1,12,0\n", "column 'pitch': missing"),
    "lengths.yaml": ("t: [0, 1, 2]\nx: [11, 12]\nz: [0, 0, 0]\npitch: [0, 0, 0]\n", "x has 2 values: t has 3"),
    "empty.yaml": ("", "empty"),
    "scalar.yaml": ("42\n", "top level is a int"),
    "broken.yaml": ("t: [0, 1\n", "not valid YAML"),
    "unknown.yaml": ("t: [0, 1]\nx: [11, 12]\nz: [0, 0]\npitch: [0, 0]\nspeed: [1, 1]\n", "column 'speed'"),
    "point.yaml": ("- {t: 0, x: 11, z: 0, pitch: 0}\n- {t: 1, x: 12, z: 0}\n", "'pitch': missing.*point 1"),
    "bool.yaml": ("t: [0, 1]\nx: [11, true]\nz: [0, 0]\npitch: [0, 0]\n", r"x\[1\] = True: must be a number"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_path_files_raise_path_error_naming_the_problem(tmp_path, name):
    text, expected = BAD_FILES[name]
    target = tmp_path / name
    target.write_text(text)
    with pytest.raises(PathError, match=expected) as info:
        tr.load_path_file(target)
    assert str(target) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_file_raises_path_error(tmp_path):
    with pytest.raises(PathError, match="cannot read"):
        tr.load_path_file(tmp_path / "nowhere.csv")


def test_tip_path_validates_arrays():
    with pytest.raises(PathError, match="xz has shape"):
        TipPath(np.array([0.0, 1.0]), np.zeros((3, 2)), np.zeros(2))
    with pytest.raises(PathError, match=r"pitch\[0\] = nan"):
        TipPath(np.array([0.0, 1.0]), np.zeros((2, 2)), np.array([np.nan, 0.0]))
