"""One tick of the trial's 1 kHz loop, compiled: the 6-DoF master's (:func:`tick6`) and the joystick's (:func:`tick1`).

Python (:meth:`shared_control.trial.loop.TrialLoop._ticks`) calls the operator's ``act`` on the
ticks its decisions are due, runs ``World.step``, ``Perception.tick`` (when something is due) and
hands a new estimate to the guidance; then one call of :func:`tick6` does the rest of the tick, in
the order of the data flow::

    world reads -> F/T sensors (wrist, taskboard) -> guidance -> slave port's books -> packet back over
    channel s->m -> master side (the operator's hand, feedback + guidance, TDPA, master step) -> signal
    row -> its video frame (:func:`video`) -> the operator's compiled step on the master's state when
    its decisions are not due -> next tick's outgoing half (master pose -> mapping -> packet over
    channel m->s -> slave setpoint)

The video, the operator's step and the outgoing half of tick ``k + 1`` are done at the end of tick
``k``: they read the master's state and the world after step ``k``, as they would at the start of
tick ``k + 1``, and not the next step. Both loops are one body (:func:`_loop`); the master's side
(:func:`master_side6`, :func:`joystick_side1`) and the slave's alignment (1-DoF) are each loop's own.
Every block's state is a field of one loop record (:data:`LOOP6`, :data:`LOOP1`); each step is a call
by name on the block's record, the block's own compiled step (the methods of its Python class call
the same one). The signals go into the row
``rows[k]`` by field name (:data:`shared_control.trial.signals.ROW`). On the ticks where Python has
nothing to do, :func:`run6` (:func:`run1`) does the world's step and :func:`tick6` (:func:`tick1`)
tick after tick in one call, until a tick's flags ask for Python or the loop's bound.

Packets (float vectors; a channel carries any vector):

- 6-DoF out, :data:`FWD6` (19 + 6): the mapped setpoint ``p_task`` (3), ``R_task`` (9, row-major), the
  master's twist mapped to the task frame, ``s_p R_tm v_m`` (3) and ``R_tm w_m`` (3), as the
  setpoint's twist, the master port's input energy [J].
- 1-DoF out, :data:`FWD1` (3 + 2): the joystick's encoder reading [m], its velocity [m/s], the master
  port's input energy [J].
- back, :data:`BACK` (30): the wrist F/T sensor's reading of the contact force (3) [N], the guidance
  wrench at the tip (6) [N, Nm] (1-DoF: its axial force in place of ``f_x``), the slave port's input
  energy [J], the alignment reference's z axis (3) (1-DoF), the wrist sensor's contact torque about
  the tip (3) [Nm]; then the architecture's (zero for position-force): the tip's position (3) [m] and
  velocity (3) [m/s], the wave going back (3), the contact model ``[n (3), w, alpha]``.
- the architecture's part of the packets out: 6-DoF (25) the wave ``u`` (3) and the hand's force in the
  task frame over ``s_f`` (3) after the 19 above; 1-DoF (5) the same two along the axis.

The architecture (:mod:`shared_control.teleop.architectures`, record ``arch``) acts at the packets'
seams: :func:`arch_feedback6` / :func:`arch_feedback1` make the master's force, :func:`outgoing6` /
:func:`outgoing1` the packet's architecture fields and :func:`arch_slave6` / :func:`arch_slave1` the
slave's setpoint; position-force keeps the original path.

The feedback is the sensors' reading (:mod:`shared_control.sensing.ft_sensor`), never the truth: the
wrist sensor's force and torque go back to the master, the taskboard sensor's reading is recorded
for the metrics; the truth stays in the reads and the signals.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared_control import checks
from shared_control.guidance import _kernels as GK
from shared_control.operator import _kernels as OK
from shared_control.sensing import ft_sensor as FS
from shared_control.sim import _kernels as SK
from shared_control.teleop import _kernels as TK
from shared_control.teleop import architectures as AR
from shared_control.uncertainty import _kernels as UK

f8, i8 = np.float64, np.int64

# ---- the packets' fields (module docstring): offsets and lengths
FWD6_P, FWD6_R, FWD6_V, FWD6_W, FWD6_E = 0, 3, 12, 15, 18    # p (3), R (9), v (3), w (3), E_in
FWD6_U, FWD6_FH, FWD6 = 19, 22, 25                            # the architecture's: wave u (3), hand force (3)
FWD1_X, FWD1_V, FWD1_E, FWD1_U, FWD1_FH, FWD1 = 0, 1, 2, 3, 4, 5  # x, v, E_in, wave u, hand force
BACK_F, BACK_G, BACK_E, BACK_AXIS, BACK_T = 0, 3, 9, 10, 13   # f (3), guidance (6), E_in, axis (3), t (3)
BACK_XS, BACK_VS, BACK_WS, BACK_M, BACK = 16, 19, 22, 25, 30  # the architecture's: tip p, v, wave w, model (5)
#: The 1-DoF alignment's stiffness is handed to the world every this many ticks (10 ms).
ALIGN_EVERY = 10

#: The world's reads after a step: the peg tip's pose, the wrist F/T wrench (weight removed, world,
#: about the tip), the commanded wrench, the tip's twist, the environment wrench (taskboard sensor),
#: the insertion depth [m], the commanded wrench's power on the peg ``cmd . twist`` [W].
READS = np.dtype([("T_peg", f8, (4, 4)), ("ft", f8, 6), ("cmd", f8, 6), ("twist", f8, 6), ("env", f8, 6),
                  ("depth", f8), ("power", f8)])

#: What the tick needs of the world and the scenario, constant over the trial: the hole's axis and
#: offset (depth = z . p_tip - d), the depth goal, the rotation tolerance of pose checks, the taskboard
#: sensor (force and torque addresses, site, weight, centre of mass), the scales, the passivity control
#: (``tdpa``: 0 none, :data:`PC_TDPA`, :data:`PC_TDPN`), the index
#: of a channel's uniforms past which it must be refilled (its block less the 3 a packet may draw,
#: and one to spare), the finite-state check's period in ticks.
CONSTS = np.dtype([
    ("z_hole", f8, 3), ("d_hole", f8), ("goal", f8), ("tol", f8), ("board_force", i8), ("board_torque", i8),
    ("board_site", i8), ("board_weight", f8, 3), ("board_com", f8, 3), ("sp", f8), ("sf", f8), ("tdpa", i8),
    ("refill_at", i8), ("check_every", i8), ("T_hole", f8, (4, 4)),
])

#: ``CONSTS.tdpa``: the master port's controller only (force-only TDPA), or the two-port network (TDPN:
#: the master port's controller and the slave port's on the setpoint, :class:`~shared_control.teleop.passivity.SlavePort6`).
PC_TDPA, PC_TDPN = 1, 2

#: The slave's setpoint as the world loads it: pose (4, 4) and twist (6,), world frame.
SETPOINT = np.dtype([("T", f8, (4, 4)), ("twist", f8, 6)])

#: The fields both loops have: the channels and their ports, the guidance, the wrist and taskboard F/T
#: sensors, the world's reads, the setpoint, the packet back, the constants, the architecture, the video
#: channel, its frame (``vb``) and the operator's screen (``obs_T``, ``obs_seen``, ``obs_ins``).
_LOOP = [
    ("fwd", TK.CHANNEL), ("bwd", TK.CHANNEL), ("port_m", TK.PORT), ("port_s", TK.PORT), ("guidance", GK.GUIDANCE),
    ("wrist", FS.FT_SENSOR), ("board", FS.FT_SENSOR), ("reads", READS), ("setpoint", SETPOINT), ("back", f8, BACK),
    ("c", CONSTS), ("arch", AR.ARCH), ("video", TK.CHANNEL), ("vb", f8, 17), ("obs_T", f8, (4, 4)), ("obs_seen", f8),
    ("obs_ins", f8),
]

#: The 6-DoF loop: :data:`_LOOP`, the master and the mapping, the packet out, the master side's TDPA books
#: (last force and torque, position and rotation, for the exact work), the TDPN's slave port and the
#: setpoint packet it passes on (``sp_u``), the architecture's (``pkt``). The operator's observation
#: is the master's own record (its encoders, twist and motor wrench), read in place.
LOOP6 = np.dtype(_LOOP + [
    ("master", TK.MASTER6), ("mapping", TK.MAP6), ("out", f8, FWD6), ("f_last", f8, 3), ("x_last", f8, 3),
    ("t_last", f8, 3), ("R_last", f8, (3, 3)), ("pc_s", TK.SLAVE6), ("sp_u", f8, FWD6), ("pkt", f8, FWD6),
])

#: The 1-DoF loop: :data:`_LOOP`, the joystick, the packet out, the TDPA books, the alignment (the
#: reference pose whose z axis is the joystick's axis, the stiffness wanted and the one last set in the
#: world), the joystick's start, the start pose, the axial stiffness, the alignment floor, the nominal
#: guidance stiffness and force limit, whether guidance is on. The operator's observation is the
#: joystick's own record (its encoder's reading, velocity and motor force), read in place.
LOOP1 = np.dtype(_LOOP + [
    ("joystick", TK.JOYSTICK), ("out", f8, FWD1), ("f_last", f8), ("x_last", f8), ("T_ref", f8, (4, 4)),
    ("k_align", f8, 6), ("k_set", f8, 6), ("x0", f8), ("T_start", f8, (4, 4)), ("k_axial", f8), ("floor", f8, 6),
    ("k_nom", f8, 6), ("f_guid_max", f8), ("guided", i8),
])

# ---- the tick's flags (0: go on)
F_SUCCESS = 1      # the depth goal reached
F_NONFINITE = 2    # a non-finite depth or master position (checked every c.check_every ticks)
F_REFUSED = 4      # the next tick's setpoint was refused (nothing loaded; World.set_setpoint says why)
F_WRENCH = 8       # the guidance refused the peg pose or twist (GuidanceField.wrench says why); tick stopped
F_REFILL_B = 16    # channel s->m used up its uniforms: refill before the next tick (Channel.refill)
F_OUT = 32         # channel m->s needs uniforms: the next tick's outgoing half was not done (refill, outgoing)
F_STIFF = 64       # 1-DoF: the alignment stiffness changed: World.set_stiffness(k_align) before the next step
F_REFILL_S = 128   # an F/T sensor used up its noise: refill before the next tick (FTSensor.refill)
F_ACT = 256        # the operator's decisions are due at the next tick: its act runs before the next step
F_REFILL_V = 512   # the video channel used up its uniforms: refill before the next tick (Channel.refill)


# ------------------------------------------------------------------------------------------ steps
@njit(cache=True)
def read_world(st, world, sens):  # pragma: no cover - compiled
    """The world's truth and loop signals after a step into the reads ``st.reads``: the tip pose
    (``World.T_world_peg_true``), ``World.read_loop_signals``, ``World.environment_wrench`` from the
    taskboard sensor, the depth ``z_hole . p_tip - d_hole`` (``World.insertion_depth_m``); then the F/T
    sensors read that truth (``FTSensor.step``, ``sens`` their noise blocks): the wrist sensor the
    contact wrench ``reads.ft``, the taskboard sensor the environment wrench ``reads.env``; the
    commanded wrench's power on the peg ``cmd . twist`` (``[f, t] . [v, w]``) [W]."""
    r, c = st.reads, st.c
    sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, _ = world
    p_tip = site_xpos[int(Q[SK.Q_TIP])]
    tip_pose(site_xpos, site_xmat, Q, r.T_peg)
    SK.loop_signals(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, r.ft, r.cmd, r.twist)
    bf, bt, bs = c.board_force, c.board_torque, c.board_site
    SK.support_to_wrench(sd[bf:bf + 3], sd[bt:bt + 3], site_xmat[bs], site_xpos[bs], c.board_weight, c.board_com,
                         p_tip, r.env)
    r.depth = np.sum(c.z_hole * p_tip) - c.d_hole
    r.power = np.sum(r.cmd * r.twist)
    FS.ft_sense(st.wrist, r.ft, sens[0])
    FS.ft_sense(st.board, r.env, sens[1])


