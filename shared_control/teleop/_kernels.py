"""Compiled (numba) kernels of the haptic loop: the 6-DoF master tick and the channel's ring buffer.

:class:`~shared_control.teleop.masters.Impedance6Dof` and :class:`~shared_control.teleop.channel.Channel`
keep their parameters and state in flat arrays (layouts below) and call these kernels, so the model
lives here once and the Python and dispatch overhead is paid once a tick. The maths is documented on
those classes; the rotation maps are :func:`shared_control.uncertainty.se3.so3_exp` on scalars
(:func:`rotvec_exp_into`) and its inverse :func:`shared_control.sim._kernels.rotation_log` (tested
against se3).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared_control.sim import _kernels as SK
from shared_control.sim._kernels import fma
from shared_control.teleop._axis import axis_step

# ---- 6-DoF master: state and parameter vector layout
M_P, M_V, M_R, M_W = 0, 3, 6, 15          # position (3), velocity (3), rotation (9, row-major), angular velocity (3)
M_F, M_T, M_HF = 18, 21, 24              # applied force, applied torque, hand force on the handle (3 each)
M_PM, M_RM = 27, 30                      # encoder readings: position (3), rotation (9)
M_FLAGS = 39                             # force saturated, torque saturated, at workspace limit, at angle limit
M_SHAPE, M_WS, M_ANG = 43, 44, 47        # workspace shape (0 box, 1 sphere, 2 cylinder), sizes (3), angle limits (3)
M_FMAX, M_TMAX, M_RES, M_RESR = 50, 51, 52, 53
M_SIZE = 54
# hand vector: force (3), torque (3), anchor position (3), anchor rotation (9), rotational stiffness
H_F, H_T, H_P, H_R, H_KR = 0, 3, 6, 9, 18
H_SIZE = 19
# coefficient vector: translational (pxx, pxv, pvx, pvv, gx, gv), rotational (same), hand stiffness
C_SIZE = 13

# ---- channel integer state layout
I_DELAY, I_PERIOD, I_JITTER, I_SIZE, I_BAD, I_UI, I_SENT, I_LOST, I_DELIV, I_HELD = range(10)
I_LEN = 10


# The 3x3 products below replace numba's ``@`` (a BLAS call and a fresh array, about 0.4-0.6 us each,
# seven a tick): they round as the BLAS kernels the ``@`` used to reach here (OpenBLAS 0.3.31,
# Haswell: dgemm an FMA chain over k = 0, 1, 2; dgemv fma(a2 x2, fma(a0 x0, a1 x1))), so the loop's
# results are unchanged bit for bit on this machine (checked against the previous code over 6000
# ticks), and no longer depend on which BLAS kernel a CPU selects.
@njit(cache=True)
def mat3_mul(A, B, out):  # pragma: no cover - compiled
    """``out = A @ B`` for 3x3 matrices (any layout; ``out`` must not alias ``A`` or ``B``)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = fma(A[i, 2], B[2, j], fma(A[i, 1], B[1, j], A[i, 0] * B[0, j]))


@njit(cache=True)
def mat3_vec(A, x, out):  # pragma: no cover - compiled
    """``out = A @ x`` for a 3x3 matrix and a 3-vector (``out`` must not alias ``x``)."""
    for i in range(3):
        out[i] = fma(A[i, 2], x[2], fma(A[i, 0], x[0], A[i, 1] * x[1]))


@njit(cache=True)
def rotvec_exp_into(x, y, z, out):  # pragma: no cover - compiled
    """``out = exp(hat([x, y, z]))`` (3, 3) in place, Rodrigues' formula on scalars (series below 1e-8 rad)."""
    t2 = x * x + y * y + z * z
    if t2 < 1e-16:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    out[0, 0] = 1.0 - b * (y * y + z * z)
    out[0, 1] = -a * z + b * x * y
    out[0, 2] = a * y + b * x * z
    out[1, 0] = a * z + b * x * y
    out[1, 1] = 1.0 - b * (x * x + z * z)
    out[1, 2] = -a * x + b * y * z
    out[2, 0] = -a * y + b * x * z
    out[2, 1] = a * x + b * y * z
    out[2, 2] = 1.0 - b * (x * x + y * y)


