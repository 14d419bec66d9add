"""Compiled (numba) steps of the teleoperation blocks, each on the named record its block owns.

Every block of the haptic loop keeps its per-tick state in a numpy structured record (the dtypes
below); the Python classes (:class:`~shared_control.teleop.masters.Impedance6Dof`,
:class:`~shared_control.teleop.channel.Channel`, :class:`~shared_control.teleop.passivity.EnergyPort`,
:class:`~shared_control.teleop.mapping.Mapping6`) are thin handles on one record and call these steps,
and the trial's compiled tick (:mod:`shared_control.trial.tick`) calls the same steps on the same
records nested in its loop record. The equations are documented on the classes.

A handle passes its record as ``state[0]`` (a ``numpy.void`` viewing the block's one-element
structured array, so the step writes through); the trial's tick passes the nested record.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared_control.sim._kernels import rotation_log
from shared_control.teleop._axis import axis_step
from shared_control.uncertainty._kernels import mat3_mul, mat3_vec

f8, i8 = np.float64, np.int64

#: The operator's hand on a 6-DoF handle (``Hand6``): force and torque [N, Nm] (base frame), the anchor
#: pose, translational stiffness and damping [N/m, Ns/m], rotational stiffness and damping [Nm/rad, Nms/rad].
HAND6 = np.dtype([("f", f8, 3), ("t", f8, 3), ("p", f8, 3), ("R", f8, (3, 3)), ("k", f8), ("b", f8),
                  ("k_rot", f8), ("b_rot", f8)])

#: A 6-DoF impedance master (``Impedance6Dof``): state, encoder readings, flags, parameters, the hand
#: held this tick and the exact step's coefficients for the hand's gains
#: (``lin``/``rot`` = ``ExactAxis.coefficients``: pxx, pxv, pvx, pvv, gx, gv).
MASTER6 = np.dtype([
    ("p", f8, 3), ("v", f8, 3), ("R", f8, (3, 3)), ("w", f8, 3),          # pose and twist, base frame
    ("f", f8, 3), ("t", f8, 3), ("f_hand", f8, 3),                        # motor force/torque, hand force
    ("p_meas", f8, 3), ("R_meas", f8, (3, 3)),                            # encoders
    ("force_saturated", i8), ("torque_saturated", i8), ("at_workspace_limit", i8), ("at_angle_limit", i8),
    ("workspace", i8), ("workspace_m", f8, 3), ("angle_limits", f8, 3),   # 0 box, 1 sphere, 2 cylinder
    ("max_force", f8), ("max_torque", f8), ("resolution_m", f8), ("resolution_rad", f8),
    ("hand", HAND6), ("lin", f8, 6), ("rot", f8, 6),
])

#: A 1-DoF joystick (``Joystick1Dof``): position, velocity, friction, motor force, hand force, flags,
#: the exact step's coefficients for the hand in use, parameters.
JOYSTICK = np.dtype([
    ("x", f8), ("v", f8), ("friction", f8), ("f", f8), ("f_hand", f8), ("saturated", i8), ("at_limit", i8),
    ("lin", f8, 6), ("coulomb", f8), ("max_force", f8), ("lo", f8), ("hi", f8), ("encoder", f8),
])

#: One direction of the channel (``Channel``): delay, period, jitter and ring size in ticks, the
#: Gilbert-Elliott state (bad), the index of the next uniform, counters, the send tick of the sample
#: held, the loss model's probabilities. The ring, its send ticks, the uniforms and the held sample
#: are arrays of the channel (their lengths depend on the delay and the payload).
CHANNEL = np.dtype([
    ("delay", i8), ("period", i8), ("jitter", i8), ("size", i8), ("bad", i8), ("ui", i8),
    ("sent", i8), ("lost", i8), ("delivered", i8), ("held_tick", i8),
    ("loss_good", f8), ("loss_bad", f8), ("p_good_to_bad", f8), ("p_bad_to_good", f8),
])

#: A passivity port's books (``EnergyPort``) [J]; ``last_f`` the force of the 1-DoF ``control``,
#: ``last_work`` the work the controller predicted for the last tick; the TDPN's energy exchange
#: (:func:`port_give_back`, :func:`port_harvest`): whether it gives its surplus back (``give``), the reserve
#: it keeps [J], what it has given back [J], the harvesting damping [N s/m] and the tank level it refills to [J].
PORT = np.dtype([("tick", f8), ("E_in", f8), ("E_out", f8), ("dissipated", f8), ("active", f8),
                 ("last_f", f8), ("last_work", f8), ("give", f8), ("reserve", f8), ("returned", f8),
                 ("harvest_b", f8), ("harvest_J", f8)])

#: The slave port of the two-port passivity network (``SlavePort6``, TDPN): its books [J, master units]
#: (``E_in``, ``E_out``, ``dissipated``, ``active``), the setpoint it loads (``p_u``, ``R_u``), the setpoint last
#: received (``p_r``, ``R_r``), the drift ``p_r - p_u`` and ``log(R_r R_u^T)`` [m, rad], the energy scale of the
#: force and torque (``kf = s_f / s_p``, ``kt = s_t``), the drift closure per tick ``gamma = T / drift_time_s``,
#: whether it has a setpoint yet; the energy exchange as in :data:`PORT` (``give``, ``reserve``, ``returned``);
#: whether it steps toward the received setpoint as one (``toward``, :func:`slave6_step`).
SLAVE6 = np.dtype([
    ("E_in", f8), ("E_out", f8), ("dissipated", f8), ("active", f8), ("p_u", f8, 3), ("R_u", f8, (3, 3)),
    ("p_r", f8, 3), ("R_r", f8, (3, 3)), ("drift", f8, 3), ("drift_rot", f8, 3), ("kf", f8), ("kt", f8),
    ("gamma", f8), ("started", f8), ("give", f8), ("reserve", f8), ("returned", f8), ("toward", f8),
])

#: The 6-DoF master-slave mapping (``Mapping6``): the clutch's reference pair, the frame alignment
#: ``R_tm``, the scales, the clutch, and the last setpoint.
MAP6 = np.dtype([
    ("p_m0", f8, 3), ("R_m0", f8, (3, 3)), ("p_t0", f8, 3), ("R_t0", f8, (3, 3)), ("R_tm", f8, (3, 3)),
    ("sp", f8), ("sf", f8), ("st", f8), ("engaged", f8), ("p_t", f8, 3), ("R_t", f8, (3, 3)),
])


# ------------------------------------------------------------------------------------------ small maps
@njit(cache=True)
def rotvec_exp_into(x, y, z, out):  # pragma: no cover - compiled
    """``out = exp(hat([x, y, z]))`` (3, 3) in place, Rodrigues' formula on scalars (series below 1e-8 rad)."""
    t2 = x * x + y * y + z * z
    if t2 < 1e-16:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    r = (x, y, z)
    for i in range(3):  # I + a K + b K^2, K = hat(r): the diagonal, the pair (i, j) with j = i + 1 cyclic, (j, i)
        j, k = (i + 1) % 3, (i + 2) % 3
        out[i, i] = 1.0 - b * (r[j] * r[j] + r[k] * r[k])
        c = b * r[min(i, j)] * r[max(i, j)]
        out[i, j] = c - a * r[k]
        out[j, i] = c + a * r[k]