@njit(cache=True)
def slave_side6(st, held):  # pragma: no cover - compiled
    """The TDPN's slave port on the received packet ``held`` (:data:`FWD6`): the setpoint the slave loads
    (``SlavePort6.step`` on the wrist sensor's reading and the master port's input energy carried in the
    packet), its twist scaled by the same factor, into ``st.sp_u``; the port's books mirrored into
    ``st.port_s`` (so the packet back carries its input energy). Returns ``st.sp_u``."""
    u, e, y = st.sp_u, st.pc_s, st.wrist.out
    u[:] = held
    a = TK.slave6_step(e, held[FWD6_P:FWD6_P + 3], held[FWD6_R:FWD6_R + 9].reshape((3, 3)), y[0:3], y[3:6], held[FWD6_E])
    u[FWD6_P:FWD6_P + 3], u[FWD6_R:FWD6_R + 9] = e.p_u, e.R_u.ravel()
    u[FWD6_V:FWD6_V + 6] *= a
    ps = st.port_s
    ps.E_in, ps.E_out, ps.dissipated, ps.active, ps.returned = e.E_in, e.E_out, e.dissipated, e.active, e.returned
    ps.give = e.give
    return u[:]  # a view of the field as an array like the channel's ``held``


@njit(cache=True)
def send_back(k, st, bwd, axis):  # pragma: no cover - compiled
    """The packet back ``[F/T force, guidance wrench, slave port's E_in, axis, F/T torque]`` (:data:`BACK`)
    over channel s->m, the wrist sensor's reading; when ``axis`` (1-DoF) is given, the axial guidance
    ``clip(w_hole[2], +-f_max)`` (``GuidanceField.axial_force``, ``f_max`` the loop's ``f_guid_max``)
    replaces ``f_x`` of the guidance wrench."""
    b, y, r = st.back, st.wrist.out, st.reads
    b[BACK_F:BACK_F + 3], b[BACK_T:BACK_T + 3], b[BACK_G:BACK_G + 6] = y[:3], y[3:6], st.guidance.w_world
    b[BACK_E] = TK.port_sent(st.port_s)  # the slave port's input energy (TDPN: with its exchange)
    if st.arch.kind != AR.PF:  # the architecture's fields: the tip's position and velocity, wave, model
        b[BACK_XS:BACK_XS + 3], b[BACK_VS:BACK_VS + 3], b[BACK_WS:BACK_WS + 3] = r.T_peg[:3, 3], r.twist[:3], st.arch.w_s
        AR.slave_model(st.arch, r.T_peg[:3, 3], y[:3], b[BACK_M:BACK_M + 5])
    if axis is not None:  # min before max: a NaN force gives f_max
        lim = st.f_guid_max
        b[BACK_G], b[BACK_AXIS:BACK_AXIS + 3] = max(-lim, min(lim, st.guidance.w_hole[2])), axis
    ring, send_ticks, u, held = bwd
    TK.channel_transfer(st.bwd, ring, send_ticks, u, k, b, held)
    return held