@njit(cache=True)
def master6_tick(S, C, f_cmd, t_cmd, H, hand_damping):  # pragma: no cover - compiled
    """One haptic tick of the 6-DoF master (see Impedance6Dof); updates ``S`` in place."""
    # saturation by norm, keeping the direction
    fn = math.sqrt(f_cmd[0] ** 2 + f_cmd[1] ** 2 + f_cmd[2] ** 2)
    tn = math.sqrt(t_cmd[0] ** 2 + t_cmd[1] ** 2 + t_cmd[2] ** 2)
    fs = S[M_FMAX] / fn if fn > S[M_FMAX] else 1.0
    ts = (S[M_TMAX] / tn if tn > 0.0 else 0.0) if tn > S[M_TMAX] else 1.0
    S[M_FLAGS] = 1.0 if fn > S[M_FMAX] else 0.0
    S[M_FLAGS + 1] = 1.0 if tn > S[M_TMAX] else 0.0
    k = C[12]
    for i in range(3):
        S[M_F + i] = f_cmd[i] * fs
        S[M_T + i] = t_cmd[i] * ts
    # translation, exact per axis (hand spring-damper in the plant)
    for i in range(3):
        u = S[M_F + i] + H[H_F + i] + k * H[H_P + i]
        x0, v0 = S[M_P + i], S[M_V + i]
        S[M_P + i] = C[0] * x0 + C[1] * v0 + C[4] * u
        S[M_V + i] = C[2] * x0 + C[3] * v0 + C[5] * u
    # workspace: inelastic stop
    hit = 0.0
    shape = int(S[M_SHAPE])
    if shape == 0:
        for i in range(3):
            lim = S[M_WS + i]
            x = S[M_P + i]
            if abs(x) > lim:
                hit = 1.0
                if S[M_V + i] * x > 0.0:
                    S[M_V + i] = 0.0
                S[M_P + i] = lim if x > 0 else -lim
    elif shape == 1:
        r = math.sqrt(S[M_P] ** 2 + S[M_P + 1] ** 2 + S[M_P + 2] ** 2)
        if r > S[M_WS]:
            hit = 1.0
            vn = 0.0
            for i in range(3):
                S[M_P + i] *= S[M_WS] / r
                vn += S[M_V + i] * S[M_P + i] / S[M_WS]
            if vn > 0.0:
                for i in range(3):
                    S[M_V + i] -= vn * S[M_P + i] / S[M_WS]
    else:
        rxy = math.sqrt(S[M_P] ** 2 + S[M_P + 1] ** 2)
        if rxy > S[M_WS]:
            hit = 1.0
            n0, n1 = S[M_P] / rxy, S[M_P + 1] / rxy
            S[M_P], S[M_P + 1] = n0 * S[M_WS], n1 * S[M_WS]
            vn = S[M_V] * n0 + S[M_V + 1] * n1
            if vn > 0.0:
                S[M_V] -= vn * n0
                S[M_V + 1] -= vn * n1
        hz = S[M_WS + 1]
        if abs(S[M_P + 2]) > hz:
            hit = 1.0
            if S[M_V + 2] * S[M_P + 2] > 0.0:
                S[M_V + 2] = 0.0
            S[M_P + 2] = hz if S[M_P + 2] > 0 else -hz
    S[M_FLAGS + 2] = hit
    for i in range(3):
        S[M_HF + i] = H[H_F + i] + k * (H[H_P + i] - S[M_P + i]) - hand_damping * S[M_V + i]
    # rotation: hand spring sampled, damping exact
    R = S[M_R:M_R + 9].reshape(3, 3)
    tau = np.empty(3)
    for i in range(3):
        tau[i] = S[M_T + i] + H[H_T + i]
    if H[H_KR] > 0.0:
        A = H[H_R:H_R + 9].reshape(3, 3)
        E = np.empty((3, 3))
        mat3_mul(A, R.T, E)
        phi = np.empty(3)
        SK.rotation_log(E, phi)
        for i in range(3):
            tau[i] += H[H_KR] * phi[i]
    d = np.empty(3)
    for i in range(3):
        w0 = S[M_W + i]
        d[i] = C[7] * w0 + C[10] * tau[i]
        S[M_W + i] = C[9] * w0 + C[11] * tau[i]
    Q = np.empty((3, 3))
    rotvec_exp_into(d[0], d[1], d[2], Q)
    Rn = np.empty((3, 3))
    mat3_mul(Q, R, Rn)
    phi = np.empty(3)
    SK.rotation_log(Rn, phi)
    over = False
    for i in range(3):
        lim = S[M_ANG + i]
        if abs(phi[i]) > lim:
            over = True
            if S[M_W + i] * phi[i] > 0.0:
                S[M_W + i] = 0.0
            phi[i] = lim if phi[i] > 0 else -lim
    if over:
        rotvec_exp_into(phi[0], phi[1], phi[2], Rn)
    S[M_FLAGS + 3] = 1.0 if over else 0.0
    for i in range(3):
        for j in range(3):
            S[M_R + 3 * i + j] = Rn[i, j]
    # encoders
    q, qr = S[M_RES], S[M_RESR]
    for i in range(3):
        S[M_PM + i] = np.round(S[M_P + i] / q) * q if q > 0.0 else S[M_P + i]
    if qr > 0.0:
        for i in range(3):
            phi[i] = np.round(phi[i] / qr) * qr
        Rq = np.empty((3, 3))
        rotvec_exp_into(phi[0], phi[1], phi[2], Rq)
        for i in range(3):
            for j in range(3):
                S[M_RM + 3 * i + j] = Rq[i, j]
    else:
        S[M_RM:M_RM + 9] = S[M_R:M_R + 9]


