"""Recording parts without a trial: chi-square scales, ellipsoid and cone geometry, the projected
outline, precision colours, settings and their refusals, the scene's poses against the world's,
jam intervals against the metrics' rule, and merging recordings side by side."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from scipy.stats import chi2

from shared_control.errors import InputError, InputTypeError
from shared_control.metrics import jams
from shared_control.recording import RecordSettings, TrialRecorder, load, merge_side_by_side, sigma_scale
from shared_control.recording.camera import intrinsics
from shared_control.recording.events import jam_intervals
from shared_control.recording.uncertainty import (
    axis_cone,
    largest_eigenvalue3,
    position_ellipsoids,
    precision_colors,
    precision_fraction,
    project_ellipsoid,
)
from shared_control.uncertainty import se3

rr.set_strict_mode(True)


def _spd(rng, scale=1e-3):
    A = rng.standard_normal((6, 6)) * scale
    return A @ A.T + np.eye(6) * scale**2 * 0.1


def _R_xyzw(q):
    x, y, z, w = q
    return se3.so3_exp(np.zeros(3)) if q is None else np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_chi_square_scales_are_the_erratum_values_and_scipy_stats():
    # digest erratum 9.3: 95 % needs 2.795 sigma in 3D, 68.27 % needs 1.878; a 1-sigma ellipsoid holds 19.9 %
    assert sigma_scale(0.95, 3) == pytest.approx(2.795, abs=5e-4)
    assert sigma_scale(0.6827, 3) == pytest.approx(1.878, abs=5e-4)
    assert chi2.cdf(1.0, 3) == pytest.approx(0.199, abs=5e-4)
    for p in (0.5, 0.6827, 0.9, 0.95, 0.99):
        for dof in (1, 2, 3):
            assert sigma_scale(p, dof) == pytest.approx(math.sqrt(chi2.ppf(p, dof)), rel=1e-12)
    with pytest.raises(InputError, match=r"probability: expected a number in \(0, 1\), got 1.0"):
        sigma_scale(1.0, 3)


def test_ellipsoid_axes_rebuild_the_position_covariance_and_hold_their_probability():
    rng = np.random.default_rng(4)
    C = np.stack([_spd(rng) for _ in range(5)])
    k = sigma_scale(0.95, 3)
    half, q = position_ellipsoids(C, k)
    for i in range(5):
        R = _R_xyzw(q[i])
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R @ np.diag((half[i] / k) ** 2) @ R.T, C[i, :3, :3], rtol=1e-9, atol=1e-15)
    # Monte Carlo: 20000 Gaussian draws, 95 % inside; binomial sd 0.0015, tolerance 4 sd
    x = rng.multivariate_normal(np.zeros(3), C[0, :3, :3], size=20000)
    R = _R_xyzw(q[0])
    u = (x @ R) / half[0]
    inside = (np.einsum("ij,ij->i", u, u) <= 1.0).mean()
    assert abs(inside - 0.95) < 0.006
    # not finite: NaN out
    h, qq = position_ellipsoids(np.full((1, 6, 6), np.nan), k)
    assert np.isnan(h).all() and np.isnan(qq).all()


def test_axis_cone_follows_the_tilt_covariance():
    # a tilt about the hole's x axis (phi_x) moves the axis along -y: the cone's wide direction is y
    C = np.diag([1e-6, 1e-6, 1e-6, 0.02**2, 0.005**2, 1e-4])
    k2 = sigma_scale(0.95, 2)
    ang, roll = axis_cone(C[None], k2)
    assert ang[0, 1] == pytest.approx(math.atan(k2 * 0.02))
    assert ang[0, 0] == pytest.approx(math.atan(k2 * 0.005))
    # the larger eigenvalue's vector (column 1) is along y: the smaller one (roll) along x
    assert abs(math.cos(roll[0])) == pytest.approx(1.0)


def test_projected_outline_is_tangent_to_the_projected_ellipsoid():
    rng = np.random.default_rng(7)
    K = intrinsics(320, 240, 45.0)
    T_cw = se3.exp(np.array([0.01, -0.02, 0.0, 0.1, -0.05, 0.02]))
    T_cw[:3, 3] += [0.0, 0.0, 0.6]  # the world origin 0.6 m in front
    c = np.array([0.01, 0.02, 0.0])
    L = rng.standard_normal((3, 3)) * 0.01
    A = L @ L.T + 1e-5 * np.eye(3)
    outline = project_ellipsoid(K, T_cw, c, A, n=400)
    assert outline is not None
    # surface points of the ellipsoid, projected: all inside the outline, the extremes on it
    w, V = np.linalg.eigh(A)
    d = rng.standard_normal((20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = c + (d * np.sqrt(w)) @ V.T
    pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]
    uv = (pc @ K.T)[:, :2] / (pc @ K.T)[:, 2:3]
    # the outline as a conic: fit its centre and shape from the returned points
    u0 = outline[:-1].mean(axis=0)
    S = np.cov((outline[:-1] - u0).T) * 2.0  # uniform in angle on an ellipse: cov = M M^T / 2
    r = np.einsum("ij,jk,ik->i", uv - u0, np.linalg.inv(S), uv - u0)
    assert r.max() < 1.0 + 2e-3
    assert r.max() > 0.99
    # behind the camera: no outline
    T_back = T_cw.copy()
    T_back[:3, 3] -= [0.0, 0.0, 1.2]
    assert project_ellipsoid(K, T_back, c, A) is None


def test_outlines_of_many_ellipsoids_are_each_ones_own():
    from shared_control.recording.uncertainty import project_ellipsoids

    rng = np.random.default_rng(11)
    K = intrinsics(320, 240, 45.0)
    Ts, cs, As = [], [], []
    for i in range(9):
        T = se3.exp(rng.standard_normal(6) * 0.05)
        T[:3, 3] += [0.0, 0.0, 0.6 if i % 3 else -0.6]  # every third behind the camera
        L = rng.standard_normal((3, 3)) * 0.01
        Ts.append(T)
        cs.append(rng.standard_normal(3) * 0.02)
        As.append(L @ L.T + 1e-5 * np.eye(3))
    pts, ok = project_ellipsoids(K, np.array(Ts), np.array(cs), np.array(As), n=30)
    assert pts.shape == (9, 30, 2) and ok.tolist() == [i % 3 != 0 for i in range(9)]
    for i in range(9):
        one = project_ellipsoid(K, Ts[i], cs[i], As[i], n=30)
        if ok[i]:
            np.testing.assert_allclose(pts[i], one, rtol=0.0, atol=1e-9)
        else:
            assert one is None and np.isnan(pts[i]).all()


def test_precision_fraction_and_colours():
    t = np.array([2.5e-4, 2.5e-4, 1e-3])
    C = np.zeros((3, 6, 6))
    C[0, :3, :3] = np.diag([1e-12, 1e-12, 1e-12])     # far tighter than the tolerance
    C[1, :3, :3] = np.diag([t[0] ** 2, 1e-14, 1e-14])  # at the tolerance along x
    C[2, :3, :3] = np.diag([(100 * t[0]) ** 2, 0, 0])
    s = precision_fraction(C, t)
    assert s[0] == pytest.approx(1.0, abs=1e-4)
    assert s[1] == pytest.approx(0.5, abs=1e-6)
    assert s[2] == pytest.approx(1 / (1 + 1e4))
    col = precision_colors(np.array([0.0, 0.5, 1.0, np.nan]))
    assert col[0, 0] > 200 and col[0, 1] == 0            # red
    assert col[1, 0] > 200 and col[1, 1] > 190           # yellow
    assert col[2, 0] == 0 and col[2, 1] > 190            # green
    assert tuple(col[3]) == (128, 128, 128, 255)


def test_closed_form_largest_eigenvalue_is_the_symmetric_solver_s():
    """As ``eigvalsh`` to rounding for random covariances over many scales, nearly singular and
    rank-deficient ones and multiples of the identity (``p = 0``); to ~sqrt(eps) where the two
    largest eigenvalues coincide (``acos`` at -1), as its docstring says."""
    rng = np.random.default_rng(7)
    X = rng.normal(size=(3000, 3, 3)) * 10.0 ** rng.uniform(-8, 4, size=(3000, 1, 1))
    S = X @ np.swapaxes(X, 1, 2)
    w, free = np.array([1.0, 1e-6, 1e-12]), np.array([1.0, 1.0, 0.0])
    cases = [(S, 1e-12), (S * w[:, None] * w[None, :], 1e-12), (S * free[:, None] * free[None, :], 1e-12),
             (np.eye(3) * 10.0 ** rng.uniform(-8, 4, size=(50, 1, 1)), 1e-12), (np.zeros((1, 3, 3)), 0.0),
             (np.array([[[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]]), 1e-7)]
    for M, tol in cases:
        ref = np.linalg.eigvalsh(M)[..., -1]
        assert np.all(np.abs(largest_eigenvalue3(M) - ref) <= tol * np.abs(M).max(axis=(-1, -2)))
    R = se3.exp(np.array([0.0, 0.0, 0.0, 0.3, -0.2, 0.5]))[:3, :3]
    assert largest_eigenvalue3(R @ np.diag([4.0, 1.0, 0.25]) @ R.T) == pytest.approx(4.0, rel=1e-13)


def test_intrinsics_match_the_worlds_camera_matrix():
    from shared_control.sim.params import Scene

    cam = Scene().camera
    np.testing.assert_allclose(intrinsics(cam.width_px, cam.height_px, cam.fovy_deg), cam.matrix, rtol=1e-12)


def test_scene_poses_equal_the_worlds():
    from shared_control.recording.scene import SceneModel
    from shared_control.sim.world import World

    w = World()
    w.set_setpoint(w.T_world_peg_true() @ se3.exp(np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0])))
    w.step(200)
    sm = SceneModel(w.model)
    # after mj_step the world's xpos lag its qpos by the step's integration: pose the world at its qpos
    import mujoco

    mujoco.mj_forward(w.model, w.data)
    groups, Tc = sm.poses(np.stack([w.data.qpos.copy(), w.data.qpos.copy()]))
    np.testing.assert_allclose(Tc[1], w.T_world_camera_true(), atol=1e-12)
    # every moving geom once, in a group of its chain and kind, at MuJoCo's world pose
    seen = [g for gs in sm.groups.values() for g in gs]
    moving = [g for g in range(w.model.ngeom) if w.model.body_weldid[w.model.geom_bodyid[g]] != 0]
    assert sorted(seen) == moving
    peg = w.model.geom("peg").id
    ent = "world/moving/a2_base/boxes"
    j = sm.groups[ent].index(peg)
    p, q = groups[ent]
    np.testing.assert_allclose(p[1, j], w.data.geom_xpos[peg], atol=1e-12)
    np.testing.assert_allclose(_R_xyzw(q[1, j]), w.data.geom_xmat[peg].reshape(3, 3), atol=1e-12)
    # the peg tip = the peg box's centre + half its length along its z
    tip = p[1, j] + _R_xyzw(q[1, j])[:, 2] * w.model.geom_size[peg, 2]
    np.testing.assert_allclose(tip, w.T_world_peg_true()[:3, 3], atol=1e-12)
    # capsules are placed from their start: centre - half length along z
    ent = "world/moving/a2_base/capsules"
    g = sm.groups[ent][0]
    p, q = groups[ent]
    half = w.model.geom_size[g, 1] * w.data.geom_xmat[g].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(p[1, 0], w.data.geom_xpos[g] - half, atol=1e-12)


def test_a_released_scene_s_data_serves_the_next_scene_of_its_model_only():
    """The next scene of the same model structure poses from the released ``MjData``, reset, exactly as
    from a new one; a model of another structure gets its own."""
    import mujoco

    from shared_control.recording.scene import SceneModel
    from shared_control.sim.world import World

    w = World()
    q = np.stack([w.data.qpos + 0.01 * k for k in range(3)])
    first = SceneModel(w.model)
    d = first.data
    d.qpos[:] = 1.0  # a used data: the next scene must not see it
    want = first.poses(q)
    first.release()
    again = SceneModel(w.model)
    assert again.data is d and again.digest() == SceneModel(w.model).digest()
    got = again.poses(q)
    np.testing.assert_array_equal(got[1], want[1])
    for entity in want[0]:
        for a, b in zip(got[0][entity], want[0][entity]):
            np.testing.assert_array_equal(a, b)
    again.release()
    other = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><camera name='camera'/><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>")
    assert SceneModel(other).data is not d


def test_jam_intervals_count_as_the_metrics_rule():
    rng = np.random.default_rng(1)
    dt, n = 0.001, 6000
    depth = np.linspace(0, 0.01, n)
    depth[1000:2500] = depth[1000]  # stuck 1.5 s
    depth[4000:4600] = depth[4000]  # stuck 0.6 s
    fmag = np.where((np.arange(n) >= 1000) & (np.arange(n) < 2500) | (np.arange(n) >= 4000) & (np.arange(n) < 4600),
                    5.0, 0.5) + 0.1 * rng.random(n)
    contact = (fmag > 1.0).astype(float)
    iv = jam_intervals(depth, fmag, contact, dt, n)
    count, total = jams(depth, fmag, contact, dt, n)
    assert len(iv) == count == 2
    assert sum(b - a for a, b in iv) * dt == pytest.approx(total)
    assert iv[0] == (1000, 2500)


@pytest.mark.parametrize(("kw", "err", "msg"), [
    ({"images": "yes"}, InputTypeError, r"RecordSettings.images: expected True or False, got 'yes'"),
    ({"signal_rate_hz": 0}, InputError, r"RecordSettings.signal_rate_hz: expected a finite rate > 0 Hz, got 0"),
    ({"pose_rate_hz": float("nan")}, InputError, r"RecordSettings.pose_rate_hz: expected a finite rate > 0 Hz"),
    ({"image_rate_hz": "2"}, InputTypeError, r"RecordSettings.image_rate_hz: expected a number \[Hz\], got '2'"),
    ({"image_width_px": 2000}, InputError, r"RecordSettings.image_width_px: expected 16..640, got 2000"),
    ({"jpeg_quality": 0}, InputError, r"RecordSettings.jpeg_quality: expected 1..100, got 0"),
    ({"probabilities": (0.5, 1.5)}, InputError, r"RecordSettings.probabilities: expected numbers in \(0, 1\), got 1.5"),
    ({"probabilities": ()}, InputError, r"expected at least one probability"),
    ({"block_s": 0}, InputError, r"RecordSettings.block_s: expected 1..3600, got 0"),
    ({"block_s": 1.5}, InputTypeError, r"RecordSettings.block_s: expected a whole number, got 1.5"),
    ({"probabilities": (0.9, 0.9)}, InputError, r"expected distinct values"),
])
def test_bad_settings_are_refused_with_their_name(kw, err, msg):
    with pytest.raises(err, match=msg):
        RecordSettings(**kw)


def test_settings_periods_are_whole_ticks():
    s = RecordSettings(signal_rate_hz=250, pose_rate_hz=50, image_rate_hz=0.5)
    assert s.periods(0.001) == {"signal": 4, "pose": 20, "image": 2000}
    with pytest.raises(InputError, match=r"RecordSettings.signal_rate_hz: 300 Hz is 3.333 ticks of the 1000 Hz clock, not a whole number"):
        RecordSettings(signal_rate_hz=300).periods(0.001)
    with pytest.raises(InputError, match=r"RecordSettings.pose_rate_hz: expected a rate in \(0, 1000\] Hz, got 2000"):
        RecordSettings(pose_rate_hz=2000).periods(0.001)
    assert RecordSettings().probabilities == (0.6827, 0.95)
    with pytest.raises(InputTypeError, match=r"settings: expected a RecordSettings, got dict"):
        TrialRecorder("x.rrd", {"images": False})


def _tiny(path: Path, rid: str, value: float) -> Path:
    rec = rr.RecordingStream("shared-control", recording_id=rid)
    rec.save(path)
    rec.send_property("trial", rr.AnyValues(gains=rid))
    t = rr.TimeColumn("sim_time", duration=np.arange(5) * 0.01)
    rec.send_columns("world/bodies/peg", indexes=[t], columns=rr.Transform3D.columns(translation=np.full((5, 3), value)))
    rec.send_columns("signals/forces/environment", indexes=[t], columns=rr.Scalars.columns(scalars=np.full((5, 3), value)))
    rec.flush()
    rec.disconnect()
    return path


def test_merge_side_by_side_reroots_each_input(tmp_path):
    a = _tiny(tmp_path / "a.rrd", "fixed-1", 1.0)
    b = _tiny(tmp_path / "b.rrd", "precision-1", 2.0)
    out = merge_side_by_side({"fixed": a, "precision": b}, tmp_path / "m" / "merged.rrd")
    R = load(out)
    assert {"/fixed/world/bodies/peg", "/precision/world/bodies/peg", "/fixed/signals/forces/environment",
            "/precision/signals/forces/environment"} <= set(R.rows)
    assert R.rows["/precision/world/bodies/peg"] == 5
    np.testing.assert_allclose(R.times["/fixed/signals/forces/environment"], np.arange(5) * 0.01)
    assert R.columns["/precision/signals/forces/environment"]["Scalars:scalars"][0] == [2.0, 2.0, 2.0]
    assert R.static["/fixed/properties/trial"]["gains"] == ["fixed-1"]
    assert R.properties["merged"]["labels"] == ["fixed", "precision"]
    assert R.properties["merged"]["recording_ids"] == ["fixed-1", "precision-1"]


def test_merge_refuses_bad_inputs(tmp_path):
    a = _tiny(tmp_path / "a.rrd", "x", 1.0)
    with pytest.raises(InputError, match=r"inputs: expected at least one recording, got \{\}"):
        merge_side_by_side({}, tmp_path / "m.rrd")
    with pytest.raises(InputError, match=r"inputs: label 'a/b' is not an entity path part"):
        merge_side_by_side({"a/b": a}, tmp_path / "m.rrd")
    with pytest.raises(InputError, match=r"inputs\['fixed'\]: recording not found: .*missing.rrd"):
        merge_side_by_side({"fixed": tmp_path / "missing.rrd"}, tmp_path / "m.rrd")
    with pytest.raises(InputError, match=r"out: .*a.rrd is one of the inputs"):
        merge_side_by_side({"fixed": a}, a)
    with pytest.raises(InputTypeError, match=r"inputs: expected a dict \{label: path\}, got list"):
        merge_side_by_side([a], tmp_path / "m.rrd")


def test_free_directions_do_not_colour_the_ellipsoid():
    # depth (z) unguided: its tolerance is inf, so a loose depth alone leaves full precision
    C = np.zeros((1, 6, 6))
    C[0, :3, :3] = np.diag([1e-14, 1e-14, 0.01**2])
    assert precision_fraction(C, np.array([2.5e-4, 2.5e-4, np.inf]))[0] == pytest.approx(1.0, abs=1e-6)
    assert precision_fraction(C, np.array([2.5e-4, 2.5e-4, 1e-3]))[0] < 0.01


def test_fast_quaternions_match_se3():
    from hypothesis import given
    from hypothesis import strategies as st

    from shared_control.recording.scene import quat_xyzw, rotvec_xyzw

    @given(st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3))
    def check(r):
        r = np.array(r)
        R = se3.so3_exp(r)
        q = quat_xyzw(R)
        np.testing.assert_allclose(_R_xyzw(q), R, atol=1e-7)
        np.testing.assert_allclose(_R_xyzw(rotvec_xyzw(r)), R, atol=1e-12)

    check()
    np.testing.assert_allclose(rotvec_xyzw(np.zeros(3)), [0.0, 0.0, 0.0, 1.0])


def _columns_equal(fast, official):
    fast, official = list(fast), list(official)
    assert [c.component_descriptor() for c in fast] == [c.component_descriptor() for c in official]
    for a, b in zip(fast, official):
        assert a.as_arrow_array().equals(b.as_arrow_array()), a.component_descriptor()


def test_fast_columns_are_the_archetypes_own():
    from shared_control.recording.columns import column, columns

    rng = np.random.default_rng(3)
    n, m = 7, 2
    v3, q4 = rng.standard_normal((n * m, 3)), rng.standard_normal((n * m, 4))
    rgba = rng.integers(0, 256, (n * m, 4), dtype=np.uint8)
    lengths = np.full(n, m)
    for arch, kw in ((rr.Boxes3D, {"centers": v3, "quaternions": q4}),
                     (rr.Ellipsoids3D, {"centers": v3, "quaternions": q4}),
                     (rr.Ellipsoids3D, {"half_sizes": v3, "quaternions": q4, "colors": rgba}),
                     (rr.Capsules3D, {"translations": v3, "quaternions": q4}),
                     (rr.Cylinders3D, {"centers": v3, "quaternions": q4}),
                     (rr.Arrows3D, {"vectors": v3, "origins": v3[::-1]})):
        _columns_equal(columns(arch, lengths, **kw), arch.columns(**kw).partition(lengths))
    _columns_equal(columns(rr.Transform3D, translation=v3[:n], quaternion=q4[:n]),
                   rr.Transform3D.columns(translation=v3[:n], quaternion=q4[:n]))
    _columns_equal(columns(rr.Transform3D, quaternion=q4[:n], scale=v3[:n]),
                   rr.Transform3D.columns(scale=v3[:n], quaternion=q4[:n]))
    _columns_equal([column(rr.LineStrips3D, "colors", rgba[:n])], rr.LineStrips3D.columns(colors=rgba[:n]))
    s = rng.standard_normal((n, 5))
    _columns_equal([column(rr.Scalars, "scalars", s, np.full(n, 5))], rr.Scalars.columns(scalars=s))
    _columns_equal([column(rr.Scalars, "scalars", s, 5)], rr.Scalars.columns(scalars=s))  # one width for all rows
    _columns_equal(columns(rr.Arrows3D, m, vectors=v3), rr.Arrows3D.columns(vectors=v3).partition(lengths))
    strips = [rng.standard_normal((k + 2, 2)) for k in range(n * m)]
    strips[3] = np.zeros((0, 2))  # an outline not drawn
    _columns_equal(columns(rr.LineStrips2D, lengths, strips=strips, colors=rgba),
                   rr.LineStrips2D.columns(strips=strips, colors=rgba).partition(lengths))
    pts, k = v3[:, :2], [2, 0, 3, 1, 2, 2, 4]
    _columns_equal([column(rr.Points2D, "positions", pts, k)], rr.Points2D.columns(positions=pts).partition(k))
    text, level = [f"event {i}" for i in range(n)], ["INFO", "WARN"] * 3 + ["ERROR"]
    _columns_equal(columns(rr.TextLog, text=text, level=level), rr.TextLog.columns(text=text, level=level))
    for k in (1, 2):  # one row (the batch class's own path) and more
        _columns_equal([column(rr.LineStrips2D, "colors", rgba[:k])], rr.LineStrips2D.columns(colors=rgba[:k]))
        _columns_equal(columns(rr.Transform3D, translation=v3[:k], quaternion=q4[:k]),
                       rr.Transform3D.columns(translation=v3[:k], quaternion=q4[:k]))


def test_sent_columns_are_read_back_as_sent(tmp_path):
    from shared_control.recording.columns import columns, send

    v3 = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]])
    rec = rr.RecordingStream("shared-control-test", recording_id="sent")
    rec.save(tmp_path / "sent.rrd")
    send(rec, "a", np.array([0.0, 0.001, 0.0025]), columns(rr.Arrows3D, [2, 0, 1], vectors=v3, origins=v3[::-1]))
    with pytest.raises(ValueError, match="a: column .* has 3 rows for 2 times"):
        send(rec, "a", np.array([0.0, 0.001]), columns(rr.Arrows3D, vectors=v3))
    rec.disconnect()
    R = load(tmp_path / "sent.rrd")
    assert R.rows["/a"] == 3
    np.testing.assert_array_equal(R.times["/a"], [0.0, 0.001, 0.0025])
    got = R.columns["/a"]["Arrows3D:vectors"]
    assert [len(r) for r in got] == [2, 0, 1]
    np.testing.assert_allclose(np.array(got[0] + got[2]), v3.astype(np.float32))


def test_fast_property_values_are_any_values_own():
    from shared_control.recording.columns import any_values

    values = {"f": 1.5, "b": True, "s": "peg", "fl": [0.1, 0.2, 0.3], "sl": ["a", "b"], "empty": "", "none": []}

    def named(prefix):
        return {f"{prefix}__{k}": v for k, v in values.items()}

    fast = {b.component_descriptor().component.rsplit("__", 1)[1]: b.as_arrow_array()
            for b in any_values(named("test_fast_property_a"))}
    official = {b.component_descriptor().component.rsplit("__", 1)[1]: b.as_arrow_array()
                for b in rr.AnyValues(**named("test_fast_property_b")).as_component_batches()}
    assert fast.keys() == official.keys() == {"f", "b", "s", "fl", "sl"}  # empty values dropped by both
    for k in fast:
        assert fast[k].equals(official[k]), k
    # once a name has been logged, an empty value keeps its type, in both
    again = {"s": "", "fl": []}
    fast = {b.component_descriptor().component.rsplit("__", 1)[1]: b.as_arrow_array()
            for b in any_values({f"test_fast_property_a__{k}": v for k, v in again.items()})}
    official = {b.component_descriptor().component.rsplit("__", 1)[1]: b.as_arrow_array()
                for b in rr.AnyValues(**{f"test_fast_property_b__{k}": v for k, v in again.items()}).as_component_batches()}
    assert fast.keys() == official.keys() == {"s", "fl"}
    for k in fast:
        assert fast[k].equals(official[k]), k
    # values converted before are kept, each by its own bits: -0.0 is not 0.0
    z = [b.as_arrow_array() for b in any_values({"test_fast_property_a__z": 0.0})]
    nz = [b.as_arrow_array() for b in any_values({"test_fast_property_a__z": -0.0})]
    assert math.copysign(1.0, z[0][0].as_py()) == 1.0 and math.copysign(1.0, nz[0][0].as_py()) == -1.0
    first = [b.as_arrow_array() for b in any_values({"test_fast_property_c__f": 2.5, "test_fast_property_c__s": "x"})]
    kept = [b.as_arrow_array() for b in any_values({"test_fast_property_c__f": 2.5, "test_fast_property_c__s": "x"})]
    assert len(kept) == 2 and all(a.equals(b) for a, b in zip(first, kept))
    assert [a.to_pylist() for a in kept] == [[2.5], ["x"]]


def test_take_is_fancy_indexing_by_slices_or_not():
    from shared_control.recording.columns import take

    a = np.zeros(50, dtype=[("x", float, (3,)), ("y", float)])["x"]  # a strided field, as the signals are
    a[:] = np.arange(150.0).reshape(50, 3)
    for rows in (np.arange(0, 50, 5), np.arange(3, 4), np.arange(0), np.array([1, 2, 4]), np.array([7, 3]),
                 np.arange(10, 50, 20)):
        got = take(a, rows)
        np.testing.assert_array_equal(got, a[rows])
        got[...] = -1.0  # a copy, as fancy indexing gives
    assert (a >= 0).all()
