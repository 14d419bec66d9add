"""One compiled World.step (MuJoCo's C functions called from the kernel) against the bindings' calls,
and the impedance controller's named record."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from shared_control.scenario import load_scenario
from shared_control.sim import _kernels as K
from shared_control.sim.controller import mujoco_c_functions
from shared_control.sim.world import World


def _reference_step(w: World, n: int) -> None:
    """``World.step`` written with the bindings: mj_step1, arm 1's target, the controller, mj_step2."""
    m, d = w.model, w.data
    a1 = m.actuator("a1_p1").id
    for _ in range(n):
        mujoco.mj_step1(m, d)
        d.ctrl[a1:a1 + 7] = w.camera_arm.q_target(w.tick)
        w.controller.update()
        mujoco.mj_step2(m, d)
        w.tick += 1


@pytest.mark.skipif(mujoco_c_functions() is None, reason="MuJoCo's shared library not found next to the bindings")
def test_compiled_step_equals_the_bindings_bit_for_bit_in_contact_with_the_camera_moving():
    scene = load_scenario("lab_6dof").scene
    a, b = World(scene), World(scene)
    assert scene.camera_path.kind == "approach"
    for w in (a, b):  # the peg 10 mm beside the hole pressed 10 mm into the board: contact
        T = w.T_world_peg_true()
        T[:3, 3] += 0.03 * T[:3, 2] + 0.01 * T[:3, 0]
        w.set_setpoint(T, np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.1]))
        w.set_stiffness(np.array([2000.0, 3000.0, 3500.0, 100.0, 200.0, 250.0]))
    a.step(1500)
    _reference_step(b, 1500)
    assert a.in_contact() and b.in_contact()
    for name in ("qpos", "qvel", "ctrl", "qacc", "sensordata"):
        assert np.array_equal(getattr(a.data, name), getattr(b.data, name)), name
    assert np.array_equal(a.commanded_wrench(), b.commanded_wrench())
    assert np.array_equal(a.stiffness, b.stiffness)
    assert not np.array_equal(a.q_camera(), a.camera_arm.q_target(0))  # arm 1 moved along its path


def test_the_controllers_record_is_named_and_its_attributes_view_it():
    w = World()
    c = w.controller
    assert c.P.dtype == K.IMPEDANCE and c.P.shape == (1,)
    for view, field in ((c.x_d, "x_d"), (c.xmat_d, "R_d"), (c.k_cur, "k_cur"), (c.wrench, "wrench")):
        assert np.shares_memory(view, c.P[0][field])
    T = w.T_world_peg_true()
    T[:3, 3] += (0.0, 0.0, 0.01)
    w.set_setpoint(T, np.arange(6.0))
    assert np.array_equal(c.P[0]["x_d"], T[:3, 3]) and np.array_equal(c.P[0]["R_d"], T[:3, :3])
    assert np.array_equal(c.P[0]["v_d"], np.arange(6.0))
    assert not c.use_damping
    w.set_stiffness(np.full(6, 100.0), damping=np.full(6, 5.0))
    assert c.use_damping and c.P[0]["use_damping"] == 1
    w.set_stiffness(np.full(6, 100.0), damping_ratio=np.full(6, 0.7))
    assert not c.use_damping
