"""Contact physics of the taskboard: static force, insertion decided by geometry, wedging, diagnostics.

The whole clearance x offset x chamfer grid runs here (32 insertions, ~0.7 s each on a quiet
machine); ``shared-control bench world --insertion-grid`` prints the same grid as a table.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from shared_control.bench.contact import pair_flicker
from shared_control.sim.insertion import expected_outcome, run_insertion
from shared_control.sim.params import ContactSettings, Scene, Taskboard
from shared_control.sim.world import World

MM = 1e-3
MAX_PENETRATION_M = 50e-6
MAX_NOISE_N = 0.05


def _scene(clearance_mm: float, chamfer_mm: float = 0.0) -> Scene:
    return Scene(taskboard=Taskboard(clearance_m=clearance_mm * MM, chamfer_m=chamfer_mm * MM), start_height_m=0.005)


@pytest.fixture(scope="module")
def pressed():
    """A peg inserted at 0.15 mm clearance, its setpoint 5 mm below the hole floor at 3000 N/m."""
    scene = _scene(0.15)
    world = World(scene)
    result = run_insertion(scene, 0.0, world=world)
    return scene, world, result


def test_static_force_is_stiffness_times_setpoint_depth(pressed):
    scene, world, result = pressed
    assert result.outcome == "inserted"
    # peg at the floor, setpoint 5 mm below: 3000 N/m * 5 mm = 15 N (less 3000 N/m x the penetration)
    f_board = world.environment_wrench()
    z_hole = world.T_world_hole_true()[:3, 2]
    axial = -f_board[:3] @ z_hole
    assert axial == pytest.approx(15.0, rel=0.01)
    assert np.linalg.norm(f_board[:3] + axial * z_hole) < 0.05  # no sideways force to speak of
    # the flange sensor agrees once the peg's weight is removed
    np.testing.assert_allclose(world.contact_wrench_from_flange()[:3], f_board[:3], atol=0.01 * 15.0)
    raw = world.flange_wrench()  # flange frame: z along the peg, pointing down here
    peg_weight = scene.taskboard.peg_mass_kg * 9.81
    assert raw[2] == pytest.approx(peg_weight - axial, rel=0.01)


def test_static_contact_diagnostics(pressed):
    _, world, result = pressed
    assert result.max_penetration_m < MAX_PENETRATION_M
    assert world.penetration_m() < 2e-6  # at rest, 15 N on four contact points
    assert result.force_noise_N < MAX_NOISE_N
    d = world.environment_force_direction()
    np.testing.assert_allclose(d, -world.T_world_hole_true()[:3, 2], atol=0.01)


# the whole specified grid: clearance (mm) x chamfer (mm) x lateral offset (mm)
GRID = list(itertools.product((1.0, 0.5, 0.2, 0.15), (0.0, 1.0), (0.0, 0.3, 1.0, 2.0)))


@pytest.mark.slow
@pytest.mark.parametrize("clearance_mm, chamfer_mm, offset_mm", GRID)
def test_geometry_decides_insertion(clearance_mm, chamfer_mm, offset_mm):
    scene = _scene(clearance_mm, chamfer_mm)
    r = run_insertion(scene, offset_mm * MM)
    assert r.outcome == expected_outcome(scene, offset_mm * MM)
    if r.outcome == "inserted":
        assert r.axial_force_N == pytest.approx(15.0, rel=0.01)
    else:  # resting on the wall top, the setpoint 45 mm lower: ~135 N
        assert abs(r.final_depth_m) < 0.1 * MM and r.axial_force_N > 100.0
    assert r.max_penetration_m < MAX_PENETRATION_M
    assert r.force_noise_N < MAX_NOISE_N


@pytest.mark.slow
@pytest.mark.parametrize("clearance_mm, chamfer_mm, offset_mm", [(0.15, 0.0, 0.0), (0.15, 1.0, 1.0), (0.5, 0.0, 0.3),
                                                                 (0.5, 1.0, 2.0)])
def test_with_bristle_friction_geometry_still_decides_insertion(clearance_mm, chamfer_mm, offset_mm):
    scene = dataclasses.replace(_scene(clearance_mm, chamfer_mm), contact=ContactSettings(friction_model="bristle"))
    r = run_insertion(scene, offset_mm * MM)
    assert r.outcome == expected_outcome(scene, offset_mm * MM)
    assert r.axial_force_N == pytest.approx(15.0 if r.outcome == "inserted" else 134.8, rel=0.01)
    assert r.max_penetration_m < MAX_PENETRATION_M
    assert r.force_noise_N < MAX_NOISE_N


@pytest.mark.slow
@pytest.mark.parametrize("friction_model", ["native", "bristle"])
@pytest.mark.parametrize("tilt_deg, settle_s", [(1.0, 2.0), (2.0, 0.6), (3.0, 0.6)])
def test_a_tilted_peg_wedges_in_a_tight_hole(tilt_deg, settle_s, friction_model):
    # at 1 deg the peg turns towards the axis as it slides and takes ~2 s to come to rest
    scene = dataclasses.replace(_scene(0.2), contact=ContactSettings(friction_model=friction_model))
    r = run_insertion(scene, 0.0, np.radians(tilt_deg), settle_s=settle_s)
    assert r.outcome == "jammed"
    assert 1 * MM < r.final_depth_m < scene.taskboard.depth_m - 5 * MM
    assert r.axial_force_N > 20.0  # tens of newtons, held by the wedge, not by the floor
    assert r.max_penetration_m < MAX_PENETRATION_M
    assert r.force_noise_N < MAX_NOISE_N
    assert r.force_drift_N_s < 0.05  # a wedge holds: no creep into the hole


def test_same_inputs_same_trajectory_bit_for_bit():
    def run():
        scene = _scene(0.5, 1.0)
        w = World(scene)
        r = run_insertion(scene, 0.7 * MM, align_s=0.1, settle_s=0.05, window_s=0.05, world=w)
        return r, w.data.qpos.copy(), w.data.qvel.copy(), w.environment_wrench()

    a, b = run(), run()
    assert a[0] == b[0]
    for x, y in zip(a[1:], b[1:]):
        np.testing.assert_array_equal(x, y)


@pytest.mark.slow
def test_without_the_velocity_feed_forward_the_descent_misses_a_half_millimetre_hole():
    # the lagging tip is dragged sideways by the coupled task-space inertia and lands on the wall top
    scene = _scene(0.5)
    assert run_insertion(scene, 0.0, feed_forward=False).outcome == "on_top"
    assert run_insertion(scene, 0.0, feed_forward=True).outcome == "inserted"


def test_stiffness_is_diagonal_in_the_setpoint_frame():
    """Softening only the setpoint's z (the peg axis) changes the floor force to k_z x 5 mm."""
    scene = _scene(0.5)
    w = World(scene)
    run_insertion(scene, 0.0, settle_s=0.1, window_s=0.05, world=w)
    w.set_stiffness([3000.0, 3000.0, 1000.0, 250.0, 250.0, 250.0])
    w.step(500)
    z_hole = w.T_world_hole_true()[:3, 2]
    f = w.environment_wrench()[:3]
    assert -f @ z_hole == pytest.approx(1000.0 * 0.005, rel=0.01)
    # a fixed damping instead of the critically damped design holds the same static force
    w.set_stiffness([3000.0, 3000.0, 1000.0, 250.0, 250.0, 250.0], damping=[100.0] * 3 + [5.0] * 3)
    w.step(300)
    assert -w.environment_wrench()[:3] @ z_hole == pytest.approx(5.0, rel=0.01)


