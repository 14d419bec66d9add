"""Compiled (numba) pieces of the 6-DoF trial tick (:mod:`shared_control.trial_loop`).

Each function does, in one call, what a run of the loop's Python lines did with numpy, in the same
operations and order, so the results are equal bit for bit: element-wise products and sums round as
numpy's, dot products go through ``np.dot`` (the same BLAS ``ddot`` as numpy's ``@``, as in
:func:`shared_control.teleop._kernels.remote6_tick`), and the master, mapping, channel, passivity
and setpoint steps are the kernels the components' own methods call. tests/test_trial.py pins the
trial's signals against golden runs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared_control.sim import _kernels as SK
from shared_control.teleop import _kernels as TK


@njit(cache=True)
def outgoing6(tick, A, pm, Rm, v_m, w_m, sp, e_in, fb, vals, sent, I, F, u, held, T_set, tw, tol,
              P):  # pragma: no cover
    """Master pose -> mapped setpoint packet ``fb`` (19,) -> forward channel -> the slave's setpoint.

    ``fb = [p_task (3), R_task (9), sp v_m (3), w_m (3), port energy in]`` (``Mapping6.setpoint``),
    ``Channel.transfer`` (uniforms refilled by the caller), then ``T_set`` (4, 4) and ``tw`` (6,)
    from the packet held and loaded as ``World.set_setpoint`` does; False if the world refused it.
    """
    TK.map6_setpoint(A, pm, Rm, fb)
    for i in range(3):
        fb[12 + i] = sp * v_m[i]
        fb[15 + i] = w_m[i]
    fb[18] = e_in
    TK.channel_transfer(tick, fb, vals, sent, I, F, u, held)
    for i in range(3):
        T_set[i, 3] = held[i]
        for j in range(3):
            T_set[i, j] = held[3 + 3 * i + j]
    for i in range(6):
        tw[i] = held[12 + i]
    return SK.load_setpoint(T_set, tw, tol, P)


@njit(cache=True)
def master_side6(tick, ry, sf, S, C, H, hand_b, tdpa, E, f_last, x_last, ffb, fg, srow):  # pragma: no cover
    """The wrench packet ``ry`` -> feedback and guidance on the master, TDPA, one master tick, records.

    ``f = sf ry[0:3] + sf ry[3:6]`` (feedback + guidance), torque ``sf ry[6:9]``; with TDPA the
    exact-work correction and the port's scale (``EnergyPort.correct_work``, ``.scale``); then
    ``Impedance6Dof.step`` (hand already packed). Writes the feedback and guidance parts of the felt
    force, each scaled by ``|F_applied| / |f|`` (saturation), into ``ffb`` and ``fg``, and the
    master's state ``S[:27]`` into ``srow``.
    """
    f_fb = sf * ry[0:3]
    f_g = sf * ry[3:6]
    t_g = sf * ry[6:9]
    f = f_fb + f_g
    if tdpa:
        x = S[TK.M_P:TK.M_P + 3].copy()
        if tick:
            TK.port_correct_work(E, np.dot(f_last, x - x_last))
        x_last[:] = x
        f = f * TK.port_scale(E, np.dot(f, S[TK.M_V:TK.M_V + 3].copy()), ry[9])
    TK.master6_tick(S, C, f, t_g, H, hand_b)
    f_last[:] = f
    nf2 = np.dot(f, f)
    fa = S[TK.M_F:TK.M_F + 3].copy()
    r = math.sqrt(np.dot(fa, fa) / nf2) if nf2 > 0.0 else 0.0
    for i in range(3):
        ffb[i] = r * f_fb[i]
        fg[i] = r * f_g[i]
    for i in range(TK.M_HF + 3):
        srow[i] = S[i]


@njit(cache=True)
def incoming6(tick, io, wg, Es, bb, bvals, bsent, bI, bF, bu, bheld, sf, S, C, H, hand_b, tdpa, E, f_last, x_last,
              ffb, fg, srow, pack, h_f, h_t, h_p, h_R, h_kr):  # pragma: no cover
    """The remote site's packet back over the channel, then :func:`master_side6` on what arrives.

    ``bb[0:9] = [contact force from the flange io[0:3], guidance wrench wg (6,)]``, ``bb[9]`` the
    slave port's input energy, ``Channel.transfer`` (uniforms refilled by the caller). With ``pack``
    the hand's vector ``H`` is written first from its force, torque, anchor position and rotation
    and rotational stiffness, as ``Impedance6Dof._pack_hand`` does (its coefficients ``C`` must be
    current: the caller repacks when the hand's gains change). Returns False, having done nothing,
    if a hand array has the wrong size (then pack it in Python and call again without ``pack``).
    """
    if pack and (h_f.size != 3 or h_t.size != 3 or h_p.size != 3 or h_R.shape[0] != 3 or h_R.shape[1] != 3):
        return False
    if pack:
        for i in range(3):
            H[TK.H_F + i] = h_f[i]
            H[TK.H_T + i] = h_t[i]
            H[TK.H_P + i] = h_p[i]
            for j in range(3):
                H[TK.H_R + 3 * i + j] = h_R[i, j]
        H[TK.H_KR] = h_kr
    for i in range(3):
        bb[i] = io[i]
    for i in range(6):
        bb[3 + i] = wg[i]
    bb[9] = Es[TK.E_IN]
    TK.channel_transfer(tick, bb, bvals, bsent, bI, bF, bu, bheld)
    master_side6(tick, bheld, sf, S, C, H, hand_b, tdpa, E, f_last, x_last, ffb, fg, srow)
    return True


@njit(cache=True)
def remote_reads(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, io, bf, bt, bxmat, bxpos, bw, bcom,
                 tip_xpos, tip_xmat, T_peg, env, ppeg, fenv, fft, qpos, qrow, rrow):  # pragma: no cover
    """The world's per-tick truth and loop signals after a step, and their records, in one call.

    ``T_peg`` (4, 4, identity on entry) = ``World.T_world_peg_true`` from the tip site's live views;
    ``io`` (18,) = ``World.read_loop_signals``; ``env`` (6,) = ``World.environment_wrench``; then the
    rows ``ppeg`` = tip position, ``fenv`` = ``env[0:3]``, ``fft`` = ``io[0:3]``, ``qrow`` = the joint
    positions ``qpos`` (MjData's live view) and ``rrow`` (3, 3) = the tip's rotation (for recordings).
    """
    for i in range(3):
        T_peg[i, 3] = tip_xpos[i]
        for j in range(3):
            T_peg[i, j] = tip_xmat[3 * i + j]
    SK.loop_signals(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, io)
    SK.support_to_wrench(bf, bt, bxmat, bxpos, bw, bcom, tip_xpos, env)
    for i in range(3):
        ppeg[i] = tip_xpos[i]
        fenv[i] = env[i]
        fft[i] = io[i]
        for j in range(3):
            rrow[i, j] = tip_xmat[3 * i + j]
    for i in range(qpos.size):
        qrow[i] = qpos[i]