@njit(cache=True)
def record_common(row, st, qpos):  # pragma: no cover - compiled
    """The signals both loops record: depth, tip pose, the true environment and wrist wrenches and the
    sensors' readings of them (and whether a true force left a sensor's force range), the commanded wrench's power on the peg,
    the guidance wrench and scale diagonal, the TDPA books, the joints."""
    r, g = st.reads, st.guidance
    row.depth_m, row.p_peg[:], row.R_peg[:, :] = r.depth, r.T_peg[:3, 3], r.T_peg[:3, :3]
    row.f_env[:], row.t_env[:], row.f_ft[:], row.t_ft[:] = r.env[:3], r.env[3:], r.ft[:3], r.ft[3:]
    row.f_guid_slave[:], row.gain_scale[:] = g.w_world, np.diag(g.S)
    row.w_ft_sensed[:], row.w_env_sensed[:] = st.wrist.out, st.board.out
    row.ft_force_over[0], row.ft_force_over[1] = st.wrist.force_over, st.board.force_over
    row.slave_power = r.power
    if st.c.tdpa:
        pm, ps = st.port_m, st.port_s
        row.energy[0], row.energy[1], row.energy[2] = pm.E_in, pm.E_out, pm.dissipated
        row.energy[3], row.energy[4] = ps.E_in, pm.active
        row.energy_slave[0], row.energy_slave[1], row.energy_slave[2] = ps.E_out, ps.dissipated, ps.active
    row.qpos[:] = qpos