@njit(cache=True, inline="always")
def rotation_error(A, B, out):  # pragma: no cover - compiled
    """``out = log(A B^T)`` (3,) [rad] for rotations ``A``, ``B`` (3, 3): the rotation from ``B`` to ``A``."""
    E = np.empty((3, 3))
    mat3_mul(A, B.T, E)
    rotation_log(E, out)


@njit(cache=True, inline="always")
def norm_scale(x, k, limit):  # pragma: no cover - compiled
    """The factor that brings the 3-vector ``x[k:k + 3]`` to the norm ``limit`` when its norm exceeds it
    (0 if ``limit`` < 0), else 1: a saturation by norm that keeps the direction."""
    n = math.sqrt(x[k] ** 2 + x[k + 1] ** 2 + x[k + 2] ** 2)
    return (limit / n if n > 0.0 else 0.0) if n > limit else 1.0


@njit(cache=True, inline="always")
def quantize(x, q):  # pragma: no cover - compiled
    """An encoder's reading of ``x``: rounded to the nearest multiple of ``q`` (unchanged if ``q`` is 0)."""
    return np.rint(x / q) * q if q > 0.0 else x


# ------------------------------------------------------------------------------------------ masters
@njit(cache=True, inline="always")
def _stop(x, v, k, n, lim):  # pragma: no cover - compiled
    """Inelastic stop of the ``n`` coordinates ``x[k:k + n]`` at the radius ``lim`` (``n`` 1: at ``+-lim``):
    projected onto it along ``x[k:k + n] / |x[k:k + n]|``, the outward normal component of their rate
    ``v[k:k + n]`` removed (zeroed if ``n`` is 1); True if they were beyond."""
    r2 = 0.0
    for i in range(k, k + n):
        r2 += x[i] * x[i]
    r = math.sqrt(r2)
    if not r > lim:
        return False
    vn = 0.0
    for i in range(k, k + n):
        x[i] /= r  # the unit normal, for now
        vn += v[i] * x[i]
    for i in range(k, k + n):
        if vn > 0.0:
            v[i] -= vn * x[i]
        x[i] *= lim
    return True