@njit(cache=True)
def joystick_step(pxx, pxv, pvx, pvv, gx, gv, x, v, force_command, h_force, h_anchor, h_stiffness, h_damping,
                  coulomb, max_force, lo, hi):  # pragma: no cover - compiled
    """One tick of :class:`~shared_control.teleop.masters.Joystick1Dof` (its ``step`` calls this; so do
    compiled loops): saturation, :func:`~shared_control.teleop._axis.axis_step` with the hand in the
    plant (coefficients of ``ExactAxis.coefficients(h_stiffness, damping + h_damping)``), the end stops.

    Returns ``(x, v, friction, force_applied, hand_force, saturated, at_limit)``.
    """
    f = force_command
    saturated = abs(f) > max_force
    if saturated:
        f = math.copysign(max_force, f)
    x, v, friction = axis_step(pxx, pxv, pvx, pvv, gx, gv, x, v, f + h_force, h_stiffness, h_anchor, coulomb)
    at_limit = False
    if x > hi:  # v = min(v, 0.0), v = max(v, 0.0) as Python's min and max pick (NaN kept)
        x, v, at_limit = hi, (0.0 if 0.0 < v else v), True
    elif x < lo:
        x, v, at_limit = lo, (0.0 if 0.0 > v else v), True
    hand = h_force + h_stiffness * (h_anchor - x) - h_damping * v
    return x, v, friction, f, hand, saturated, at_limit


@njit(cache=True)
def channel_push(tick, value, vals, sent, I, F, u):  # pragma: no cover - compiled
    """Offer a sample (see Channel.push). Draws from ``u`` (uniforms), index in ``I[I_UI]``."""
    if tick % I[I_PERIOD] != 0:
        return
    I[I_SENT] += 1
    if F[2] > 0.0:
        r = u[I[I_UI]]
        I[I_UI] += 1
        if I[I_BAD] == 1:
            if r < F[3]:
                I[I_BAD] = 0
        elif r < F[2]:
            I[I_BAD] = 1
    p_loss = F[1] if I[I_BAD] == 1 else F[0]
    if p_loss > 0.0:
        r = u[I[I_UI]]
        I[I_UI] += 1
        if r < p_loss:
            I[I_LOST] += 1
            return
    extra = 0
    if I[I_JITTER] > 0:
        extra = int(u[I[I_UI]] * (I[I_JITTER] + 1))
        I[I_UI] += 1
    slot = (tick + I[I_DELAY] + extra) % I[I_SIZE]
    if tick > sent[slot]:
        vals[slot, :] = value
        sent[slot] = tick


@njit(cache=True)
def channel_pull(tick, vals, sent, I, held):  # pragma: no cover - compiled
    """Deliver what arrives at ``tick`` into ``held`` if it is newer (see Channel.pull)."""
    slot = tick % I[I_SIZE]
    s = sent[slot]
    if s >= 0:
        if s > I[I_HELD]:
            held[:] = vals[slot, :]
            I[I_HELD] = s
            I[I_DELIV] += 1
        sent[slot] = -1