@njit(cache=True)
def end_flags(k, st, finite):  # pragma: no cover - compiled
    """The flags every tick ends with: ``F_REFILL_B`` when channel s->m has fewer than 4 uniforms left,
    ``F_REFILL_S`` when an F/T sensor used its block of noise, ``F_NONFINITE`` on a check tick (every
    ``c.check_every``) whose depth or master position (``finite`` False) is not finite, ``F_SUCCESS``
    at the depth goal."""
    c = st.c
    fl = F_REFILL_B if st.bwd.ui > c.refill_at else 0
    fl |= F_REFILL_S if FS.ft_needs_refill(st.wrist) or FS.ft_needs_refill(st.board) else 0
    fl |= F_NONFINITE if k % c.check_every == 0 and not (math.isfinite(st.reads.depth) and finite) else 0
    return fl | (F_SUCCESS if st.reads.depth >= c.goal else 0)


@njit(cache=True)
def tip_pose(site_xpos, site_xmat, Q, T):  # pragma: no cover - compiled
    """The peg tip's pose in the world (``World.T_world_peg_true``) into ``T`` (4, 4), from MjData's
    ``site_xpos``, ``site_xmat`` and the tip's site in ``Q`` (``World.loop_kernel_args``)."""
    tip = int(Q[SK.Q_TIP])
    T[:3, 3], T[:3, :3], T[3, :3], T[3, 3] = site_xpos[tip], site_xmat[tip].reshape((3, 3)), 0.0, 1.0


@njit(cache=True)
def video(k, loop_st, vid, world):  # pragma: no cover - compiled
    """The video channel at tick ``k`` (its record ``video`` in the loop record, ``loop_st`` (1,)
    :data:`LOOP6` or :data:`LOOP1`; its arrays ``vid``): on its send ticks
    a frame of the true peg-hole pose ``T_peg_hole = T_world_peg^-1 T_world_hole`` (16 values,
    row-major) and 1.0 when the peg is inserted to the goal (the depth ``z_hole . p_tip - d_hole``),
    else 0.0 (``Channel.push``); then what arrives (``Channel.pull``) is the operator's screen,
    ``obs_T``, ``obs_ins``, and ``obs_seen`` once a frame has arrived. Returns ``F_REFILL_V`` when
    the channel must be refilled before its next frame."""
    ring, send_ticks, u, held = vid
    st = loop_st[0]
    c, ch, vb = st.c, st.video, st.vb
    if k % ch.period == 0:
        T = np.empty((4, 4))
        tip_pose(world[1], world[2], world[7], T)
        X = c.T_hole[:3].copy()  # [R_h, p_h - p]: T_peg_hole's rows are R^T X
        X[:, 3] -= T[:3, 3]
        vb[:12] = (np.outer(T[0, :3], X[0]) + np.outer(T[1, :3], X[1]) + np.outer(T[2, :3], X[2])).ravel()
        vb[12], vb[13], vb[14], vb[15] = 0.0, 0.0, 0.0, 1.0
        vb[16] = 1.0 if np.sum(c.z_hole * T[:3, 3]) - c.d_hole >= c.goal else 0.0
        TK.channel_push(ch, ring, send_ticks, u, k, vb)
    TK.channel_pull(ch, ring, send_ticks, k, held)
    st.obs_T[:, :] = held[:16].reshape((4, 4))
    st.obs_ins = 1.0 if held[16] > 0.5 else 0.0
    st.obs_seen = 1.0 if ch.held_tick >= 0 else 0.0
    return F_REFILL_V if ch.ui > c.refill_at else 0


@njit(cache=True)
def take_estimate(k, loop_st, T_est, cov, valid, bias, world, rows, T_est_rows, T_peg_rows, marks):  # pragma: no cover
    """An estimator output at tick ``k`` (after ``World.step``), either loop: the scenario's bias applied,
    ``T_peg_hole_est exp(hat(b))`` (``bias`` (4, 4), or (0, 4) for none), the peg tip's pose now
    (``World.T_world_peg_true``), both kept for the held rows (``T_est_rows``, ``T_peg_rows`` (n, 4, 4),
    ``marks`` (n,) bool), row ``k``'s covariance ``cov`` (6, 6) and validity, then taken by the guidance
    anchored at that pose (:func:`shared_control.guidance._kernels.take`); ``loop_st`` (1,) :data:`LOOP6`
    or :data:`LOOP1`, ``world`` the world's arrays as :func:`tick6` takes them. Returns its
    status (0: taken; ``TAKE_TARGET_LEFT``: the target for ``GuidanceField.take_target``; otherwise
    ``GuidanceField.take_arrays`` raises with the reason)."""
    st = loop_st[0]
    T_peg, T = T_peg_rows[k], T_est_rows[k]
    tip_pose(world[1], world[2], world[7], T_peg)
    if bias.shape[0] == 4:
        UK.mat_mul(T_est, bias, T)
    else:
        T[:, :] = T_est
    row = rows[k]
    row.cov[:, :], row.est_valid = cov, 1.0 if valid else 0.0
    marks[k] = True
    return GK.take(st.guidance, T_peg, T, cov, valid, st.c.tol, checks.PSD_RTOL, checks.SYMMETRY_RTOL)