@njit(cache=True)
def _clip_workspace(m):  # pragma: no cover - compiled
    """Inelastic stop at the workspace (box, sphere, cylinder about z): True if the handle was outside."""
    p, v, ws = m.p, m.v, m.workspace_m
    if m.workspace == 1:
        return _stop(p, v, 0, 3, ws[0])
    if m.workspace == 2:
        hit = _stop(p, v, 0, 2, ws[0])
        return _stop(p, v, 2, 1, ws[1]) or hit
    hit = False
    for i in range(3):
        hit = _stop(p, v, i, 1, ws[i]) or hit
    return hit


@njit(cache=True)
def hand_rotation_error(h, R, phi):  # pragma: no cover - compiled
    """The hand's rotational spring error ``phi = log(R_anchor R^T)`` (3,) [rad] into ``phi`` when the hand
    has a rotational stiffness (``h.k_rot > 0``); otherwise ``phi`` is left as it is."""
    if h.k_rot > 0.0:
        rotation_error(h.R, R, phi)


@njit(cache=True)
def master6_step(m, f_cmd, t_cmd):  # pragma: no cover - compiled
    """One haptic tick of the 6-DoF master record ``m`` (``MASTER6``) with the motor wrench held.

    Saturation by norm (direction kept); per axis the exact step of the mass-damper with the hand's
    spring-damper in the plant; the workspace stop; the hand's force on the handle; the rotation
    ``R+ = exp(dtheta) R`` with the damped inertia's exact rotation under the held torque and the hand's
    rotational spring sampled; the angle limits on ``log R``; the encoders (see ``Impedance6Dof``).
    """
    h, C, Cr = m.hand, m.lin, m.rot
    fs, ts = norm_scale(f_cmd, 0, m.max_force), norm_scale(t_cmd, 0, m.max_torque)
    m.force_saturated, m.torque_saturated = fs < 1.0, ts < 1.0
    for i in range(3):
        m.f[i] = f_cmd[i] * fs
        m.t[i] = t_cmd[i] * ts
        u = m.f[i] + h.f[i] + h.k * h.p[i]
        x0, v0 = m.p[i], m.v[i]
        m.p[i] = C[0] * x0 + C[1] * v0 + C[4] * u
        m.v[i] = C[2] * x0 + C[3] * v0 + C[5] * u
    m.at_workspace_limit = _clip_workspace(m)
    phi, d = np.zeros(3), np.empty(3)
    hand_rotation_error(h, m.R, phi)  # the hand's rotational spring sampled (0 without one), the damping exact
    for i in range(3):
        m.f_hand[i] = h.f[i] + h.k * (h.p[i] - m.p[i]) - h.b * m.v[i]
        tau = m.t[i] + h.t[i] + h.k_rot * phi[i]
        d[i] = Cr[1] * m.w[i] + Cr[4] * tau
        m.w[i] = Cr[3] * m.w[i] + Cr[5] * tau
    Q, Rn = np.empty((3, 3)), np.empty((3, 3))
    rotvec_exp_into(d[0], d[1], d[2], Q)
    mat3_mul(Q, m.R, Rn)
    rotation_log(Rn, phi)
    over = False
    for i in range(3):
        over = _stop(phi, m.w, i, 1, m.angle_limits[i]) or over
    if over:
        rotvec_exp_into(phi[0], phi[1], phi[2], Rn)
    m.at_angle_limit = over
    m.R[:, :] = Rn
    for i in range(3):  # encoders
        m.p_meas[i] = quantize(m.p[i], m.resolution_m)
        phi[i] = quantize(phi[i], m.resolution_rad)
    if m.resolution_rad > 0.0:
        rotvec_exp_into(phi[0], phi[1], phi[2], m.R_meas)
    else:
        m.R_meas[:, :] = m.R