def _slide_down_a_wall(contact=None, friction=0.3):
    """The peg led in by a 1 mm chamfer from 1 mm off the axis, sliding 40 mm down the wall (~2.3 N on it).

    Returns the per-tick environment force (n, 3) in the hole frame (z into the hole), the depths (n,)
    and MuJoCo's peg/board pairs in contact (n,) (``World.contact_pairs``).
    """
    scene = Scene(taskboard=Taskboard(clearance_m=0.5 * MM, chamfer_m=1.0 * MM, friction=friction),
                  contact=contact if contact is not None else ContactSettings(), start_height_m=0.005)
    w = World(scene)
    R = w.T_world_hole_true()[:3, :3]
    forces, depths, pairs = [], [], []
    step = w.step

    def recording_step(n=1):
        for _ in range(n):
            step()
            forces.append(R.T @ w.environment_wrench()[:3])
            depths.append(w.insertion_depth_m())
            pairs.append(w.contact_pairs())

    w.step = recording_step
    r = run_insertion(scene, 1.0 * MM, world=w, settle_s=0.05, window_s=0.05)
    assert r.outcome == "inserted"
    return np.array(forces), np.array(depths), pair_flicker(pairs)


def _normal_and_ratio(f, depth):
    sliding = (depth > 5 * MM) & (depth < 35 * MM)
    normal = np.linalg.norm(f[sliding][:, :2], axis=1)
    return normal, np.abs(f[sliding][:, 2]).mean() / normal.mean()


def test_with_bristle_friction_a_peg_sliding_down_a_wall_stays_on_it_with_coulomb_friction():
    # the mean normal force is the impedance's 3000 N/m x (1 mm offset - 0.25 mm side gap) = 2.25 N
    f, depth, flicker = _slide_down_a_wall(ContactSettings())  # the default: the bristle
    normal, ratio = _normal_and_ratio(f, depth)
    assert flicker < 0.02  # MuJoCo's contacts of the pair stay made
    assert normal.mean() == pytest.approx(2.25, rel=0.05)
    assert normal.std() < 0.05 * normal.mean() and normal.max() < 1.5 * normal.mean()  # no kicks
    assert ratio == pytest.approx(0.3, rel=0.02)  # sliding friction at the Coulomb limit


@pytest.mark.slow
def test_with_mujocos_own_friction_the_slide_chatters_and_the_kick_comes_from_friction():
    # the known artefact of MuJoCo's elliptic cone: one tick of ~10 N every 4-5 ticks, off the wall between
    native = ContactSettings(friction_model="native")  # MuJoCo's friction rows
    f, depth, flicker = _slide_down_a_wall(native)
    normal, ratio = _normal_and_ratio(f, depth)
    assert flicker > 0.3 and normal.max() > 3.0 * normal.mean()
    assert normal.mean() == pytest.approx(2.25, rel=0.05) and ratio == pytest.approx(0.3, rel=0.02)
    # frictionless, the same slide keeps its contact: the chatter is the friction rows' doing
    _, _, flicker = _slide_down_a_wall(native, friction=0.0)
    assert flicker < 0.01