# ------------------------------------------------------------------------------------------ 6-DoF
@njit(cache=True)
def outgoing6(k, st, fwd, P):  # pragma: no cover - compiled
    """The outgoing half of tick ``k``: master encoders -> mapping -> packet (:data:`FWD6`) over channel
    m->s -> the slave setpoint (the architecture's, :func:`arch_slave6`; the TDPN slave port's,
    :func:`slave_side6`), checked and loaded into the world as ``World.set_setpoint`` does (``P`` the
    controller's record); False if refused (nothing loaded).

    The setpoint's twist is the mapping's derivative, ``[s_p R_tm v_m, R_tm w_m]`` (task frame; zero
    while declutched, when the setpoint is frozen); the architecture's fields of the packet the wave
    ``u`` the master side made and the hand's force in the task frame scaled to the slave,
    ``R_tm f_hand / s_f``."""
    m, o, a, c = st.master, st.out, st.mapping, st.c
    TK.map6_setpoint(a, m.p_meas, m.R_meas)
    o[FWD6_P:FWD6_P + 3], o[FWD6_R:FWD6_R + 9], o[FWD6_V:FWD6_V + 6] = a.p_t, a.R_t.ravel(), 0.0
    if a.engaged > 0.0:
        UK.mat3_vec(a.R_tm, m.v, o[FWD6_V:FWD6_V + 3])
        UK.mat3_vec(a.R_tm, m.w, o[FWD6_W:FWD6_W + 3])
        o[FWD6_V:FWD6_V + 3] *= c.sp
    o[FWD6_E] = TK.port_sent(st.port_m)
    if st.arch.kind != AR.PF:
        o[FWD6_U:FWD6_U + 3] = st.arch.u_m
        UK.mat3_vec(a.R_tm, m.f_hand, o[FWD6_FH:FWD6_FH + 3])
        o[FWD6_FH:FWD6_FH + 3] /= c.sf
    ring, send_ticks, u, held = fwd
    TK.channel_transfer(st.fwd, ring, send_ticks, u, k, o, held)
    if st.arch.kind != AR.PF:
        held = arch_slave6(st, held)
    elif c.tdpa == PC_TDPN:  # the slave port's controller on the setpoint
        held = slave_side6(st, held)
    sp = st.setpoint
    sp.T[:3, 3], sp.T[:3, :3] = held[FWD6_P:FWD6_P + 3], held[FWD6_R:FWD6_R + 9].reshape((3, 3))
    sp.twist[:] = held[FWD6_V:FWD6_V + 6]  # v then w
    return SK.load_setpoint(sp.T, sp.twist, c.tol, P)


@njit(cache=True)
def arch_slave6(st, held):  # pragma: no cover - compiled
    """The packet ``held`` with its setpoint's translation and velocity replaced by the architecture's
    (:func:`shared_control.teleop.architectures.slave_setpoint`), in the scratch ``st.pkt``."""
    q = st.pkt
    q[:] = held
    AR.slave_setpoint(st.arch, held[FWD6_P:FWD6_P + 3], held[FWD6_V:FWD6_V + 3], held[FWD6_U:FWD6_U + 3],
                      held[FWD6_FH:FWD6_FH + 3], st.wrist.out[:3], q[FWD6_P:FWD6_P + 3], q[FWD6_V:FWD6_V + 3])
    return q[:]  # a view of the field as an array like the channel's ``held``