@njit(cache=True)
def master6_set_hand(m, f, t, p, R, k_rot):  # pragma: no cover - compiled
    """The hand's wrench, anchor and rotational stiffness into ``m.hand`` (its other gains and the step's
    coefficients are set with them by ``Impedance6Dof.hold``)."""
    h = m.hand
    h.f[:] = f
    h.t[:] = t
    h.p[:] = p
    h.R[:, :] = R
    h.k_rot = k_rot


@njit(cache=True)
def joystick_record_step(j, force_command, h_force, h_anchor, h_stiffness, h_damping):  # pragma: no cover - compiled
    """One tick of :class:`~shared_control.teleop.masters.Joystick1Dof` on its record ``j`` (``JOYSTICK``):
    saturation, :func:`~shared_control.teleop._axis.axis_step` with the hand in the plant (``j.lin`` the
    coefficients of ``ExactAxis.coefficients(h_stiffness, damping + h_damping)``), the end stops."""
    saturated = abs(force_command) > j.max_force
    f = math.copysign(j.max_force, force_command) if saturated else force_command
    C = j.lin
    x, v, j.friction = axis_step(C[0], C[1], C[2], C[3], C[4], C[5], j.x, j.v, f + h_force, h_stiffness, h_anchor,
                                 j.coulomb)
    at_limit = False
    if x > j.hi:  # v = min(v, 0.0), v = max(v, 0.0) as Python's min and max pick (NaN kept)
        x, v, at_limit = j.hi, (0.0 if 0.0 < v else v), True
    elif x < j.lo:
        x, v, at_limit = j.lo, (0.0 if 0.0 > v else v), True
    j.x, j.v, j.f, j.f_hand = x, v, f, h_force + h_stiffness * (h_anchor - x) - h_damping * v
    j.saturated, j.at_limit = saturated, at_limit


# ------------------------------------------------------------------------------------------ channel
@njit(cache=True, inline="always")
def _uniform(c, u):  # pragma: no cover - compiled
    """The channel's next uniform ``u[c.ui]``, its index advanced."""
    c.ui += 1
    return u[c.ui - 1]


@njit(cache=True)
def channel_push(c, vals, send_ticks, u, tick, value):  # pragma: no cover - compiled
    """Offer a sample on the channel record ``c`` (see ``Channel.push``); draws from ``u`` at ``c.ui``."""
    if tick % c.period != 0:
        return
    c.sent += 1
    if c.p_good_to_bad > 0.0:
        r = _uniform(c, u)
        c.bad = (0 if r < c.p_bad_to_good else 1) if c.bad == 1 else (1 if r < c.p_good_to_bad else 0)
    p_loss = c.loss_bad if c.bad == 1 else c.loss_good
    if p_loss > 0.0 and _uniform(c, u) < p_loss:
        c.lost += 1
        return
    extra = int(_uniform(c, u) * (c.jitter + 1)) if c.jitter > 0 else 0
    slot = (tick + c.delay + extra) % c.size
    if tick > send_ticks[slot]:
        vals[slot, :] = value
        send_ticks[slot] = tick


@njit(cache=True)
def channel_pull(c, vals, send_ticks, tick, held):  # pragma: no cover - compiled
    """Deliver what arrives at ``tick`` into ``held`` if it is newer than the sample held (``Channel.pull``)."""
    slot = tick % c.size
    s = send_ticks[slot]
    if s > c.held_tick:  # held_tick >= -1, so never an empty slot (-1)
        held[:] = vals[slot, :]
        c.held_tick = s
        c.delivered += 1
    send_ticks[slot] = -1


