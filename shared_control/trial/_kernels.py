"""Compiled (numba) 6-DoF and 1-DoF trial ticks (:mod:`shared_control.trial.loop`) and the layout of their state.

Numba unboxes every array argument of every call (~0.13 us apiece), so the loop's state lives in two
arenas (:func:`shared_control.teleop._arena.pack_arrays`): the float arena ``Fa`` holds the master's,
the mapping's, the energy ports', both channels' and the guidance field's vectors and the loop's own
buffers, in the order of the ``T_*`` slots; the int arena ``Ia`` holds the offsets of every slot in
its header, the channels' int vectors and the loop's int constants (``TI_*``). The objects' own
methods keep working on their views, so the compiled tick and the Python code see the same numbers.
:func:`tick6` does everything of one tick after ``World.step`` and ``Perception.tick``, and the
outgoing half of the next tick (its setpoint does not depend on the operator's hand).

The 1-DoF (joystick) tick :func:`tick1` and its outgoing half :func:`outgoing1` do the same on their
own arenas (``T1_*``, ``TI1_*``): the joystick's state is a slot there (``J_*``; the loop writes it
back into the ``Joystick1Dof`` afterwards), the guidance field's axial force and alignment (reference
and slave stiffness) are computed from its state, and a changed alignment stiffness is a flag
(``F_STIFF``) the caller passes on to ``World.set_stiffness``.

Each step does what the components' own methods do, in the same operations and order, so the
results are equal bit for bit: element-wise products and sums round as numpy's, dot products go
through ``np.dot`` (the same BLAS ``ddot`` as numpy's ``@``, as in
:func:`shared_control.teleop._kernels.remote6_tick`), and the master, mapping, channel, passivity,
setpoint and guidance steps are the kernels the components' own methods call (the joystick's is
:func:`shared_control.teleop._kernels.joystick_step`, which ``Joystick1Dof.step`` calls).
``tests/test_trial_loop.py`` checks both loops' signals against the components stepped by their methods.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared_control.guidance import _kernels as GK
from shared_control.sim import _kernels as SK
from shared_control.teleop import _kernels as TK

# ---- float arena slots: packet out (19), channel m->s, packet back (13), channel s->m, master, mapping,
# energy ports, setpoint (4x4) and twist, world reads (18), peg pose (4x4), environment wrench (6), TDPA
# work books (3 + 3), the observation (the master state's first N_OB), guidance state, read constants,
# float constants (K_*)
(T_FB, T_FVALS, T_FF, T_FU, T_FHELD, T_BB, T_BVALS, T_BF, T_BU, T_BHELD, T_S, T_C, T_H, T_A, T_EM, T_ES, T_TSET,
 T_TW, T_IO, T_TPEG, T_ENV, T_FLAST, T_XLAST, T_OB, T_G, T_Q, T_K) = range(27)
# ---- int arena slots: both channels' send ticks and state, int constants (KI_*)
TI_FSENT, TI_FI, TI_BSENT, TI_BI, TI_K = range(27, 32)
T_HEADER = 32
FB_LEN, BB_LEN = 19, 13  # the packets: [p (3), R (9), sp v (3), w (3), E_in]; [f (3), guidance (6), E_in, (3 unused)]
N_OB = TK.M_PM + 12  # the observation: the master state up to its encoder readings
K_SP, K_SF, K_ZHOLE, K_DHOLE, K_GOAL, K_TOL, K_BW, K_BCOM = 0, 1, 2, 5, 6, 7, 8, 11
K_SIZE = 14  # position and force scales, hole axis (3) and offset, depth goal, rotation tolerance, board weight, com
KI_TDPA, KI_BF, KI_BT, KI_BSITE, KI_BLOCK = range(5)
KI_SIZE = 5  # TDPA on, board force and torque sensor addresses, board sensor site, channel uniform block

# ---- columns of the per-tick row table (the master's state, then the loop's signals; scattered after)
ROW_S = 0  # the master state S[:M_HF + 3] after the tick
ROW_DEPTH, ROW_PPEG, ROW_FENV, ROW_FFT, ROW_FFB, ROW_FG, ROW_FGS, ROW_GS, ROW_EN, ROW_RPEG, ROW_QPOS = (
    27, 28, 31, 34, 37, 40, 43, 49, 55, 60, 69)

# ---- tick6's flags
F_SUCCESS = 1      # the depth goal reached
F_NONFINITE = 2    # a non-finite depth or master position (checked every check_every ticks)
F_REFUSED = 4      # the next tick's setpoint was refused (nothing loaded; World.set_setpoint says why)
F_WRENCH = 8       # the guidance refused the peg pose or twist (GuidanceField.wrench says why); tick stopped
F_REFILL_B = 16    # channel s->m used up its uniforms: refill before the next tick (Channel._refill)
F_OUT = 32         # channel m->s needs uniforms: the next tick's outgoing half was not done (refill, outgoing6)


@njit(cache=True)
def _f(Fa, Ia, slot, n):  # pragma: no cover - compiled
    """The ``n`` floats of slot ``slot`` (a view)."""
    return Fa[Ia[slot]:Ia[slot] + n]


@njit(cache=True)
def read_world(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, io, T_peg, env, bf, bt, bs, bw, bcom, zhole,
               dhole):  # pragma: no cover - compiled
    """The world's truth and loop signals after a step; returns the insertion depth.

    ``T_peg`` (4, 4) = ``World.T_world_peg_true`` (its last row left as it is), ``io`` (18,) =
    ``World.read_loop_signals``, ``env`` (6,) = ``World.environment_wrench`` from the board sensor at
    ``sd[bf:bf+3]``, ``sd[bt:bt+3]``, site ``bs``, weight ``bw`` and centre of mass ``bcom``; the depth is
    ``zhole . p_tip - dhole`` (the loop's form of ``World.insertion_depth_m``).
    """
    tip = int(Q[SK.Q_TIP])
    tip_xpos, tip_xmat = site_xpos[tip], site_xmat[tip]
    for i in range(3):
        T_peg[i, 3] = tip_xpos[i]
        for j in range(3):
            T_peg[i, j] = tip_xmat[3 * i + j]
    SK.loop_signals(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, io)
    SK.support_to_wrench(sd[bf:bf + 3], sd[bt:bt + 3], site_xmat[bs], site_xpos[bs], bw, bcom, tip_xpos, env)
    return np.dot(zhole, tip_xpos.copy()) - dhole


@njit(cache=True)
def observe_slave_port(io, Es):  # pragma: no cover - compiled
    """TDPA's slave port counts the power into the network ``-F_cmd . v_peg`` (``EnergyPort.observe_input``)."""
    p = -np.dot(io[6:9], io[12:15])
    if p > 0.0:
        Es[TK.E_IN] += p * Es[TK.E_TICK]


@njit(cache=True)
def record_common(row, c_depth, c_ppeg, c_fenv, c_fft, c_rpeg, c_fgs, c_gs, c_en, c_qpos, d, T_peg, env, io, G,
                  tdpa, Em, Es, qpos):  # pragma: no cover - compiled
    """The columns both loops record: depth, tip position and rotation (from ``T_peg``), environment
    and F/T forces, the guidance wrench and scale diagonal (from the field's state ``G``), the TDPA
    books (master port in, out, dissipated, slave port in, master controller active) and the joints."""
    row[c_depth] = d
    for i in range(3):
        row[c_ppeg + i] = T_peg[i, 3]
        row[c_fenv + i] = env[i]
        row[c_fft + i] = io[i]
        for j in range(3):
            row[c_rpeg + 3 * i + j] = T_peg[i, j]
    for i in range(6):
        row[c_fgs + i] = G[GK.G_OUT + 12 + i]
        row[c_gs + i] = G[GK.G_S + 7 * i]
    if tdpa:
        row[c_en], row[c_en + 1], row[c_en + 2] = Em[TK.E_IN], Em[TK.E_OUT], Em[TK.E_DISS]
        row[c_en + 3], row[c_en + 4] = Es[TK.E_IN], Em[TK.E_ACTIVE]
    for i in range(qpos.size):
        row[c_qpos + i] = qpos[i]


@njit(cache=True)
def outgoing6(tick, Fa, Ia, P):  # pragma: no cover - compiled
    """The outgoing half of tick ``tick``: master pose -> mapped setpoint packet -> channel m->s -> setpoint.

    ``fb = [p_task (3), R_task (9), sp v_m (3), w_m (3), port energy in]`` (``Mapping6.setpoint`` of the
    observation), ``Channel.transfer`` (uniforms refilled by the caller), then the setpoint ``T_set``
    (4, 4) and twist from the packet held, checked and loaded as ``World.set_setpoint`` does (``P`` the
    controller's vector); False if the world refused it (nothing loaded).
    """
    ob = _f(Fa, Ia, T_OB, N_OB)
    fb = _f(Fa, Ia, T_FB, FB_LEN)
    K = _f(Fa, Ia, T_K, K_SIZE)
    sp = K[K_SP]
    TK.map6_setpoint(_f(Fa, Ia, T_A, TK.A_SIZE), ob[TK.M_PM:TK.M_PM + 3], ob[TK.M_RM:TK.M_RM + 9].reshape((3, 3)), fb)
    for i in range(3):
        fb[12 + i] = sp * ob[TK.M_V + i]
        fb[15 + i] = ob[TK.M_W + i]
    fb[18] = Fa[Ia[T_EM] + TK.E_IN]
    fI = Ia[Ia[TI_FI]:Ia[TI_FI] + TK.I_LEN]
    nf = fI[TK.I_SIZE]
    held = _f(Fa, Ia, T_FHELD, FB_LEN)
    TK.channel_transfer(tick, fb, _f(Fa, Ia, T_FVALS, nf * FB_LEN).reshape((nf, FB_LEN)),
                        Ia[Ia[TI_FSENT]:Ia[TI_FSENT] + nf], fI, _f(Fa, Ia, T_FF, 4), Fa[Ia[T_FU]:Ia[T_FU + 1]], held)
    T_set = _f(Fa, Ia, T_TSET, 16).reshape((4, 4))
    tw = _f(Fa, Ia, T_TW, 6)
    for i in range(3):
        T_set[i, 3] = held[i]
        for j in range(3):
            T_set[i, j] = held[3 + 3 * i + j]
    for i in range(6):
        tw[i] = held[12 + i]
    return SK.load_setpoint(T_set, tw, K[K_TOL], P)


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
def tick6(tick, Fa, Ia, sd, site_xpos, site_xmat, xipos, cvel, subtree_com, qpos, P, rows, check, pack, h_f, h_t,
          h_p, h_R, h_kr, hand_b):  # pragma: no cover - compiled
    """Tick ``tick`` after the world's step: truth, guidance, the packet back, the master, records; then
    the outgoing half of tick ``tick + 1``. Returns the ``F_*`` flags (0: go on).

    1. The world's reads: the peg tip ``T_peg`` (``World.T_world_peg_true``), ``io``
       (``World.read_loop_signals``), the environment wrench (``World.environment_wrench``) and the
       insertion depth ``z_hole . p_tip - d_hole`` (``World.insertion_depth_m``).
    2. The guidance field's tick on its state (:func:`shared_control.guidance._kernels.tick`, after
       the caller gave it this tick's estimate with ``GuidanceField.take``).
    3. With TDPA the slave port observes the power into the network ``-F_cmd . v_peg``
       (``EnergyPort.observe_input``); the packet ``[contact force io[0:3], guidance wrench, slave
       port's input energy]`` over channel s->m; with ``pack`` the hand's vector written from its
       force, torque, anchor and rotational stiffness (``Impedance6Dof._pack_hand``; its coefficients
       must be current); :func:`master_side6` on what arrives.
    4. Row ``tick`` of ``rows``: the master's state, depth, tip position and rotation, environment and
       F/T forces, feedback and guidance parts of the felt force, the guidance wrench and scale
       diagonal, the TDPA books, the joint positions. On ticks that are multiples of ``check`` the
       depth and the master's position must be finite.
    5. The observation for tick ``tick + 1`` (the master state's first ``N_OB``) and
       :func:`outgoing6` of tick ``tick + 1`` (unless channel m->s must be refilled first: ``F_OUT``).
    """
    Kf = _f(Fa, Ia, T_K, K_SIZE)
    Ki = Ia[Ia[TI_K]:Ia[TI_K] + KI_SIZE]
    tdpa = Ki[KI_TDPA] != 0
    io = _f(Fa, Ia, T_IO, SK.IO_SIZE)
    T_peg = _f(Fa, Ia, T_TPEG, 16).reshape((4, 4))
    env = _f(Fa, Ia, T_ENV, 6)
    d = read_world(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, _f(Fa, Ia, T_Q, SK.Q_SIZE), io, T_peg, env,
                   Ki[KI_BF], Ki[KI_BT], Ki[KI_BSITE], Kf[K_BW:K_BW + 3], Kf[K_BCOM:K_BCOM + 3],
                   Kf[K_ZHOLE:K_ZHOLE + 3], Kf[K_DHOLE])
    # ---- guidance
    G = _f(Fa, Ia, T_G, GK.G_SIZE)
    if not GK.tick(G, T_peg, io[12:18], Kf[K_TOL]):
        return F_WRENCH
    wg = G[GK.G_OUT + 12:GK.G_OUT + 18]
    # ---- the packet back, the master
    Es = _f(Fa, Ia, T_ES, TK.E_SIZE)
    Em = _f(Fa, Ia, T_EM, TK.E_SIZE)
    if tdpa:
        observe_slave_port(io, Es)
    H = _f(Fa, Ia, T_H, TK.H_SIZE)
    if pack:
        for i in range(3):
            H[TK.H_F + i] = h_f[i]
            H[TK.H_T + i] = h_t[i]
            H[TK.H_P + i] = h_p[i]
            for j in range(3):
                H[TK.H_R + 3 * i + j] = h_R[i, j]
        H[TK.H_KR] = h_kr
    bb = _f(Fa, Ia, T_BB, BB_LEN)
    for i in range(3):
        bb[i] = io[i]
    for i in range(6):
        bb[3 + i] = wg[i]
    bb[9] = Es[TK.E_IN]
    bI = Ia[Ia[TI_BI]:Ia[TI_BI] + TK.I_LEN]
    nb = bI[TK.I_SIZE]
    held = _f(Fa, Ia, T_BHELD, BB_LEN)
    TK.channel_transfer(tick, bb, _f(Fa, Ia, T_BVALS, nb * BB_LEN).reshape((nb, BB_LEN)),
                        Ia[Ia[TI_BSENT]:Ia[TI_BSENT] + nb], bI, _f(Fa, Ia, T_BF, 4), Fa[Ia[T_BU]:Ia[T_BU + 1]], held)
    S = _f(Fa, Ia, T_S, TK.M_SIZE)
    row = rows[tick]
    master_side6(tick, held, Kf[K_SF], S, _f(Fa, Ia, T_C, TK.C_SIZE), H, hand_b, tdpa, Em, _f(Fa, Ia, T_FLAST, 3),
                 _f(Fa, Ia, T_XLAST, 3), row[ROW_FFB:ROW_FFB + 3], row[ROW_FG:ROW_FG + 3], row[ROW_S:ROW_S + TK.M_HF + 3])
    # ---- records
    record_common(row, ROW_DEPTH, ROW_PPEG, ROW_FENV, ROW_FFT, ROW_RPEG, ROW_FGS, ROW_GS, ROW_EN, ROW_QPOS, d, T_peg, env,
                  io, G, tdpa, Em, Es, qpos)
    flags = 0
    if tick % check == 0:
        if not (math.isfinite(d) and math.isfinite(S[TK.M_P]) and math.isfinite(S[TK.M_P + 1])
                and math.isfinite(S[TK.M_P + 2])):
            flags |= F_NONFINITE
    if d >= Kf[K_GOAL]:
        flags |= F_SUCCESS
    block = Ki[KI_BLOCK]
    if bI[TK.I_UI] > block - 4:
        flags |= F_REFILL_B
    # ---- the outgoing half of the next tick
    ob = _f(Fa, Ia, T_OB, N_OB)
    for i in range(N_OB):
        ob[i] = S[i]
    if Ia[Ia[TI_FI] + TK.I_UI] > block - 4:
        return flags | F_OUT
    if not outgoing6(tick + 1, Fa, Ia, P):
        flags |= F_REFUSED
    return flags


# =============================================================================================== 1-DoF
# ---- float arena slots of the 1-DoF tick: packet out (3), channel m->s, packet back (13), channel s->m,
# energy ports, setpoint (4x4) and twist, world reads (18), peg pose (4x4), environment wrench (6), the
# alignment reference (4x4), the joystick (J_*), the observation (3), the alignment stiffness and the one
# set in the world (6 + 6), the TDPA work books [f_last, x_last], guidance state, read constants, float
# constants (K1_*)
(T1_FB, T1_FVALS, T1_FF, T1_FU, T1_FHELD, T1_BB, T1_BVALS, T1_BF, T1_BU, T1_BHELD, T1_EM, T1_ES, T1_TSET, T1_TW,
 T1_IO, T1_TPEG, T1_ENV, T1_TREF, T1_J, T1_OB, T1_KAL, T1_KSET, T1_LAST, T1_G, T1_Q, T1_K) = range(26)
# ---- int arena slots: both channels' send ticks and state, int constants (KI1_*)
TI1_FSENT, TI1_FI, TI1_BSENT, TI1_BI, TI1_K = range(26, 31)
T1_HEADER = 31
FB1_LEN, BB1_LEN = 3, 13  # the packets: [x_m measured, v_m, E_in]; [f (3), axial guidance, guidance (5), E_in, axis (3)]
# the joystick (Joystick1Dof's attributes, written back after the loop): position, velocity, friction, applied
# force, hand force, saturated, at limit; then the axis coefficients of the hand in use (6)
J_X, J_V, J_FRIC, J_F, J_HF, J_SAT, J_LIM, J_C = range(8)
J_SIZE = 14
N_OB1 = 3  # the observation: x_m (encoder), v_m, force applied
K1_SP, K1_SF, K1_X0, K1_ZHOLE, K1_DHOLE, K1_GOAL, K1_TOL, K1_BW, K1_BCOM, K1_PSTART, K1_TSTART = (
    0, 1, 2, 3, 6, 7, 8, 9, 12, 15, 18)
K1_KAX, K1_FLOOR, K1_KNOM, K1_GLIM, K1_COUL, K1_FMAX, K1_LO, K1_HI, K1_ENC = 34, 35, 41, 47, 48, 49, 50, 51, 52
K1_SIZE = 53  # scales, joystick start, hole axis and offset, depth goal, rotation tolerance, board weight and com,
# start position and pose, axial stiffness, alignment floor, nominal stiffness, guidance force limit, joystick
# Coulomb level, force limit, range, encoder
KI1_TDPA, KI1_BF, KI1_BT, KI1_BSITE, KI1_BLOCK, KI1_GUIDED = range(6)
KI1_SIZE = 6

# ---- columns of the 1-DoF row table (scattered after the loop)
(ROW1_DEPTH, ROW1_PPEG, ROW1_FENV, ROW1_FFT, ROW1_FELT, ROW1_FFB, ROW1_FG, ROW1_FGS, ROW1_AXIS, ROW1_FHAND,
 ROW1_VM, ROW1_PM, ROW1_GS, ROW1_STIFF, ROW1_EN, ROW1_RPEG, ROW1_QPOS) = (
    0, 1, 4, 7, 10, 13, 16, 19, 25, 28, 29, 30, 31, 37, 43, 48, 57)

# ---- tick1's flags beyond tick6's
F_STIFF = 64       # the alignment stiffness changed on a tenth tick: World.set_stiffness(k_align) before the next step


@njit(cache=True)
def outgoing1(tick, Fa, Ia, P):  # pragma: no cover - compiled
    """The outgoing half of 1-DoF tick ``tick``: joystick reading -> channel m->s -> setpoint on the reference axis.

    ``fb = [x_m measured, v_m, master port's input energy]``, ``Channel.transfer`` (uniforms refilled
    by the caller), then with ``z`` the reference's z axis the setpoint ``p_ref + ds z``, ``ds = z . (p_start
    - p_ref) + sp (x_held - x0)`` (the joystick's start ``x0`` is the start's depth along the axis), the
    reference's rotation, twist ``[(sp v_held) z, 0]``, checked and loaded as ``World.set_setpoint`` does
    (``P`` the controller's vector); False if the world refused it (nothing loaded).
    """
    ob = _f(Fa, Ia, T1_OB, N_OB1)
    fb = _f(Fa, Ia, T1_FB, FB1_LEN)
    K = _f(Fa, Ia, T1_K, K1_SIZE)
    fb[0], fb[1], fb[2] = ob[0], ob[1], Fa[Ia[T1_EM] + TK.E_IN]
    fI = Ia[Ia[TI1_FI]:Ia[TI1_FI] + TK.I_LEN]
    nf = fI[TK.I_SIZE]
    rx = _f(Fa, Ia, T1_FHELD, FB1_LEN)
    TK.channel_transfer(tick, fb, _f(Fa, Ia, T1_FVALS, nf * FB1_LEN).reshape((nf, FB1_LEN)),
                        Ia[Ia[TI1_FSENT]:Ia[TI1_FSENT] + nf], fI, _f(Fa, Ia, T1_FF, 4), Fa[Ia[T1_FU]:Ia[T1_FU + 1]], rx)
    T_ref = _f(Fa, Ia, T1_TREF, 16).reshape((4, 4))
    T_set = _f(Fa, Ia, T1_TSET, 16).reshape((4, 4))
    tw = _f(Fa, Ia, T1_TW, 6)
    sp = K[K1_SP]
    z = np.empty(3)
    dp = np.empty(3)
    for i in range(3):
        z[i] = T_ref[i, 2]
        dp[i] = K[K1_PSTART + i] - T_ref[i, 3]
    ds = np.dot(z, dp) + sp * (rx[0] - K[K1_X0])
    vs = sp * rx[1]
    for i in range(3):
        for j in range(3):
            T_set[i, j] = T_ref[i, j]
        T_set[i, 3] = T_ref[i, 3] + ds * z[i]
        tw[i] = vs * z[i]
        tw[3 + i] = 0.0
    return SK.load_setpoint(T_set, tw, K[K1_TOL], P)


@njit(cache=True)
def tick1(tick, Fa, Ia, sd, site_xpos, site_xmat, xipos, cvel, subtree_com, qpos, P, rows, check, h_force, h_anchor,
          h_stiffness, h_damping):  # pragma: no cover - compiled
    """1-DoF tick ``tick`` after the world's step: truth, guidance and alignment, the packet back, the
    joystick, records; then the outgoing half of tick ``tick + 1``. Returns the ``F_*`` flags (0: go on).

    1. The world's reads as in :func:`tick6`: ``T_peg``, ``io``, the environment wrench, the depth.
    2. The guidance field's tick (:func:`shared_control.guidance._kernels.tick`, after the caller gave it
       this tick's estimate with ``GuidanceField.take``); the axial force ``clip(w_hole[2], +-f_max)``
       (``GuidanceField.axial_force``). When guided, ``GuidanceField.alignment``: the stiffness
       ``max(diag S o k_nom, floor)`` with z the axial stiffness, the reference the field's ``T_ref``
       once it has one (else the start pose); on ticks that are multiples of 10, ``F_STIFF`` if that
       stiffness differs from the one last set (then recorded as set; the caller sets it in the world).
    3. With TDPA the slave port's books; the packet ``[io[0:3], axial force, guidance wrench [1:6], slave
       port's input energy, reference z axis]`` over channel s->m.
    4. The master side: ``f = sf z . f_back + sf f_axial``, with TDPA the exact-work correction and the
       port's scale, then ``Joystick1Dof.step`` (:func:`shared_control.teleop._kernels.joystick_step`)
       with the hand ``(h_force, h_anchor, h_stiffness, h_damping)`` and the coefficients in ``J[J_C:]``.
    5. Row ``tick`` of ``rows`` (``ROW1_*``): depth, tip position and rotation, environment and F/T
       forces, felt force and its feedback and guidance parts along the axis (scaled by ``F_applied / f``),
       guidance wrench and scale diagonal, axis, hand force, joystick velocity and position, the slave's
       stiffness in use, TDPA books, joint positions. On ticks that are multiples of ``check``,
       ``depth + x`` must be finite.
    6. The observation for tick ``tick + 1`` and :func:`outgoing1` of tick ``tick + 1`` (unless channel
       m->s must be refilled first: ``F_OUT``).
    """
    Kf = _f(Fa, Ia, T1_K, K1_SIZE)
    Ki = Ia[Ia[TI1_K]:Ia[TI1_K] + KI1_SIZE]
    tdpa = Ki[KI1_TDPA] != 0
    io = _f(Fa, Ia, T1_IO, SK.IO_SIZE)
    T_peg = _f(Fa, Ia, T1_TPEG, 16).reshape((4, 4))
    env = _f(Fa, Ia, T1_ENV, 6)
    d = read_world(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, _f(Fa, Ia, T1_Q, SK.Q_SIZE), io, T_peg, env,
                   Ki[KI1_BF], Ki[KI1_BT], Ki[KI1_BSITE], Kf[K1_BW:K1_BW + 3], Kf[K1_BCOM:K1_BCOM + 3],
                   Kf[K1_ZHOLE:K1_ZHOLE + 3], Kf[K1_DHOLE])
    # ---- guidance, the axial force, the alignment
    G = _f(Fa, Ia, T1_G, GK.G_SIZE)
    if not GK.tick(G, T_peg, io[12:18], Kf[K1_TOL]):
        return F_WRENCH
    wg = G[GK.G_OUT + 12:GK.G_OUT + 18]
    lim = Kf[K1_GLIM]
    g_ax = G[GK.G_OUT + 8]  # w_hole[2]; max(-lim, min(lim, f)) as Python picks
    g_ax = g_ax if g_ax < lim else lim
    g_ax = g_ax if g_ax > -lim else -lim
    flags = 0
    T_ref = _f(Fa, Ia, T1_TREF, 16).reshape((4, 4))
    Sg = G[GK.G_S:GK.G_S + 36]
    if Ki[KI1_GUIDED] != 0:
        ka = _f(Fa, Ia, T1_KAL, 6)
        for i in range(6):
            a = Sg[7 * i] * Kf[K1_KNOM + i]
            b = Kf[K1_FLOOR + i]
            ka[i] = a if (a >= b or a != a) else b  # np.maximum (NaN kept)
        ka[2] = Kf[K1_KAX]
        src = G[GK.G_TREF:GK.G_TREF + 16] if G[GK.G_HAS_REF] != 0.0 else Kf[K1_TSTART:K1_TSTART + 16]
        for i in range(4):
            for j in range(4):
                T_ref[i, j] = src[4 * i + j]
        if tick % 10 == 0:
            ks = _f(Fa, Ia, T1_KSET, 6)
            changed = False
            for i in range(6):
                if ka[i] != ks[i]:
                    changed = True
            if changed:
                for i in range(6):
                    ks[i] = ka[i]
                flags |= F_STIFF
    # ---- the packet back
    Es = _f(Fa, Ia, T1_ES, TK.E_SIZE)
    Em = _f(Fa, Ia, T1_EM, TK.E_SIZE)
    if tdpa:
        observe_slave_port(io, Es)
    bb = _f(Fa, Ia, T1_BB, BB1_LEN)
    for i in range(3):
        bb[i] = io[i]
        bb[10 + i] = T_ref[i, 2]
    for i in range(6):
        bb[3 + i] = wg[i]
    bb[3] = g_ax
    bb[9] = Es[TK.E_IN]
    bI = Ia[Ia[TI1_BI]:Ia[TI1_BI] + TK.I_LEN]
    nb = bI[TK.I_SIZE]
    ry = _f(Fa, Ia, T1_BHELD, BB1_LEN)
    TK.channel_transfer(tick, bb, _f(Fa, Ia, T1_BVALS, nb * BB1_LEN).reshape((nb, BB1_LEN)),
                        Ia[Ia[TI1_BSENT]:Ia[TI1_BSENT] + nb], bI, _f(Fa, Ia, T1_BF, 4), Fa[Ia[T1_BU]:Ia[T1_BU + 1]], ry)
    # ---- the master side
    sf = Kf[K1_SF]
    za = ry[10:13]
    f_fb = sf * np.dot(za, ry[0:3])
    f_g = sf * ry[3]
    f = f_fb + f_g
    J = _f(Fa, Ia, T1_J, J_SIZE)
    last = _f(Fa, Ia, T1_LAST, 2)
    if tdpa:
        x = J[J_X]
        if tick:
            TK.port_correct_work(Em, last[0] * (x - last[1]))
        last[1] = x
        f *= TK.port_scale(Em, f * J[J_V], ry[9])
    C = J[J_C:J_C + 6]
    x, v, fric, fa, hf, sat, at_lim = TK.joystick_step(C[0], C[1], C[2], C[3], C[4], C[5], J[J_X], J[J_V], f, h_force,
                                                       h_anchor, h_stiffness, h_damping, Kf[K1_COUL], Kf[K1_FMAX],
                                                       Kf[K1_LO], Kf[K1_HI])
    J[J_X], J[J_V], J[J_FRIC], J[J_F], J[J_HF] = x, v, fric, fa, hf
    J[J_SAT] = 1.0 if sat else 0.0
    J[J_LIM] = 1.0 if at_lim else 0.0
    last[0] = f
    f0 = f_fb + f_g
    r = fa / f0 if f0 != 0.0 else 0.0
    # ---- records
    row = rows[tick]
    record_common(row, ROW1_DEPTH, ROW1_PPEG, ROW1_FENV, ROW1_FFT, ROW1_RPEG, ROW1_FGS, ROW1_GS, ROW1_EN, ROW1_QPOS, d,
                  T_peg, env, io, G, tdpa, Em, Es, qpos)
    for i in range(3):
        row[ROW1_FELT + i] = fa * za[i]
        row[ROW1_FFB + i] = (r * f_fb) * za[i]
        row[ROW1_FG + i] = (r * f_g) * za[i]
        row[ROW1_AXIS + i] = za[i]
    row[ROW1_FHAND], row[ROW1_VM], row[ROW1_PM] = hf, v, x
    for i in range(6):
        row[ROW1_STIFF + i] = P[SK.P_KCUR + i]
    if tick % check == 0 and not math.isfinite(d + x):
        flags |= F_NONFINITE
    if d >= Kf[K1_GOAL]:
        flags |= F_SUCCESS
    block = Ki[KI1_BLOCK]
    if bI[TK.I_UI] > block - 4:
        flags |= F_REFILL_B
    # ---- the outgoing half of the next tick: the joystick as Joystick1Dof.position_measured reads it
    ob = _f(Fa, Ia, T1_OB, N_OB1)
    q = Kf[K1_ENC]
    ob[0] = np.rint(x / q) * q if q > 0.0 else x
    ob[1], ob[2] = v, fa
    if Ia[Ia[TI1_FI] + TK.I_UI] > block - 4:
        return flags | F_OUT
    if not outgoing1(tick + 1, Fa, Ia, P):
        flags |= F_REFUSED
    return flags


# ---- the lengths the kernels assume for each slot (checked by check_layout when the arenas are built: numba
# does not check bounds, so a slot of another length would be read or written past its end)
def _layout6():
    sizes = {T_FB: FB_LEN, T_FF: 4, T_FHELD: FB_LEN, T_BB: BB_LEN, T_BF: 4, T_BHELD: BB_LEN, T_S: TK.M_SIZE,
             T_C: TK.C_SIZE, T_H: TK.H_SIZE, T_A: TK.A_SIZE, T_EM: TK.E_SIZE, T_ES: TK.E_SIZE, T_TSET: 16, T_TW: 6,
             T_IO: SK.IO_SIZE, T_TPEG: 16, T_ENV: 6, T_FLAST: 3, T_XLAST: 3, T_OB: N_OB, T_G: GK.G_SIZE,
             T_Q: SK.Q_SIZE, T_K: K_SIZE}
    rings = ((T_FVALS, T_FU, TI_FSENT, TI_FI, FB_LEN), (T_BVALS, T_BU, TI_BSENT, TI_BI, BB_LEN))
    return sizes, rings, {TI_K: KI_SIZE}, T_K + 1, KI_BLOCK


def _layout1():
    sizes = {T1_FB: FB1_LEN, T1_FF: 4, T1_FHELD: FB1_LEN, T1_BB: BB1_LEN, T1_BF: 4, T1_BHELD: BB1_LEN,
             T1_EM: TK.E_SIZE, T1_ES: TK.E_SIZE, T1_TSET: 16, T1_TW: 6, T1_IO: SK.IO_SIZE, T1_TPEG: 16, T1_ENV: 6,
             T1_TREF: 16, T1_J: J_SIZE, T1_OB: N_OB1, T1_KAL: 6, T1_KSET: 6, T1_LAST: 2, T1_G: GK.G_SIZE,
             T1_Q: SK.Q_SIZE, T1_K: K1_SIZE}
    rings = ((T1_FVALS, T1_FU, TI1_FSENT, TI1_FI, FB1_LEN), (T1_BVALS, T1_BU, TI1_BSENT, TI1_BI, BB1_LEN))
    return sizes, rings, {TI1_K: KI1_SIZE}, T1_K + 1, KI1_BLOCK


def check_layout(Fa, Ia, one_dof: bool) -> None:
    """Raise ``SharedControlError`` unless every slot of the arenas has the length its kernels assume:
    the fixed ones, each channel's ring (``size x packet`` values, ``size`` send ticks, ``I_LEN`` state)
    and its uniforms (the channel's block)."""
    from shared_control.errors import SharedControlError

    sizes, rings, int_sizes, n_float, ki_block = _layout1() if one_dof else _layout6()
    (k_slot,) = int_sizes
    n_int = 2 * len(rings) + len(int_sizes)  # int slots: each ring's send ticks and state, then the constants

    def f_len(r):
        return (Ia[r + 1] if r + 1 < n_float else Fa.size) - Ia[r]

    def i_len(r):
        return (Ia[r + 1] if r + 1 < n_float + n_int else Ia.size) - Ia[r]

    bad = [f"float slot {r}: {f_len(r)} values, the kernels assume {n}" for r, n in sizes.items() if f_len(r) != n]
    ki = int_sizes.copy()
    for vals, u, sent, state, width in rings:
        ki[state] = TK.I_LEN
        if i_len(state) == TK.I_LEN:
            size = int(Ia[Ia[state] + TK.I_SIZE])
            ki[sent] = size
            if f_len(vals) != size * width:
                bad.append(f"float slot {vals}: {f_len(vals)} values, the kernels assume {size} x {width}")
    for r, n in ki.items():
        if i_len(r) != n:
            bad.append(f"int slot {r}: {i_len(r)} values, the kernels assume {n}")
    if not bad:
        block = int(Ia[Ia[k_slot] + ki_block])
        bad = [f"float slot {u}: {f_len(u)} uniforms, the channel's block is {block}"
               for _, u, _, _, _ in rings if f_len(u) != block]
    if bad:
        raise SharedControlError("the trial's arenas do not match the compiled tick's layout: " + "; ".join(bad))