@njit(cache=True)
def channel_transfer(tick, value, vals, sent, I, F, u, held):  # pragma: no cover - compiled
    """Push this tick's sample and pull at the same tick: one direction of one loop tick."""
    channel_push(tick, value, vals, sent, I, F, u)
    channel_pull(tick, vals, sent, I, held)


# ---- passivity port (EnergyPort): state vector layout
E_TICK, E_IN, E_OUT, E_DISS, E_ACTIVE, E_LASTF, E_LASTW = range(7)
E_SIZE = 7


@njit(cache=True)
def port_scale(E, power, budget):  # pragma: no cover - compiled
    """Factor in [0, 1] for this tick's output given its power ``F . v`` and the budget (EnergyPort.scale)."""
    work = power * E[E_TICK]
    if work <= 0.0:
        E[E_IN] -= work
        E[E_ACTIVE] = 0.0
        E[E_LASTW] = work
        return 1.0
    allowed = budget - E[E_OUT]
    if work <= allowed:
        E[E_OUT] += work
        E[E_ACTIVE] = 0.0
        E[E_LASTW] = work
        return 1.0
    E[E_ACTIVE] = 1.0
    scale = max(allowed, 0.0) / work
    E[E_OUT] += work * scale
    E[E_DISS] += work * (1.0 - scale)
    E[E_LASTW] = work * scale
    return scale


@njit(cache=True)
def port_correct_work(E, work_true):  # pragma: no cover - compiled
    """Replace the last tick's predicted work by the exact one (EnergyPort.correct_work)."""
    w_pred = E[E_LASTW]
    if w_pred > 0.0:
        E[E_OUT] -= w_pred
    else:
        E[E_IN] += w_pred
    if work_true > 0.0:
        E[E_OUT] += work_true
    else:
        E[E_IN] -= work_true
    E[E_LASTW] = work_true


# ---- 6-DoF mapping (Mapping6): vector layout
A_PM0, A_RM0, A_PT0, A_RT0, A_RTM = 0, 3, 12, 21, 30
A_SP, A_SF, A_ST, A_ENG = 39, 40, 41, 42
A_PT, A_RT = 43, 46
A_SIZE = 55


@njit(cache=True)
def map6_setpoint(A, p_m, R_m, out):  # pragma: no cover - compiled
    """Slave setpoint (position ``out[0:3]``, rotation row-major ``out[3:12]``) for the master pose."""
    if A[A_ENG] > 0.0:
        Rtm = A[A_RTM:A_RTM + 9].reshape(3, 3)
        Rm0 = A[A_RM0:A_RM0 + 9].reshape(3, 3)
        Rt0 = A[A_RT0:A_RT0 + 9].reshape(3, 3)
        d = np.empty(3)
        for i in range(3):
            d[i] = p_m[i] - A[A_PM0 + i]
        dp = np.empty(3)
        mat3_vec(Rtm, d, dp)
        for i in range(3):
            A[A_PT + i] = A[A_PT0 + i] + A[A_SP] * dp[i]
        X = np.empty((3, 3))
        Y = np.empty((3, 3))
        Rt = np.empty((3, 3))
        mat3_mul(R_m, Rm0.T, X)  # Rt = (Rtm @ (R_m @ Rm0.T) @ Rtm.T) @ Rt0
        mat3_mul(Rtm, X, Y)
        mat3_mul(Y, Rtm.T, X)
        mat3_mul(X, Rt0, Rt)
        for i in range(3):
            for j in range(3):
                A[A_RT + 3 * i + j] = Rt[i, j]
    out[0:3] = A[A_PT:A_PT + 3]
    out[3:12] = A[A_RT:A_RT + 9]


@njit(cache=True)
def map6_wrench(A, f_task, t_task, f_out, t_out):  # pragma: no cover - compiled
    """Scaled force and torque in the master frame (zero while declutched)."""
    if A[A_ENG] <= 0.0:
        f_out[:] = 0.0
        t_out[:] = 0.0
        return
    Rtm = A[A_RTM:A_RTM + 9].reshape(3, 3)
    for i in range(3):
        f, t = 0.0, 0.0
        for j in range(3):
            f += Rtm[j, i] * f_task[j]
            t += Rtm[j, i] * t_task[j]
        f_out[i] = A[A_SF] * f
        t_out[i] = A[A_ST] * t