@njit(cache=True)
def channel_transfer(c, vals, send_ticks, u, tick, value, held):  # pragma: no cover - compiled
    """Push this tick's sample and pull at the same tick: one direction of one loop tick."""
    channel_push(c, vals, send_ticks, u, tick, value)
    channel_pull(c, vals, send_ticks, tick, held)


# ------------------------------------------------------------------------------------------ passivity
@njit(cache=True)
def port_correct_work(e, work_true):  # pragma: no cover - compiled
    """Replace the last tick's predicted work by the exact one (``EnergyPort.correct_work``)."""
    _add_work(e, e.last_work, -1.0)
    _add_work(e, work_true, 1.0)
    e.last_work = work_true


@njit(cache=True)
def port_observe_input(e, power_in):  # pragma: no cover - compiled
    """Count the power flowing into the network at a port without a controller (``EnergyPort.observe_input``)."""
    if power_in > 0.0:
        e.E_in += power_in * e.tick


@njit(cache=True, inline="always")
def _add_work(e, w, k):  # pragma: no cover - compiled
    """Add ``k`` times the work ``w`` [J] a step does on the network at a port to its books: to the output
    ``E_out`` if ``w`` is positive, else to the input ``E_in`` (``k`` -1 takes a booked work back)."""
    if w > 0.0:
        e.E_out += k * w
    else:
        e.E_in -= k * w


@njit(cache=True)
def _book(e, w, allowed):  # pragma: no cover - compiled
    """Book the work ``w`` [J] a step would do on the network at a port (input if negative) within
    ``allowed``; returns the factor in [0, 1] the step is scaled by to stay within it."""
    a = 1.0 if w <= 0.0 or w <= allowed else max(allowed, 0.0) / w
    _add_work(e, a * w, 1.0)
    return a


@njit(cache=True)
def _work(e, f_s, t_s, dp, dr, k):  # pragma: no cover - compiled
    """The work [J] the setpoint's step ``k dp``, ``k dr`` (``dp``, ``dr`` (3,)) does on the network against the
    wrist's reading ``f_s``, ``t_s``: ``-k (kf f_s . dp + kt t_s . dr)``, summed axis by axis."""
    w = 0.0
    for i in range(3):
        w -= k * (e.kf * f_s[i] * dp[i] + e.kt * t_s[i] * dr[i])
    return w


@njit(cache=True)
def slave6_step(e, p_r, R_r, f_s, t_s, budget):  # pragma: no cover - compiled
    """One tick of the TDPN's slave port (``SlavePort6``): the setpoint ``e.p_u``, ``e.R_u`` to load for the
    received one ``p_r`` (3,), ``R_r`` (3, 3), given the wrist sensor's force ``f_s`` and torque ``t_s`` (the
    reading sent back) and the master port's input energy received ``budget`` [J]. Returns the factor
    ``alpha`` in [0, 1] the received increment was scaled by (1: the controller did not act).

    First the received increment ``dp = p_r - p_r_last`` (rotation: ``log(R_r R_r_last^T)``, world frame),
    whose work on the network is ``W = -(kf f_s . dp + kt t_s . dphi)``: booked as input when negative,
    as output within ``budget - E_out``, else scaled to what is left (``alpha``) and the rest booked as
    dissipated. Then the drift compensation ``gamma (p_r_last - p_u)`` (rotation alike), booked the same
    way from what the budget has left, never dissipating: scaled down, it is done later. With ``e.toward``
    the two are one step, ``dp + gamma (p_r_last - p_u)``, booked and scaled as one (``alpha``): a received
    increment out of the wall then does not withdraw a setpoint that still lags into it (the slave keeps
    pressing while the master's noise jiggles it), only the increment's own output counted as dissipated,
    the rest left as drift. ``budget`` counts
    what the master port has given back (:func:`port_give_back`); the port's own spending is bounded by
    ``budget - e.returned``, and with ``e.give`` it gives back what exceeds ``e.reserve`` at the end."""
    B = port_budget(e, budget)
    if e.started == 0.0:
        e.p_u[:] = e.p_r[:] = p_r
        e.R_u[:, :] = e.R_r[:, :] = R_r
        e.started = 1.0
    dp, dr = np.empty(3), np.empty(3)
    rotation_error(R_r, e.R_r, dr)  # the received rotation's increment, world frame
    for i in range(3):
        dp[i] = p_r[i] - e.p_r[i]
    w = w_inc = _work(e, f_s, t_s, dp, dr, 1.0)
    g, toward = e.gamma, e.toward > 0.0
    if toward:  # one step toward the received setpoint: the increment and the drift's closure
        for i in range(3):
            dp[i] += g * e.drift[i]
            dr[i] += g * e.drift_rot[i]
        w = _work(e, f_s, t_s, dp, dr, 1.0)
    alpha = _book(e, w, B - e.E_out)
    e.active = 1.0 if alpha < 1.0 else 0.0
    if alpha < 1.0 and w_inc > 0.0:  # the increment's own output (alpha < 1 only if w > 0)
        e.dissipated += (1.0 - alpha) * w_inc
    beta = 0.0
    if not toward and g > 0.0:  # the drift's closure, from what the budget has left
        beta = _book(e, _work(e, f_s, t_s, e.drift, e.drift_rot, g), B - e.E_out)
    for i in range(3):
        e.p_u[i] += alpha * dp[i] + beta * g * e.drift[i]
        dr[i] = alpha * dr[i] + beta * g * e.drift_rot[i]
        e.drift[i] = p_r[i] - e.p_u[i]
        e.p_r[i] = p_r[i]
    Q, E = np.empty((3, 3)), np.empty((3, 3))
    rotvec_exp_into(dr[0], dr[1], dr[2], Q)
    mat3_mul(Q, e.R_u, E)
    e.R_u[:, :] = E
    e.R_r[:, :] = R_r
    rotation_error(R_r, e.R_u, e.drift_rot)
    port_give_back(e, budget)
    return alpha


