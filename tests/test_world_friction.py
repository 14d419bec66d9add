"""The bristle friction against Coulomb's known answers: a 1 kg box on the board material, and the peg.

Known answers: a slip from 88 mm/s stops after v0 / (mu g) = 30 ms; a sideways load below mu m g
moves nothing (after the presliding ratio mu / sigma0); friction / normal = mu at any sliding
speed; a torque about the normal below mu fn r turns nothing, above it the moment is mu fn r.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from shared_control.errors import ModelBuildError, ScenarioError
from shared_control.scenario import parse_scenario
from shared_control.sim import coulomb as C
from shared_control.sim.friction import BristleFriction
from shared_control.sim.params import GRAVITY, ContactSettings, Scene
from shared_control.sim.world import World

MU = 0.3
BRISTLE = ContactSettings(friction_model="bristle")


def test_a_slip_from_88_mm_s_is_arrested_as_coulomb_says():
    r = C.slip_stop(0.088, BRISTLE)
    assert r["coulomb_s"] == pytest.approx(0.0299, abs=1e-4)
    assert r["arrest_s"] <= r["coulomb_s"] + 0.002  # within 5 um of its rest by the Coulomb time
    assert r["stop_s"] < 0.040  # and still, after the presliding's recoil
    # the 1 ms semi-implicit step travels v0 dt / 2 less than the continuous v0^2 / (2 mu g)
    assert r["distance_m"] == pytest.approx(r["coulomb_distance_m"] - 0.5 * 0.088 * 0.001, abs=5e-6)


def test_a_sideways_load_below_the_cone_does_not_creep():
    r = C.creep(0.8, BRISTLE)
    assert abs(r["creep_m_s"]) < 1e-6
    # the presliding: the bristle deflects by 0.8 mu / sigma0 = 2.4 um and holds
    assert r["presliding_m"] == pytest.approx(0.8 * MU / 1e5, rel=0.02)


@pytest.mark.parametrize("speed", [0.005, 0.01, 0.02])
def test_sliding_friction_is_mu_times_the_normal_force_at_any_speed(speed):
    r = C.sliding_ratio(speed, BRISTLE)
    assert r["speed_m_s"] == pytest.approx(speed, rel=0.01)  # it slides at the anchor's speed
    assert r["normal_N"] == pytest.approx(GRAVITY, rel=0.01)
    assert r["ratio"] == pytest.approx(MU, rel=0.02)


def test_above_the_cone_the_box_slides_and_below_it_holds():
    box = C.Box(BRISTLE)
    x0 = box.x
    for _ in range(300):
        box.step(1.2 * MU * GRAVITY)  # 20 % above the cone: a = 0.2 mu g
    travelled = box.x - x0
    assert travelled == pytest.approx(0.5 * 0.2 * MU * GRAVITY * 0.3 ** 2, rel=0.05)


def _twist_box(torque_Nm: float, ticks: int = 400):
    box = C.Box(BRISTLE)
    m, d = box.model, box.data
    fr = box.friction
    assert fr is not None
    turned = 0.0
    for _ in range(ticks):
        d.qfrc_applied[5] = torque_Nm  # about the box's z, the plate's normal
        mujoco.mj_step1(m, d)
        fr.step(*fr.body_jacobian())
        mujoco.mj_step2(m, d)
        turned += box.dt * float(d.qvel[5])
    (p,) = [p for p in fr.patches if p["active"]]
    return turned, p


def test_torsional_friction_holds_below_mu_fn_r_and_slides_at_it():
    # four corner contacts of the 40 mm face: the torsional radius is the half diagonal, 28.3 mm
    r = 0.02 * np.sqrt(2.0)
    limit = MU * GRAVITY * r
    turned, p = _twist_box(0.8 * limit)
    assert p["r"] == pytest.approx(r, rel=1e-6) and p["ncon"] == 4
    assert abs(turned) < 1e-4 and p["stick"]
    assert p["m"] == pytest.approx(-0.8 * limit, rel=1e-3)
    turned, p = _twist_box(1.5 * limit)
    assert turned > 0.01 and not p["stick"]
    assert p["m"] == pytest.approx(-limit, rel=1e-6)


def test_the_friction_never_leaves_the_cone_and_the_board_feels_its_reaction():
    from shared_control.sim.insertion import run_insertion
    from shared_control.sim.params import Taskboard

    w = World(Scene(taskboard=Taskboard(chamfer_m=0.001), contact=BRISTLE, start_height_m=0.005))

    seen = []
    step = w.step

    def checking_step(n=1):
        for _ in range(n):
            step()
            for p in w.contact_patches():
                f = np.hypot(np.linalg.norm(p["friction"]), p["moment"] / p["radius"] if p["radius"] else 0.0)
                assert f <= MU * p["fn"] * (1 + 1e-9) + 1e-12
                assert abs(p["friction"] @ p["normal"]) < 1e-9 * (1 + p["fn"])  # in the tangent plane
                seen.append(p["stick"])
            # the flange sensor (peg side) and the board sensor (reaction) agree, up to the peg's inertia
            fb, ff = w.environment_wrench()[:3], w.contact_wrench_from_flange()[:3]
            assert np.linalg.norm(fb - ff) < 0.5 + 0.02 * np.linalg.norm(fb)

    w.step = checking_step
    r = run_insertion(w.scene, 0.001, world=w, align_s=0.1, settle_s=0.05, window_s=0.05, speed_m_s=0.05)
    assert r.outcome == "inserted"
    assert any(seen) and not all(seen)  # it stuck and it slid


def test_the_native_switch_gives_mujoco_friction_and_bad_values_are_refused():
    assert ContactSettings().friction_model == "bristle"  # the default
    w = World(Scene(contact=ContactSettings(friction_model="native")))  # MuJoCo's friction
    assert w.friction is None and w.contact_patches() == []
    assert set(int(x) for x in w.model.geom_condim[w.model.geom_contype > 0]) == {3}
    w = World(Scene())
    assert w.friction is not None
    assert set(int(x) for x in w.model.geom_condim[w.model.geom_contype > 0]) == {1}
    # the scenario's [world] friction_model key (default: ContactSettings'); a bad value is refused
    assert parse_scenario({}, "x.toml").scene.contact.friction_model == ContactSettings.friction_model
    assert parse_scenario({"world": {"friction_model": "bristle"}}, "x.toml").scene.contact.friction_model == "bristle"
    with pytest.raises(ScenarioError, match=r"x.toml: world.friction_model = 'lugre': unknown; allowed: bristle, native"):
        parse_scenario({"world": {"friction_model": "lugre"}}, "x.toml")
    with pytest.raises(ModelBuildError, match=r"ContactSettings.friction_model: 'lugre'; allowed: bristle, native"):
        ContactSettings(friction_model="lugre")
    with pytest.raises(ModelBuildError, match=r"ContactSettings.bristle_stiffness_per_m: must be a finite number > 0"):
        ContactSettings(bristle_stiffness_per_m=0.0)


def test_bristle_friction_needs_condim_1():
    box = C.Box(ContactSettings(friction_model="native"))  # condim 3
    m = box.model
    with pytest.raises(ModelBuildError, match=r"condim \[3, 3\]; the bristle friction needs condim 1"):
        BristleFriction(m, box.data, m.body("box").id, m.body("plate").id, mu=MU, sigma0=1e5)


def test_same_inputs_same_friction_bit_for_bit():
    def run():
        box = C.Box(BRISTLE)
        box.data.qvel[0] = 0.05
        for k in range(100):
            box.step(1.0 if k % 7 else -2.0)
        return box.data.qpos.copy(), box.friction.patches.copy()

    (qa, pa), (qb, pb) = run(), run()
    np.testing.assert_array_equal(qa, qb)
    assert pa.tobytes() == pb.tobytes()