@njit(cache=True)
def master_side6(k, st, op, held, row):  # pragma: no cover - compiled
    """The packet back on the master, with the operator's hand (``op``'s ``hf``, ``ht``, ``anchor``,
    ``R_int``, ``arm_kr``, :func:`shared_control.teleop._kernels.master6_set_hand`): the force
    ``f = s_f (f_back + f_guid)`` and the torque
    ``t = s_t t_back + s_f t_guid`` (``s_t`` the mapping's torque scale); with TDPA the exact work of the
    last tick's wrench over the displacement and the rotation ``log(R R_last^T)`` it made
    (``EnergyPort.correct_work``) and this tick's scale of the whole wrench from its power
    ``f . v + t . w`` (``EnergyPort.scale``), with the TDPN the scale on the exact work of the scaled wrench
    over the master's next step (``EnergyPort.scale_exact``, ``master6_work_terms``), both within the slave
    port's input energy the packet carries; the master's step (which saturates force and torque).
    Then the master's signals into ``row``: the feedback as the link carried it and the feedback,
    guidance force and torque as rendered (their parts ``f_fb``, ``f_g``, ``t_fb``, ``t_g`` before TDPA
    and saturation times :func:`rendered_share`), the pose and twist, the felt wrench, the hand's force,
    the TDPN's drift. Returns whether the master's position is finite."""
    m, sf, s_t = st.master, st.c.sf, st.mapping.st
    TK.master6_set_hand(m, op.hf, op.ht, op.anchor, op.R_int, op.arm_kr)  # the operator's hand
    f_fb = sf * held[BACK_F:BACK_F + 3] if st.arch.kind == AR.PF else arch_feedback6(st, held)
    f_g, t_fb, t_g = sf * held[BACK_G:BACK_G + 3], s_t * held[BACK_T:BACK_T + 3], sf * held[BACK_G + 3:BACK_G + 6]
    f, t = f_fb + f_g, t_fb + t_g
    if st.c.tdpa:
        if k:  # the last tick's wrench over the displacement and rotation it made (none before tick 0)
            E, phi = np.empty((3, 3)), np.empty(3)
            UK.mat3_mul(m.R, st.R_last.T, E)
            SK.rotation_log(E, phi)
            TK.port_correct_work(st.port_m, np.sum(np.concatenate((st.f_last * (m.p - st.x_last), st.t_last * phi))))
        st.x_last[:], st.R_last[:, :] = m.p, m.R
        if st.c.tdpa == PC_TDPN:  # the exact work of the scaled wrench over the master's next step
            f -= TK.port_harvest(st.port_m, held[BACK_E]) * m.v  # the tank's refill, a damping (0 when full)
            a, bq = TK.master6_work_terms(m, f, t)
            s = TK.port_scale_exact(st.port_m, a, bq, TK.port_budget(st.port_m, held[BACK_E]))
            TK.port_give_back(st.port_m, held[BACK_E])
        else:
            s = TK.port_scale_exact(st.port_m, np.sum(f * m.v + t * m.w) * st.port_m.tick, 0.0, held[BACK_E])
        f *= s
        t *= s
    TK.master6_step(m, f, t)
    st.f_last[:], st.t_last[:] = f, t
    r, rt = rendered_share(m.f, f_fb + f_g), rendered_share(m.t, t_fb + t_g)  # TDPA's and saturation's share
    row.f_fb_link[:], row.f_fb[:], row.f_guid[:], row.t_fb[:], row.t_guid[:] = f_fb, r * f_fb, r * f_g, rt * t_fb, rt * t_g
    row.p_master[:], row.v_master[:], row.w_master[:] = m.p, m.v, m.w
    row.f_felt[:], row.t_felt[:], row.f_hand[:] = m.f, m.t, m.f_hand
    SK.rotation_log(m.R, row.r_master)
    if st.c.tdpa == PC_TDPN:
        row.drift[:3], row.drift[3:] = st.pc_s.drift, st.pc_s.drift_rot
    return math.isfinite(m.p[0]) and math.isfinite(m.p[1]) and math.isfinite(m.p[2])


@njit(cache=True)
def arch_feedback6(st, held):  # pragma: no cover - compiled
    """The architecture's force on the master ``f_fb = s_f R_tm^T F`` (3,), a new array, ``F`` from
    :func:`shared_control.teleop.architectures.master_force` at the master's mapped pose ``mapping.p_t``
    and velocity ``s_p R_tm v_m``."""
    m, a = st.master, st.mapping
    v, F, f_fb = np.empty(3), np.empty(3), np.empty(3)
    UK.mat3_vec(a.R_tm, m.v, v)
    v *= st.c.sp
    AR.master_force(st.arch, a.p_t, v, held, BACK_F, BACK_XS, BACK_VS, BACK_WS, BACK_M, F)
    UK.mat3_vec(a.R_tm.T, F, f_fb)
    f_fb *= st.c.sf
    return f_fb


@njit(cache=True)
def rendered_share(applied, wanted):  # pragma: no cover - compiled
    """``|applied| / |wanted|`` (0 if nothing was wanted): the factor TDPA and saturation left of a vector (3,)."""
    w2 = SK._dot3(wanted, wanted)
    return math.sqrt(SK._dot3(applied, applied) / w2) if w2 > 0.0 else 0.0


# ------------------------------------------------------------------------------------------ 1-DoF
@njit(cache=True)
def outgoing1(k, st, fwd, P):  # pragma: no cover - compiled
    """The outgoing half of 1-DoF tick ``k``: the joystick's reading -> packet (:data:`FWD1`) over channel
    m->s -> the setpoint on the reference's axis, loaded into the world; False if refused.

    With ``z`` the reference's z axis: ``p = p_ref + (z . (p_start - p_ref) + s_p (x_held - x0)) z``
    (the joystick's start ``x0`` is the start's depth along the axis), the reference's rotation, the
    twist ``[(s_p v_held) z, 0]``.
    """
    o, j = st.out, st.joystick
    o[FWD1_X], o[FWD1_V], o[FWD1_E] = TK.quantize(j.x, j.encoder), j.v, st.port_m.E_in
    a = st.arch
    if a.kind != AR.PF:
        o[FWD1_U], o[FWD1_FH] = a.u1, j.f_hand / st.c.sf
    ring, send_ticks, u, held = fwd
    TK.channel_transfer(st.fwd, ring, send_ticks, u, k, o, held)
    T_ref, T, tw, sp = st.T_ref, st.setpoint.T, st.setpoint.twist, st.c.sp
    ds = np.sum(T_ref[:3, 2] * (st.T_start[:3, 3] - T_ref[:3, 3]))
    if a.kind == AR.WAVE or a.kind == AR.FOUR:
        q, vs = arch_slave1(st, held)
        ds += q
    else:
        ds += sp * (held[FWD1_X] - st.x0)
        vs = sp * held[FWD1_V]
    T[:3, :3], T[:3, 3], tw[:3], tw[3:] = T_ref[:3, :3], T_ref[:3, 3] + ds * T_ref[:3, 2], vs * T_ref[:3, 2], 0.0
    return SK.load_setpoint(T, tw, st.c.tol, P)