@njit(cache=True)
def remote6_send(S, A, E, fb):  # pragma: no cover - compiled
    """Master side, outgoing: encoder pose -> mapped setpoint and the port's input energy into ``fb`` (13,)."""
    map6_setpoint(A, S[M_PM:M_PM + 3], S[M_RM:M_RM + 9].reshape(3, 3), fb)
    fb[12] = E[E_IN]


@njit(cache=True)
def remote6_receive(S, C, H, hand_b, A, E, ry, tdpa, f_last, x_last):  # pragma: no cover - compiled
    """Master side, incoming: wrench -> scaled feedback, TDPA (exact-work books), master tick.

    ``ry`` = [force on the peg (3), slave port's input energy]; ``f_last`` (3,) and ``x_last`` (3,)
    keep the last force and position for the exact work. Returns nothing; the force is in ``f_last``.
    """
    f = np.empty(3)
    t = np.zeros(3)
    map6_wrench(A, ry[0:3], t, f, t)
    t[:] = 0.0
    if tdpa:
        w = 0.0
        for i in range(3):
            w += f_last[i] * (S[M_P + i] - x_last[i])
        port_correct_work(E, w)
        for i in range(3):
            x_last[i] = S[M_P + i]
        p = f[0] * S[M_V] + f[1] * S[M_V + 1] + f[2] * S[M_V + 2]
        sc = port_scale(E, p, ry[3])
        for i in range(3):
            f[i] *= sc
    f_last[:] = f
    master6_tick(S, C, f, t, H, hand_b)


@njit(cache=True)
def remote6_outgoing(S, A, E, fb, tick, vals, sent, I, F, u, held, T):  # pragma: no cover - compiled
    """Master side out, channel m->s, and the slave setpoint pose ``T`` (4, 4) from the packet held."""
    remote6_send(S, A, E, fb)
    channel_transfer(tick, fb, vals, sent, I, F, u, held)
    for i in range(3):
        T[i, 3] = held[i]
        for j in range(3):
            T[i, j] = held[3 + 3 * i + j]


@njit(cache=True)
def remote6_incoming(tick, bb, vals, sent, I, F, u, held, S, C, H, hand_b, A, E, tdpa, f_last, x_last):  # pragma: no cover
    """Channel s->m, then the master side in (feedback, TDPA, master tick)."""
    channel_transfer(tick, bb, vals, sent, I, F, u, held)
    remote6_receive(S, C, H, hand_b, A, E, held, tdpa, f_last, x_last)


@njit(cache=True)
def remote6_between(incoming, tick_in, bb, bvals, bsent, bI, bF, bu, bheld, S, C, H, hand_b, A, E, tdpa,
                    f_last, x_last, tick_out, fb, fvals, fsent, fI, fF, fu, fheld, T):  # pragma: no cover
    """Everything the 6-DoF loop does between two world steps, in one call: the wrench of tick
    ``tick_in`` back over the channel to the master (feedback, TDPA, master tick), then the master's
    new pose out over the channel as the setpoint ``T`` of tick ``tick_out``."""
    if incoming:
        remote6_incoming(tick_in, bb, bvals, bsent, bI, bF, bu, bheld, S, C, H, hand_b, A, E, tdpa, f_last, x_last)
    remote6_outgoing(S, A, E, fb, tick_out, fvals, fsent, fI, fF, fu, fheld, T)


# ---- the 6-DoF world loop's state in two arenas (:mod:`shared_control.teleop._arena`): the header of
# the int arena holds the offsets of every array in the float arena (R_*) and in the int arena (RI_*)
(R_IO, R_BB, R_BVALS, R_BF, R_BU, R_BHELD, R_S, R_C, R_H, R_A, R_EM, R_ES, R_FLAST, R_XLAST, R_FB, R_FVALS,
 R_FF, R_FU, R_FHELD, R_T) = range(20)
RI_BSENT, RI_BI, RI_FSENT, RI_FI = range(20, 24)
R_HEADER = 24
IO_LEN = 18  # the world's loop signals: contact wrench (6), commanded wrench (6), peg twist (6)


TICK_REFUSED, TICK_REFILL = 1, 2  # remote6_world_tick's flags: setpoint refused, a channel needs uniforms


