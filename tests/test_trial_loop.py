"""The compiled 6-DoF and 1-DoF trial ticks agree with the components stepped by their own methods.

:func:`_reference_run6` and :func:`_reference_run1` are the data flow of :mod:`shared_control.trial`
written with the public methods of the world, the mapping, the channels, the energy ports, the
guidance field and the master, in the order :func:`shared_control.trial.tick.tick6` (resp.
``tick1``) documents. Both runs start from the same scenario and seed. The compiled steps are the
blocks' own, but a compiled expression may round differently from numpy's (BLAS, FMA contraction),
so every signal must agree to :data:`RTOL` relative (:data:`ATOL` absolute, SI) over the run: a
missing or reordered step shows as a difference many orders of magnitude larger.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shared_control.scenario import load_scenario
from shared_control.trial import build_components
from shared_control.trial import tick as TT
from shared_control.trial.loop import TrialLoop
from shared_control.uncertainty import se3

RTOL, ATOL = 1e-9, 1e-12
# signals both loops write, compared row by row
COMPARED = ("depth_m", "p_peg", "f_env", "t_env", "f_ft", "t_ft", "w_ft_sensed", "w_env_sensed", "ft_force_over",
            "slave_power", "f_felt", "f_fb", "f_guid", "t_felt", "t_fb", "t_guid", "f_guid_slave", "f_hand",
            "p_master", "v_master", "w_master", "gain_scale", "energy", "est_valid", "cov")


def _padded(x: np.ndarray, n: int) -> np.ndarray:
    """A position-force packet with the architectures' fields (unused by it) zero, as the tick sends it."""
    return np.concatenate([x, np.zeros(n - x.size)])


def _run_and_compare(sc, n: int, ref: dict, keys) -> TrialLoop:
    """Run the compiled loop for ``n`` ticks; every signal in ``keys`` as ``ref``'s within RTOL, ATOL."""
    loop = TrialLoop(sc, build_components(sc))
    status, reason = loop.run()
    assert loop.signals.used == n, reason
    for key in keys:
        got = loop.signals[key]
        if key in ("cov", "est_valid"):  # written at estimator outputs only, then held: compare the outputs
            rows = np.flatnonzero(loop.estimate_rows[:n])
            assert rows.size > 50
            got, want = got[rows], ref[key][rows]
        else:
            want = ref[key]
        np.testing.assert_allclose(got, want, rtol=RTOL, atol=ATOL, err_msg=key)
    return loop