@njit(cache=True)
def port_budget(e, received):  # pragma: no cover - compiled
    """The budget ``B`` a port's output is bounded by (``E_out <= B``) given what the other side's packet
    carries (``received`` [J]): with no exchange (``e.give`` 0) the other side's input energy itself; giving
    back (1) that less what this port gave back, ``received - returned``; local tanks (2) this port's own input
    and what the other side sent less what it sent, ``E_in + received - returned`` (:func:`port_give_back`)."""
    if e.give == 2.0:
        return e.E_in + received - e.returned
    if e.give == 1.0:
        return received - e.returned
    return received


@njit(cache=True)
def port_sent(e):  # pragma: no cover - compiled
    """What a port's packet carries to the other side [J]: its input energy plus what it gave back
    (``e.give`` 0 or 1), or with local tanks (2) the total it sent (:func:`port_give_back`)."""
    return e.returned if e.give == 2.0 else e.E_in + e.returned


@njit(cache=True)
def port_give_back(e, received):  # pragma: no cover - compiled
    """The TDPN's energy exchange at a port with the books ``e`` (``PORT``): of the budget the other side
    granted (``budget`` [J], its input energy plus what it has given back), the port may spend
    ``budget - e.returned``; with ``e.give`` it gives back (``e.returned`` grows, never falls) what is left
    above ``e.reserve`` after its output ``e.E_out``, and the packet it sends carries ``E_in + returned``.

    Passivity holds for the network as a whole (Franken, Stramigioli, Misra, Secchi & Macchelli 2011,
    IEEE T-RO 27(4), "Bilateral telemanipulation with time delays: a two-layer approach combining
    passivity and transparency", whose tanks exchange energy the same way): with ``G`` the given-back
    totals, ``E_out_m(k) <= E_in_s(k - D) + G_s(k - D) - G_m(k)`` and
    ``E_out_s(k) <= E_in_m(k - D) + G_m(k - D) - G_s(k)``, so, ``G`` nondecreasing,
    ``E_out_m(k) + E_out_s(k) <= E_in_m(k - D) + E_in_s(k - D)``: energy given back is never spent twice.

    With local tanks (``e.give`` 2, the two-layer scheme of that paper) a port keeps its own input: its
    tank ``E_in + S_other(k - D) - E_out - S`` pays its output, and what the tank holds above the reserve is
    sent (``S = e.returned``, the total sent, grows, never falls). Both tanks stay >= 0 and the energy in
    transit, ``S(k) - S(k - D)``, too, so the network's input never falls short of its output."""
    if e.give > 0.0:
        surplus = port_budget(e, received) - e.E_out - e.reserve
        if surplus > 0.0:
            e.returned += surplus