@njit(cache=True)
def remote6_world_tick(Fa, Ia, sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, tol, tick, hand_b,
                       tdpa, block):  # pragma: no cover - compiled
    """The 6-DoF loop between world steps ``tick`` and ``tick + 1`` in one call (World.loop_kernel_args).

    The world's signals of ``tick`` (``World.read_loop_signals``), :func:`remote6_tick`, then the
    setpoint of ``tick + 1`` checked and loaded into the world (``World.set_setpoint``, zero twist).
    Returns flags: ``TICK_REFUSED`` (the setpoint was not loaded), ``TICK_REFILL`` (a channel has
    drawn more than ``block - 4`` of its uniforms: refill before the next tick, ``Channel._refill``).
    """
    io = Fa[Ia[R_IO]:Ia[R_IO] + IO_LEN]
    SK.loop_signals(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, io)
    remote6_tick(Fa, Ia, True, tick, hand_b, tdpa, tick + 1)
    flags = 0
    if not SK.load_setpoint(Fa[Ia[R_T]:Ia[R_T] + 16].reshape((4, 4)), np.zeros(6), tol, P):
        flags |= TICK_REFUSED
    if Ia[Ia[RI_BI] + I_UI] > block - 4 or Ia[Ia[RI_FI] + I_UI] > block - 4:
        flags |= TICK_REFILL
    return flags


@njit(cache=True)
def remote6_tick(Fa, Ia, incoming, tick_in, hand_b, tdpa, tick_out):  # pragma: no cover - compiled
    """:func:`remote6_between` on the arenas, after the slave port's books: two arrays to unbox, not 28.

    First, from the world's signals ``io`` (``World.read_loop_signals``), the wrench sent back
    ``bb = [contact force (3), slave port's input energy]`` with the slave port observing the power
    into the network ``max(-F_cmd . v_peg, 0)`` (TDPA only), exactly as ``EnergyPort.observe_input``.
    """
    io = Fa[Ia[R_IO]:Ia[R_IO] + IO_LEN]
    bb = Fa[Ia[R_BB]:Ia[R_BB] + 4]
    Es = Fa[Ia[R_ES]:Ia[R_ES] + E_SIZE]
    for i in range(3):
        bb[i] = io[i]
    if tdpa:
        p = -np.dot(io[6:9], io[12:15])  # the same BLAS dot as numpy's ``@`` (bit for bit)
        if p > 0.0:
            Es[E_IN] += p * Es[E_TICK]
        bb[3] = Es[E_IN]
    bI = Ia[Ia[RI_BI]:Ia[RI_BI] + I_LEN]
    fI = Ia[Ia[RI_FI]:Ia[RI_FI] + I_LEN]
    nb, nf = bI[I_SIZE], fI[I_SIZE]
    remote6_between(incoming, tick_in, bb,
                    Fa[Ia[R_BVALS]:Ia[R_BVALS] + 4 * nb].reshape((nb, 4)), Ia[Ia[RI_BSENT]:Ia[RI_BSENT] + nb], bI,
                    Fa[Ia[R_BF]:Ia[R_BF] + 4], Fa[Ia[R_BU]:Ia[R_BU + 1]], Fa[Ia[R_BHELD]:Ia[R_BHELD] + 4],
                    Fa[Ia[R_S]:Ia[R_S] + M_SIZE], Fa[Ia[R_C]:Ia[R_C] + C_SIZE], Fa[Ia[R_H]:Ia[R_H] + H_SIZE], hand_b,
                    Fa[Ia[R_A]:Ia[R_A] + A_SIZE], Fa[Ia[R_EM]:Ia[R_EM] + E_SIZE], tdpa,
                    Fa[Ia[R_FLAST]:Ia[R_FLAST] + 3], Fa[Ia[R_XLAST]:Ia[R_XLAST] + 3], tick_out,
                    Fa[Ia[R_FB]:Ia[R_FB] + 13], Fa[Ia[R_FVALS]:Ia[R_FVALS] + 13 * nf].reshape((nf, 13)),
                    Ia[Ia[RI_FSENT]:Ia[RI_FSENT] + nf], fI, Fa[Ia[R_FF]:Ia[R_FF] + 4], Fa[Ia[R_FU]:Ia[R_FU + 1]],
                    Fa[Ia[R_FHELD]:Ia[R_FHELD] + 13], Fa[Ia[R_T]:Ia[R_T] + 16].reshape((4, 4)))


