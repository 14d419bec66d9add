"""Impossible remote-site parameters are refused before MuJoCo sees them, with clear messages."""

from __future__ import annotations

import pytest

from shared_control.errors import ModelBuildError
from shared_control.sim.params import CameraIntrinsics, CameraPath, ContactSettings, Scene, Taskboard


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"clearance_m": -0.0001}, r"Taskboard.clearance_m: must be > 0 \(the hole wider than the peg\), got -0.0001"),
        ({"clearance_m": 0.0}, r"Taskboard.clearance_m: must be > 0"),
        ({"chamfer_m": 0.011}, r"Taskboard.chamfer_m: 0.011 m is larger than the wall allows: .*wall_m = 0.02 m"),
        ({"chamfer_m": 0.006, "depth_m": 0.01, "peg_length_m": 0.05},
         r"chamfer_m: 0.006 m is larger than the hole allows: .*depth_m = 0.01 m"),
        ({"chamfer_m": -0.001}, r"Taskboard.chamfer_m: must be a finite number >= 0, got -0.001"),
        ({"peg_length_m": 0.03}, r"Taskboard.peg_length_m: 0.03 m must exceed depth_m = 0.04 m"),
        ({"peg_side_m": float("nan")}, r"Taskboard.peg_side_m: must be a finite number > 0, got nan"),
        ({"friction": "wood"}, r"Taskboard.friction: expected a number, got 'wood'"),
    ],
)
def test_taskboard_refuses_impossible_geometry(kwargs, message):
    with pytest.raises(ModelBuildError, match=message):
        Taskboard(**kwargs)


def test_a_peg_longer_than_the_reach_is_refused():
    with pytest.raises(ModelBuildError, match=r"Taskboard.peg_length_m: 0.9 m puts the wrist .* allowed: 0.774 m "
                                              r"\(98 % of the LWR 4\+'s 0.790 m reach"):
        Scene(taskboard=Taskboard(peg_length_m=0.9))


def test_a_margin_above_the_side_gap_is_refused():
    with pytest.raises(ModelBuildError, match=r"ContactSettings.margin_m: 0.0001 m must be below the side gap .* = 7.5e-05 m"):
        Scene(taskboard=Taskboard(clearance_m=0.00015), contact=ContactSettings(margin_m=0.0001))


@pytest.mark.parametrize(
    "factory, message",
    [
        (lambda: ContactSettings(solref=(0.001, 1.0)), r"solref: .*timeconst >= 2 \* timestep_s = 0.002 s"),
        (lambda: ContactSettings(solimp=(0.99, 0.95, 0.001, 0.5, 2.0)), r"solimp: .*0 < dmin <= dmax < 1"),
        (lambda: ContactSettings(solref=(-2e5, 900.0)), r"solref: the direct form is \(-stiffness, -damping\) .* got \(-200000.0, 900.0\)"),
        (lambda: ContactSettings(solreffriction=(0.001, 1.0)),
         r"solreffriction: expected \(0, 0\) \(as solref\), \(timeconst, dampratio\) with timeconst >= 2 \* timestep_s = 0.002 s"),
        (lambda: ContactSettings(solreffriction=(0.2,)), r"solreffriction: .* got \(0.2,\)"),
        (lambda: ContactSettings(integrator="leapfrog"), r"integrator: 'leapfrog'; allowed: implicitfast"),
        (lambda: ContactSettings(cone="round"), r"cone: 'round'; allowed: elliptic, pyramidal"),
        (lambda: CameraIntrinsics(width_px=10), r"CameraIntrinsics.width_px: expected an integer in \[16, 4096\], got 10"),
        (lambda: CameraPath(kind="orbit"), r"CameraPath.kind: 'orbit'; allowed: hold, approach"),
        (lambda: Scene(camera_path=CameraPath(start_distance_m=2.0)), r"CameraPath.start_distance_m: 2 m from the hole .* arm 1's wrist"),
    ],
)
def test_other_settings_are_checked(factory, message):
    with pytest.raises(ModelBuildError, match=message):
        factory()


def test_geometry_helpers():
    tb = Taskboard(peg_side_m=0.02, clearance_m=0.00015)
    assert tb.hole_side_m == pytest.approx(0.02015)
    assert tb.side_gap_m == pytest.approx(0.000075)
    K = CameraIntrinsics(width_px=640, height_px=480, fovy_deg=90.0).matrix
    assert K[0, 0] == pytest.approx(240.0) and K[0, 2] == 320.0 and K[1, 2] == 240.0
    assert not K.flags.writeable


def test_a_hole_arm_2_cannot_reach_over_is_refused_when_the_world_is_built():
    from shared_control.sim.params import CameraPath
    from shared_control.sim.world import World

    # right above arm 2's base: within the wrist's reach (the scene accepts it), but the arm would
    # have to fold onto itself
    scene = Scene(hole_position_m=(0.0, -0.25, 0.12), camera_path=CameraPath(start_distance_m=0.3))
    with pytest.raises(ModelBuildError, match=r"Scene.hole_position_m: arm 2 cannot hold the peg over the hole at \(0.0, -0.25, 0.12\)"):
        World(scene)