@njit(cache=True)
def arch_slave1(st, held):  # pragma: no cover - compiled
    """The 1-DoF slave's axial setpoint ``(q, v)`` from the architecture
    (:func:`shared_control.teleop.architectures.slave_setpoint` on vectors along the reference's axis
    ``z`` through the start, the wrist force projected on ``z``): ``q = z . (p - p_start)``, ``v = z . v``."""
    sp, z, p0 = st.c.sp, st.T_ref[:3, 2], st.T_start[:3, 3]
    p, v = np.empty(3), np.empty(3)
    AR.slave_setpoint(st.arch, p0 + sp * (held[FWD1_X] - st.x0) * z, sp * held[FWD1_V] * z, held[FWD1_U] * z,
                      held[FWD1_FH] * z, SK._dot3(z, st.wrist.out) * z, p, v)
    return SK._dot3(z, p - p0), SK._dot3(z, v)


@njit(cache=True)
def arch_feedback1(st, held):  # pragma: no cover - compiled
    """The joystick's architecture force ``s_f z . F`` along the packet's axis ``z``: ``F`` from
    :func:`shared_control.teleop.architectures.master_force` at ``p_start + s_p (x_enc - x0) z``, velocity
    ``s_p v z``; the wave going out ``u1 = z . u``."""
    j, a, sp, z = st.joystick, st.arch, st.c.sp, held[BACK_AXIS:BACK_AXIS + 3]
    F = np.empty(3)
    xm = st.T_start[:3, 3] + sp * (TK.quantize(j.x, j.encoder) - st.x0) * z
    AR.master_force(a, xm, sp * j.v * z, held, BACK_F, BACK_XS, BACK_VS, BACK_WS, BACK_M, F)
    a.u1 = SK._dot3(z, a.u_m)
    return st.c.sf * SK._dot3(z, F)


@njit(cache=True)
def alignment(k, st):  # pragma: no cover - compiled
    """``GuidanceField.alignment`` when guided: the stiffness ``max(diag S o k_nom, floor)`` with z the
    axial stiffness, the reference the field's ``T_ref`` once it has one (else the start pose); on ticks
    that are multiples of :data:`ALIGN_EVERY`, ``F_STIFF`` if that stiffness differs from the one last set (then recorded
    as set; the caller sets it in the world)."""
    if st.guided == 0:
        return 0
    g = st.guidance
    st.k_align[:] = np.maximum(np.diag(g.S) * st.k_nom, st.floor)
    st.k_align[2] = st.k_axial
    st.T_ref[:, :] = g.T_ref if g.has_ref != 0.0 else st.T_start
    if k % ALIGN_EVERY != 0 or np.all(st.k_align == st.k_set):
        return 0
    st.k_set[:] = st.k_align
    return F_STIFF


@njit(cache=True)
def joystick_side1(k, st, op, held, row, P):  # pragma: no cover - compiled
    """The packet back on the joystick, with the operator's hand (``op``'s ``hand_f1``, ``hand_a1``,
    ``arm_k``, ``arm_b``): the force ``f = s_f z . f_back + s_f f_axial`` along the packet's axis ``z``
    (``f_back`` the wrist sensor's force, or the architecture's, :func:`arch_feedback1`; ``f_axial`` the
    axial guidance), with TDPA the exact work of the last tick's force over the displacement it made and
    the port's scale, then the joystick's step (``Joystick1Dof.step``). Then its signals into ``row`` (the
    feedback and guidance as rendered, the parts times ``|f_applied| / |f|``; the controller's stiffness
    from ``P``). Returns whether the joystick's position is finite."""
    sf, j, z = st.c.sf, st.joystick, held[BACK_AXIS:BACK_AXIS + 3]
    f_fb = sf * SK._dot3(z, held[BACK_F:BACK_F + 3]) if st.arch.kind == AR.PF else arch_feedback1(st, held)
    f_g = sf * held[BACK_G]  # the axial guidance
    f = f_fb + f_g
    if st.c.tdpa:
        if k:  # the last tick's force over the displacement it made (none before tick 0)
            TK.port_correct_work(st.port_m, st.f_last * (j.x - st.x_last))
        st.x_last = j.x
        f *= TK.port_scale_exact(st.port_m, f * j.v * st.port_m.tick, 0.0, held[BACK_E])
    TK.joystick_record_step(j, f, op.hand_f1, op.hand_a1, op.arm_k, op.arm_b)  # the operator's hand
    st.f_last = f
    r = j.f / (f_fb + f_g) if f_fb + f_g != 0.0 else 0.0
    row.f_felt[:], row.f_fb[:], row.f_fb_link[:], row.f_guid[:], row.axis[:] = j.f * z, (r * f_fb) * z, f_fb * z, (
        r * f_g) * z, z
    row.f_hand[0], row.v_master[0], row.p_master[0], row.stiffness[:] = j.f_hand, j.v, j.x, P[0].k_cur
    return math.isfinite(j.x)