def _sense(loop, io: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """The F/T sensors stepped on the truth: the wrist's and the taskboard's readings, the true
    environment wrench, and the signals the sensors and the truth give."""
    env = loop.world.environment_wrench()
    yw, yb = loop.ft_wrist.step(io[:6]), loop.ft_board.step(env)
    rec = {"f_env": env[:3], "t_env": env[3:], "f_ft": io[:3], "t_ft": io[3:6], "w_ft_sensed": yw, "w_env_sensed": yb,
           "ft_force_over": [float(loop.ft_wrist.force_over_range), float(loop.ft_board.force_over_range)],
           "slave_power": float(io[6:12] @ io[12:18])}
    return yw, yb, env, rec


def _share(applied: np.ndarray, wanted: np.ndarray) -> float:
    n2 = float(wanted @ wanted)
    return math.sqrt(float(applied @ applied) / n2) if n2 > 0.0 else 0.0


def _reference_run6(scenario, n_ticks: int) -> dict[str, np.ndarray]:
    comp = build_components(scenario)
    loop = TrialLoop(scenario, comp)
    w, m, op, perc, guid, obs = loop.world, loop.master, loop.operator, loop.perception, loop.guidance, loop.obs
    sp, sf, st = loop.sp, loop.sf, loop.mapping.torque_scale
    T_hole = loop.T_world_hole_true
    z_hole = T_hole[:3, 2].copy()
    d_hole = float(z_hole @ T_hole[:3, 3])
    out = {k: np.zeros((n_ticks, *loop.signals.arrays[k].shape[1:])) for k in COMPARED}
    out["cov"].fill(np.nan)
    f_last, x_last, t_last, R_last = np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3)
    raw_est = est = None
    for k in range(n_ticks):
        p_m, R_m = m.pose_measured()
        obs.tick, obs.p_m, obs.R_master = k, p_m, R_m
        obs.v_m_s3, obs.omega_rad_s = m.velocity_m_s, m.omega_rad_s
        obs.force_felt3_N, obs.torque_felt_Nm = m.force_applied_N, m.torque_applied_Nm
        loop.video_tick(k)
        hand = op.act(obs)
        # master -> slave
        p_t, R_t = loop.mapping.setpoint(p_m, R_m)
        fb = np.concatenate([p_t, R_t.ravel(), sp * m.velocity_m_s, m.omega_rad_s, [loop.port_m.energy_in_J]])
        rx = loop.fwd.transfer(k, _padded(fb, TT.FWD6))
        T_set = np.eye(4)
        T_set[:3, 3], T_set[:3, :3] = rx[:3], rx[3:12].reshape(3, 3)
        w.set_setpoint(T_set, rx[12:18])
        w.step()
        perc.tick(w.tick)
        # the remote side
        T_peg = w.T_world_peg_true()
        if perc.estimate is not raw_est:
            raw_est = est = perc.estimate
            if loop.bias_T is not None:
                est = dataclasses.replace(est, T_peg_hole_est=est.T_peg_hole_est @ loop.bias_T)
            out["cov"][k] = est.cov_hole
            out["est_valid"][k] = float(est.valid)
        guid.update(est, T_peg)
        io = w.read_loop_signals(np.zeros(18))
        yw, _, _, rec = _sense(loop, io)
        wg = guid.wrench(T_peg, io[12:18])
        if loop.tdpa:
            loop.port_s.observe_input(-float(io[6:12] @ io[12:18]))
        ry = loop.bwd.transfer(k, _padded(np.concatenate([yw[:3], wg, [loop.port_s.energy_in_J], np.zeros(3), yw[3:]]),
                                          TT.BACK))
        # the master side: the sensed wrench and the guidance's
        f_fb, f_g, t_fb, t_g = sf * ry[0:3], sf * ry[3:6], st * ry[13:16], sf * ry[6:9]
        f, t = f_fb + f_g, t_fb + t_g
        if loop.tdpa:
            x, R = m.position_m, m.R
            if k:
                loop.port_m.correct_work(float(f_last @ (x - x_last)) + float(t_last @ se3.so3_log(R @ R_last.T)))
            x_last, R_last = x, R
            s = loop.port_m.scale(float(f @ m.velocity_m_s + t @ m.omega_rad_s), ry[9])
            f, t = f * s, t * s
        m.step(f, t, hand)
        f_last, t_last = f, t
        fa, ta = m.force_applied_N, m.torque_applied_Nm
        r, rt = _share(fa, f_fb + f_g), _share(ta, t_fb + t_g)
        E_m, E_s = loop.port_m, loop.port_s
        rec |= {"depth_m": float(z_hole @ T_peg[:3, 3]) - d_hole, "p_peg": T_peg[:3, 3],
                "f_felt": fa, "f_fb": r * f_fb, "f_guid": r * f_g, "f_guid_slave": wg, "t_felt": ta, "t_fb": rt * t_fb,
                "t_guid": rt * t_g, "f_hand": m.hand_force_N, "p_master": m.position_m,
                "v_master": m.velocity_m_s, "w_master": m.omega_rad_s, "gain_scale": guid.scale,
                "energy": ([E_m.energy_in_J, E_m.energy_out_J, E_m.dissipated_J, E_s.energy_in_J,
                            float(E_m.active)] if loop.tdpa else np.zeros(5))}
        for key, v in rec.items():
            out[key][k] = v
    return out