@njit(cache=True)
def remote1_world_in(Fa, Ia, sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, tick, tdpa, axis, force_scale,
                     x, v):  # pragma: no cover - compiled
    """1-DoF loop after world step ``tick``: the world's signals, the slave port's books, channel s->m,
    the force along ``axis`` scaled (``Mapping1.force_to_master``) and the master port's TDPA with the
    exact work (``x``, ``v``: the joystick's position and velocity); returns the force to display [N]."""
    io = Fa[Ia[R_IO]:Ia[R_IO] + IO_LEN]
    SK.loop_signals(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, io)
    bb = Fa[Ia[R_BB]:Ia[R_BB] + 4]
    Es = Fa[Ia[R_ES]:Ia[R_ES] + E_SIZE]
    Em = Fa[Ia[R_EM]:Ia[R_EM] + E_SIZE]
    for i in range(3):
        bb[i] = io[i]
    if tdpa:
        p = -np.dot(io[6:9], io[12:15])
        if p > 0.0:
            Es[E_IN] += p * Es[E_TICK]
        bb[3] = Es[E_IN]
    nb = Ia[Ia[RI_BI] + I_SIZE]
    ry = Fa[Ia[R_BHELD]:Ia[R_BHELD] + 4]
    channel_transfer(tick, bb, Fa[Ia[R_BVALS]:Ia[R_BVALS] + 4 * nb].reshape((nb, 4)),
                     Ia[Ia[RI_BSENT]:Ia[RI_BSENT] + nb], Ia[Ia[RI_BI]:Ia[RI_BI] + I_LEN], Fa[Ia[R_BF]:Ia[R_BF] + 4],
                     Fa[Ia[R_BU]:Ia[R_BU + 1]], ry)
    f = force_scale * np.dot(axis, ry[0:3])
    if tdpa:
        f_last = Fa[Ia[R_FLAST]:Ia[R_FLAST] + 3]
        x_last = Fa[Ia[R_XLAST]:Ia[R_XLAST] + 3]
        if tick:
            port_correct_work(Em, f_last[0] * (x - x_last[0]))
        x_last[0] = x
        f *= port_scale(Em, f * v, ry[3])
    return f


@njit(cache=True)
def remote1_world_out(Fa, Ia, P, tol, tick, x_measured, p_ref, R_ref, axis, position_scale, x_master0,
                      block):  # pragma: no cover - compiled
    """1-DoF loop before world step ``tick``: the setpoint along ``axis`` (``Mapping1.setpoint``), channel
    m->s with the master port's input energy, the setpoint held checked and loaded into the world
    (``World.set_setpoint``, zero twist). Returns the flags of :func:`remote6_world_tick`."""
    fb = Fa[Ia[R_FB]:Ia[R_FB] + 13]
    d = position_scale * (x_measured - x_master0)
    for i in range(3):
        fb[i] = p_ref[i] + d * axis[i]
        for j in range(3):
            fb[3 + 3 * i + j] = R_ref[i, j]
    fb[12] = Fa[Ia[R_EM] + E_IN]
    nf = Ia[Ia[RI_FI] + I_SIZE]
    held = Fa[Ia[R_FHELD]:Ia[R_FHELD] + 13]
    channel_transfer(tick, fb, Fa[Ia[R_FVALS]:Ia[R_FVALS] + 13 * nf].reshape((nf, 13)),
                     Ia[Ia[RI_FSENT]:Ia[RI_FSENT] + nf], Ia[Ia[RI_FI]:Ia[RI_FI] + I_LEN], Fa[Ia[R_FF]:Ia[R_FF] + 4],
                     Fa[Ia[R_FU]:Ia[R_FU + 1]], held)
    T = Fa[Ia[R_T]:Ia[R_T] + 16].reshape((4, 4))
    for i in range(3):
        T[i, 3] = held[i]
        for j in range(3):
            T[i, j] = held[3 + 3 * i + j]
    flags = 0
    if not SK.load_setpoint(T, np.zeros(6), tol, P):
        flags |= TICK_REFUSED
    if Ia[Ia[RI_BI] + I_UI] > block - 4 or Ia[Ia[RI_FI] + I_UI] > block - 4:
        flags |= TICK_REFILL
    return flags