@njit(cache=True)
def port_harvest(e, budget):  # pragma: no cover - compiled
    """The damping [N s/m] the master port renders to refill its tank (Franken et al. 2011, section IV):
    ``b_h (1 - A / E_t)`` while the energy it may spend, ``A = budget - e.returned - e.E_out``, is below the
    level ``E_t = e.harvest_J``, else 0. A damping takes energy from the hand, booked as the port's input
    by its observer; the hand feels it only while the tank is low."""
    if e.harvest_b <= 0.0 or e.harvest_J <= 0.0:
        return 0.0
    a = port_budget(e, budget) - e.E_out
    return 0.0 if a >= e.harvest_J else e.harvest_b * min(1.0, 1.0 - a / e.harvest_J)


@njit(cache=True)
def port_scale_exact(e, a, b, budget):  # pragma: no cover - compiled
    """Factor ``s`` in [0, 1] for this tick's output whose exact work over the tick is ``W(s) = a s + b s^2``
    (``b >= 0``: the output's own effect on the device within the tick), the largest with
    ``W(s) <= max(budget - E_out, 0)`` when ``W(1)`` exceeds it. Books ``W(s)`` (output ``E_out`` if positive,
    else input ``E_in``), ``W(1) - W(s)`` as dissipated, ``W(s)`` as the tick's work ``last_work``, and whether
    the controller acted (``active``)."""
    work, A = a + b, budget - e.E_out
    s, scaled = 1.0, not (work <= 0.0 or work <= A)
    if scaled:
        A = max(A, 0.0)
        q = math.sqrt(a * a + 4.0 * b * A)  # the positive root of b s^2 + a s - A, in its stable form
        s = 2.0 * A / (a + q) if a > 0.0 else ((q - a) / (2.0 * b) if b > 0.0 else 1.0)
        s = min(max(s, 0.0), 1.0)
    w = a * s + b * s * s
    _add_work(e, w, 1.0)
    e.active = 1.0 if scaled else 0.0
    e.dissipated += work - w
    e.last_work = w
    return s


@njit(cache=True)
def master6_work_terms(m, f, t):  # pragma: no cover - compiled
    """``(a, b)`` of the exact work ``W(s) = a s + b s^2`` the wrench ``s (f, t)`` does on the 6-DoF master
    ``m`` over its next step (``master6_step`` before saturation and the workspace's and angles' stops):
    the displacement ``(C0 - 1) x + C1 v + C4 (s f + f_hand + k p_anchor)`` per axis and the rotation
    ``Cr1 w + Cr4 (s t + t_hand + k_rot log(R_anchor R^T))``."""
    h, C, Cr = m.hand, m.lin, m.rot
    a, b = 0.0, 0.0
    phi = np.zeros(3)
    hand_rotation_error(h, m.R, phi)
    for i in range(3):
        a += f[i] * ((C[0] - 1.0) * m.p[i] + C[1] * m.v[i] + C[4] * (h.f[i] + h.k * h.p[i]))
        b += C[4] * f[i] * f[i]
        a += t[i] * (Cr[1] * m.w[i] + Cr[4] * (h.t[i] + h.k_rot * phi[i]))
        b += Cr[4] * t[i] * t[i]
    return a, b


# ------------------------------------------------------------------------------------------ mapping
@njit(cache=True)
def map6_setpoint(a, p_m, R_m):  # pragma: no cover - compiled
    """The slave setpoint ``a.p_t``, ``a.R_t`` for the master pose (frozen while declutched; ``Mapping6``)."""
    if a.engaged <= 0.0:
        return
    d, dp = np.empty(3), np.empty(3)
    for i in range(3):
        d[i] = p_m[i] - a.p_m0[i]
    mat3_vec(a.R_tm, d, dp)
    for i in range(3):
        a.p_t[i] = a.p_t0[i] + a.sp * dp[i]
    X, Y = np.empty((3, 3)), np.empty((3, 3))
    mat3_mul(R_m, a.R_m0.T, X)  # R_t = (R_tm (R_m R_m0^T) R_tm^T) R_t0
    mat3_mul(a.R_tm, X, Y)
    mat3_mul(Y, a.R_tm.T, X)
    mat3_mul(X, a.R_t0, a.R_t)