CASES = {
    "lab_6dof": lambda sc: sc,
    "tdpa_10ms_lossy": lambda sc: dataclasses.replace(sc, coupling=dataclasses.replace(
        sc.coupling, passivity="tdpa",
        forward=dataclasses.replace(sc.coupling.forward, delay_s=0.01, jitter_s=0.002, loss_good=0.02),
        backward=dataclasses.replace(sc.coupling.backward, delay_s=0.01, loss_good=0.02))),
    "offset_estimate": lambda sc: dataclasses.replace(sc, estimate_bias=(0.002, 0.0, 0.0, 0.0, 0.0, 0.0)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_6dof_tick_equals_the_components_stepped_by_their_methods(case):
    sc = CASES[case](load_scenario("lab_6dof").with_gains("precision"))
    sc = dataclasses.replace(sc, time_limit_s=1.6)  # a reach, the first estimates and the gains rising
    n = sc.n_ticks
    ref = _reference_run6(sc, n)
    loop = _run_and_compare(sc, n, ref, COMPARED)
    assert np.any(loop.signals["gain_scale"] > 0.0)  # the guidance acted
    assert np.any(np.linalg.norm(loop.signals["f_guid"], axis=1) > 0.0)


# ---------------------------------------------------------------------------------------------- 1-DoF
COMPARED1 = ("depth_m", "p_peg", "f_env", "t_env", "f_ft", "t_ft", "w_ft_sensed", "w_env_sensed", "ft_force_over",
             "slave_power", "f_felt", "f_fb", "f_guid", "f_guid_slave", "axis", "f_hand",
             "p_master", "v_master", "gain_scale", "stiffness", "energy", "qpos", "R_peg", "est_valid", "cov")


def _reference_run1(scenario, n_ticks: int) -> dict[str, np.ndarray]:
    """The 1-DoF trial (joystick along the alignment reference's axis) stepped by the components' methods."""
    comp = build_components(scenario)
    loop = TrialLoop(scenario, comp)
    w, m, op, perc, guid, obs = loop.world, loop.master, loop.operator, loop.perception, loop.guidance, loop.obs
    sp, sf, tdpa = loop.sp, loop.sf, loop.tdpa
    T_hole = loop.T_world_hole_true
    z_hole = T_hole[:3, 2].copy()
    d_hole = float(z_hole @ T_hole[:3, 3])
    T_ref = loop.T_start.copy()
    k_axial = float(scenario.arm.stiffness[2])
    floor = np.asarray(scenario.arm.alignment_floor, dtype=float)
    zeta = np.full(6, scenario.arm.damping_ratio)
    k_set = loop.arm_stiffness.copy()
    guided = scenario.guidance.mode != "none"
    out = {k: np.zeros((n_ticks, *loop.signals.arrays[k].shape[1:])) for k in COMPARED1}
    out["cov"].fill(np.nan)
    f_last = x_last = 0.0
    raw_est = est = None
    for k in range(n_ticks):
        obs.tick, obs.x_m, obs.v_m_s, obs.force_felt_N = k, m.position_measured, m.velocity_m_s, m.force_applied_N
        loop.video_tick(k)
        hand = op.act(obs)
        # master -> slave: the joystick's displacement along the reference axis
        rx = loop.fwd.transfer(k, _padded(np.array([m.position_measured, m.velocity_m_s, loop.port_m.energy_in_J]),
                                          TT.FWD1))
        z = T_ref[:3, 2]
        ds = float(z @ (loop.T_start[:3, 3] - T_ref[:3, 3])) + sp * (rx[0] - loop.x0)
        T_set = T_ref.copy()
        T_set[:3, 3] = T_ref[:3, 3] + ds * z
        w.set_setpoint(T_set, np.concatenate([(sp * rx[1]) * z, np.zeros(3)]))
        w.step()
        perc.tick(w.tick)
        # the remote side
        T_peg = w.T_world_peg_true()
        if perc.estimate is not raw_est:
            raw_est = est = perc.estimate
            if est is not None and loop.bias_T is not None:
                est = dataclasses.replace(est, T_peg_hole_est=est.T_peg_hole_est @ loop.bias_T)
            if est is not None:
                out["cov"][k] = est.cov_hole
                out["est_valid"][k] = float(est.valid)
        guid.update(est, T_peg)
        io = w.read_loop_signals(np.zeros(18))
        yw, _, _, rec = _sense(loop, io)
        wg = guid.wrench(T_peg, io[12:18])
        g_ax = guid.axial_force(T_peg, io[12:18])
        if guided:
            T_ref, k_align = guid.alignment(k_axial, floor, T_world_default=loop.T_start)
            if not k % 10 and np.any(k_align != k_set):
                w.set_stiffness(k_align, damping_ratio=zeta)
                k_set = k_align
        if tdpa:
            loop.port_s.observe_input(-float(io[6:12] @ io[12:18]))
        ry = loop.bwd.transfer(k, _padded(np.concatenate([yw[:3], [g_ax], wg[1:], [loop.port_s.energy_in_J],
                                                          T_ref[:3, 2], yw[3:]]), TT.BACK))
        # the master side
        za = ry[10:13]
        f_fb, f_g = sf * float(za @ ry[:3]), sf * ry[3]
        f = f_fb + f_g
        if tdpa:
            x = m.position_m
            if k:
                loop.port_m.correct_work(f_last * (x - x_last))
            x_last = x
            f *= loop.port_m.scale(f * m.velocity_m_s, ry[9])
        m.step(f, hand)
        f_last = f
        fa = m.force_applied_N
        r = fa / (f_fb + f_g) if (f_fb + f_g) != 0.0 else 0.0
        E_m, E_s = loop.port_m, loop.port_s
        rec |= {"depth_m": float(z_hole @ T_peg[:3, 3]) - d_hole, "p_peg": T_peg[:3, 3],
                "f_felt": fa * za, "f_fb": (r * f_fb) * za,
                "f_guid": (r * f_g) * za, "f_guid_slave": wg, "axis": za, "gain_scale": guid.scale,
                "stiffness": w.stiffness, "qpos": w.data.qpos, "R_peg": T_peg[:3, :3],
                "energy": ([E_m.energy_in_J, E_m.energy_out_J, E_m.dissipated_J, E_s.energy_in_J,
                            float(E_m.active)] if tdpa else np.zeros(5))}
        for key, v in rec.items():
            out[key][k] = v
        out["f_hand"][k, 0], out["v_master"][k, 0], out["p_master"][k, 0] = m.hand_force_N, m.velocity_m_s, m.position_m
    return out


def _lossy_axial(sc):
    """TDPA over 10 ms with jitter and loss, a 2 mm offset estimate and an axial guidance gain (so the
    joystick renders guidance), fixed gains."""
    ch = dataclasses.replace(sc.coupling.forward, delay_s=0.01, jitter_s=0.002, loss_good=0.02)
    g = dataclasses.replace(sc.guidance, mode="fixed", stiffness=np.array([1000.0, 1000.0, 300.0, 2.0, 2.0, 2.0]),
                            damping=np.array([20.0, 20.0, 5.0, 0.02, 0.02, 0.02]))
    return dataclasses.replace(sc, guidance=g, estimate_bias=(0.002, 0.0, 0.0, 0.0, 0.0, 0.0),
                               coupling=dataclasses.replace(sc.coupling, passivity="tdpa", forward=ch,
                                                            backward=dataclasses.replace(ch, jitter_s=0.0)))


CASES1 = {
    "interact_joystick": ("interact_joystick", lambda sc: sc),
    "interact": ("interact", lambda sc: sc),  # TDPA, 425 ms each way, 1 % loss
    "tdpa_10ms_lossy_offset_axial": ("interact_joystick", _lossy_axial),
}


@pytest.mark.parametrize("case", sorted(CASES1))
def test_compiled_1dof_tick_equals_the_components_stepped_by_their_methods(case):
    name, edit = CASES1[case]
    sc = dataclasses.replace(edit(load_scenario(name)), time_limit_s=1.8)  # a reach, the estimates, the gains rising
    n = sc.n_ticks
    ref = _reference_run1(sc, n)
    loop = _run_and_compare(sc, n, ref, COMPARED1)
    # the joystick's record is the loop's: the device reads the state the loop left
    assert loop.master.position_m == loop.signals["p_master"][-1, 0]
    assert loop.master.velocity_m_s == loop.signals["v_master"][-1, 0]
    assert np.any(loop.signals["gain_scale"] > 0.0)  # the guidance acted
    assert np.any(np.abs(np.diff(loop.signals["stiffness"][:, 0])) > 0.0)  # and set the alignment stiffness
    assert np.any(loop.signals["f_fb"] != 0.0)  # the feedback reached the joystick
    if loop.tdpa:
        assert np.any(loop.signals["energy"][:, 0] > 0.0)
    if case == "tdpa_10ms_lossy_offset_axial":
        assert np.any(loop.signals["f_guid"] != 0.0)  # the axial guidance reached the joystick
        assert loop.fwd.lost > 0 and loop.bwd.lost > 0


def test_rows_filled_while_streaming_equal_the_rows_filled_at_the_end():
    """A recording fills each finished block's derived and held rows during the loop (``fill_rows``);
    the end of the loop fills only the rows after those filled without a gap from row 0. Every signal
    must equal, bit for bit, that of the same trial whose rows are all filled at the end: with blocks
    filled in order, and with one block filled past the start only (the end then fills every row)."""
    sc = dataclasses.replace(load_scenario("lab_6dof"), time_limit_s=2.5)
    plain = TrialLoop(sc, build_components(sc))
    plain.run()
    for blocks in ("in_order", "gap"):
        streamed = TrialLoop(sc, build_components(sc))
        done = [0]

        def progress(frac: float, _loop=streamed, _blocks=blocks, _done=done) -> None:
            k = _loop.k
            if _blocks == "gap":
                if k > 1500 and not _done[0]:
                    _loop.fill_rows(1000, 1500)  # rows 0 .. 999 not filled: nothing counts as final
                    _done[0] = 1500
            else:
                _loop.fill_rows(_done[0], k)
                _done[0] = k

        streamed.run(progress)
        assert done[0] >= 1500 and streamed.signals.used == plain.signals.used > done[0]
        assert np.count_nonzero(streamed.estimate_rows) > 100
        for key in plain.signals.arrays:
            np.testing.assert_array_equal(streamed.signals[key], plain.signals[key], err_msg=f"{blocks}: {key}")
    # rows filled from row 0 on are final: asked again (the recorder's last block after the end), none is refilled
    plain.signals.arrays["gain_diag"][plain.signals.used - 1] = -1.0
    plain.fill_rows(plain.signals.used - 10, plain.signals.used)
    assert (plain.signals.arrays["gain_diag"][plain.signals.used - 1] == -1.0).all()


def test_the_tick_overload_resolved_once_is_the_dispatcher_s():
    from numba import njit

    from shared_control.trial.loop import compiled_overload

    @njit
    def f(k, a, t):
        a[0] += k * t[1][2]
        return a[0]

    args = (3, np.ones(2), (np.zeros(1), np.arange(4.0)))
    fast = compiled_overload(f, args)
    assert fast is not f and fast(*args) == 7.0 and f(*args) == 13.0
    assert len(f.overloads) == 1  # the same machine code, no second compile

    def g(x):
        return x

    assert compiled_overload(g, (1,)) is g  # not a dispatcher (e.g. a wrapped tick): left as it is


class _ActEveryTick:
    """The scripted operator behind the bare protocol (no ``compiled_record``): the loop calls its
    ``act`` on every tick and hands the compiled tick each hand through the loop's own record."""

    def __init__(self, op) -> None:
        self._op, self.arm = op, op.arm

    def reset(self, ctx) -> None:
        self._op.reset(ctx)

    def act(self, obs):
        return self._op.act(obs)

    @property
    def done(self) -> bool:
        return self._op.done


@pytest.mark.parametrize("name", ["lab_6dof", "interact_joystick"])
def test_the_operator_stepped_inside_the_compiled_tick_equals_its_act_on_every_tick(name):
    """On the ticks its decisions have nothing to do, the compiled tick runs the scripted operator's
    compiled step itself (``compiled_record``); every signal must equal, bit for bit, that of the
    same trial with the operator's ``act`` called on every tick, and the decisions must have run on
    few ticks only."""
    sc = dataclasses.replace(load_scenario(name), time_limit_s=3.0)
    fused = TrialLoop(sc, build_components(sc))
    calls = [0]
    act = fused.operator.act

    def counted(obs, _act=act):
        calls[0] += 1
        return _act(obs)

    fused.operator.act = counted
    assert fused.record_operator
    fused.run()
    comp = build_components(sc)
    plain = TrialLoop(sc, dataclasses.replace(comp, operator=_ActEveryTick(comp.operator)))
    assert not plain.record_operator
    plain.run()
    assert fused.signals.used == plain.signals.used > 1000
    assert 0 < calls[0] < fused.signals.used // 10
    for key in plain.signals.arrays:
        np.testing.assert_array_equal(fused.signals[key], plain.signals[key], err_msg=key)


def test_an_operator_record_of_another_dtype_is_refused():
    from shared_control.errors import SharedControlError

    sc = dataclasses.replace(load_scenario("lab_6dof"), time_limit_s=0.5)
    comp = build_components(sc)
    comp.operator.compiled_record = lambda: (np.zeros(1), np.zeros((3, 4)))
    with pytest.raises(SharedControlError, match=r"compiled_record\(\) must return a \(1,\) array"):
        TrialLoop(sc, comp)


def _run_both(sc, progress_edit=None):
    """The trial with the compiled runs and with every tick through the per-tick calls: the two loops,
    their results and the ticks at which the progress callback ran."""
    out = []
    for runs in (True, False):
        loop = TrialLoop(sc, build_components(sc))
        loop.compiled_runs = runs
        ks: list[int] = []

        def progress(frac: float, _loop=loop, _ks=ks) -> None:
            _ks.append(_loop.k)
            if progress_edit is not None:
                progress_edit(_loop)

        out.append((loop, loop.run(progress), ks))
    return out


@pytest.mark.parametrize("name", ["lab_6dof", "interact_joystick"])
def test_the_compiled_runs_equal_the_per_tick_calls(name):
    """The ticks on which Python has nothing to do run in compiled runs of the world's step and the
    compiled tick; every signal, the status and the ticks of the progress reports must equal, bit for
    bit, those of the same trial stepped through the per-tick calls, and most ticks must have run
    compiled."""
    sc = dataclasses.replace(load_scenario(name), time_limit_s=2.5)
    (fast, res_fast, ks_fast), (plain, res_plain, ks_plain) = _run_both(sc)
    assert res_fast == res_plain and ks_fast == ks_plain == [1000, 2000]
    assert fast.signals.used == plain.signals.used == sc.n_ticks and plain.compiled_ticks == 0
    assert fast.compiled_ticks > 0.8 * fast.signals.used
    assert fast.world.tick == plain.world.tick
    for key in plain.signals.arrays:
        np.testing.assert_array_equal(fast.signals[key], plain.signals[key], err_msg=key)


def test_a_world_unstable_inside_a_compiled_run_fails_the_trial_at_that_tick():
    """A state MuJoCo finds bad (a non-finite velocity, set after the first second's progress report)
    stops the compiled run at the next step: the trial fails with World.step's reason at the same tick
    as when every tick goes through World.step."""
    sc = dataclasses.replace(load_scenario("lab_6dof"), time_limit_s=2.5)

    def blow_up(loop) -> None:
        if loop.k == 1000:
            loop.world.data.qvel[8] = np.nan

    (fast, res_fast, _), (plain, res_plain, _) = _run_both(sc, blow_up)
    assert res_fast == res_plain
    assert res_fast[0] == "failed" and "became unstable by tick" in res_fast[1]
    assert fast.signals.used == plain.signals.used == 1001 and fast.world.tick == plain.world.tick
    for key in plain.signals.arrays:
        np.testing.assert_array_equal(fast.signals[key], plain.signals[key], err_msg=key)


def test_a_replaced_world_step_is_called_on_every_tick():
    """A wrapper put on World.step (to time or check each step) sees every tick: the loop then runs no
    compiled run."""
    sc = dataclasses.replace(load_scenario("lab_6dof"), time_limit_s=0.5)
    comp = build_components(sc)
    calls = [0]
    step = comp.world.step

    def counted(n=1, _step=step):
        calls[0] += n
        _step(n)

    comp.world.step = counted
    assert comp.world.loop_step_args() is None
    loop = TrialLoop(sc, comp)
    calls[0] = 0  # the pre-positioning's steps
    loop.run()
    assert calls[0] == loop.signals.used == sc.n_ticks and loop.compiled_ticks == 0