# ------------------------------------------------------------------------------------------ the tick
def _loop(one):
    """The tick and the run of the 6-DoF loop (``one`` False: :func:`tick6`, :func:`run6`) or of the
    joystick's (:func:`tick1`, :func:`run1`): one body each; ``one`` is a constant of the closure, so
    each compiles (and caches) only its own branches."""

    @njit(cache=True)
    def tick(k, st1, op1, ring, fwd, bwd, vid, world, sens, rows):  # pragma: no cover
        """Tick ``k`` of the loop after ``World.step`` (and the estimate taken by the guidance), then the
        video, the operator's step and the outgoing half of tick ``k + 1``. Returns the ``F_*`` flags
        (0: go on).

        ``st1`` (1,) :data:`LOOP6` (:data:`LOOP1`); ``op1`` (1,) the operator's record
        (:data:`shared_control.operator._kernels.OPERATOR`, whose ``hf``, ``ht``, ``anchor``, ``R_int``,
        ``arm_kr`` are this tick's hand, the joystick's ``hand_f1``, ``hand_a1``, ``arm_k``, ``arm_b``; the
        hand's other gains and their step coefficients are in the master's record) and ``ring`` its delay
        ring; ``fwd``, ``bwd``, ``vid`` the channels' ``(ring, send_ticks, uniforms, held)`` (the arrays of
        :class:`~shared_control.teleop.channel.Channel` whose lengths depend on its delay); ``world`` the
        world's ``(sensordata, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, qpos)``
        (``World.loop_kernel_args`` and ``qpos``); ``sens`` the wrist and taskboard sensors' noise blocks
        (``FTSensor.noise``); ``rows`` the signals (:data:`shared_control.trial.signals.ROW`).

        The operator's step: when its decisions have nothing to do at tick ``k + 1``
        (:func:`~shared_control.operator._kernels.quiet`), its compiled step
        (:func:`shared_control.operator._kernels.step6`, :func:`~shared_control.operator._kernels.step1`;
        the hand into its record) on the master's encoders and felt wrench (the joystick's encoder and
        motor force) and the screen :func:`video` left, else ``F_ACT``.
        """
        st, op, row = st1[0], op1[0], rows[k]
        c = st.c
        read_world(st, world, sens)                                               # the world's reads, F/T sensors
        if not GK.tick(st.guidance, st.reads.T_peg, st.reads.twist, c.tol):       # guidance
            return F_WRENCH
        flags = alignment(k, st) if one else 0                                    # the 1-DoF slave's alignment
        if c.tdpa == PC_TDPA:
            TK.port_observe_input(st.port_s, -st.reads.power)                     # slave port's books
        held = send_back(k, st, bwd, st.T_ref[:3, 2] if one else None)            # packet back, channel s->m
        if one:                                                    # the hand, feedback, TDPA, step, signals
            finite = joystick_side1(k, st, op, held, row, world[6])
        else:
            finite = master_side6(k, st, op, held, row)
        record_common(row, st, world[8])                                          # the signals both record
        flags |= end_flags(k, st, finite) | video(k + 1, st1, vid, world)         # the operator's screen
        if not OK.quiet(op, k + 1):                                               # the operator's step
            flags |= F_ACT
        elif one:
            j = st.joystick
            OK.step1(op, ring, k + 1, TK.quantize(j.x, j.encoder), j.f, st.obs_T, st.obs_seen > 0.5, st.obs_ins > 0.5)
        else:
            m = st.master
            OK.step6(op, ring, k + 1, m.p_meas, m.R_meas, m.f, m.t, st.obs_T, st.obs_seen > 0.5, st.obs_ins > 0.5)
        if st.fwd.ui > c.refill_at:
            return flags | F_OUT
        if not (outgoing1 if one else outgoing6)(k + 1, st, fwd, world[6]):     # next tick's setpoint out
            flags |= F_REFUSED
        return flags

    @njit(cache=True)
    def run(k, k_end, tick, st1, op1, ring, fwd, bwd, vid, world, sens, rows, step):  # pragma: no cover
        """Ticks ``k`` .. at most ``k_end - 1`` of the loop in one call, on which Python has nothing to do
        before the step: each tick the world's step (``shared_control.sim._kernels.loop_step`` from the
        world's tick ``tick`` before tick ``k``; ``step`` is ``World.loop_step_args``), then
        :func:`tick6` (:func:`tick1`); it stops after the first tick whose step's status or whose flags
        are not 0. Returns ``(j, flags, status)``: the last tick begun, its flags (0 when its step
        stopped it) and its step's status. The other arguments are :func:`tick6`'s."""
        rec, warn, wq = step
        j = k
        while True:
            status = SK.loop_step(tick + (j - k), rec, warn, wq)
            if status != 0:
                return j, 0, status
            fl = (tick1 if one else tick6)(j, st1, op1, ring, fwd, bwd, vid, world, sens, rows)
            if fl != 0 or j + 1 >= k_end:
                return j, fl, 0
            j += 1

    return tick, run


#: The compiled tick and run of the 6-DoF loop and of the joystick's (:func:`_loop`).
tick6, run6 = _loop(False)
tick1, run1 = _loop(True)
