"""Compiled (numba) per-tick path of the scripted operator (``operators/peg_in_hole.py``).

A scripted operator decides rarely (a phase change, a glance at the video) but moves its intent,
delays what it feels and sees, and computes the hand every 1 ms tick. Those per-tick parts are
here, in one call a tick (:func:`step6` or :func:`step1`); the decisions stay in the strategy's
Python. The trial's compiled tick runs the same step itself on the ticks where :func:`quiet` says
the decisions have nothing to do (``operator.compiled_record``), the strategy's ``act`` on the
others. The operator's per-tick state is one named record of dtype :data:`OPERATOR` (a numpy
structured array of one element, :class:`shared_control.record.RecordBlock`); the strategy reads
and writes it by field name, its arrays (``p_int``, ``R_int``, the segment, the hand's buffers, ...)
are views of the record's fields. Every function takes the record itself (from Python, ``rec``: numba
derives a ``numpy.void``'s type afresh on each call, a few microseconds, paid only on the ticks the
decisions run; the trial's compiled tick passes the record's (1,) array). Ticks and counts are
kept as exact floats. The call returns flags of what the coming tick's decisions will see
(:data:`F_SEEN`, :data:`F_INSERTED`, :data:`F_PUSHED`), so the strategy runs them only when they
can act. :func:`glance_pose` is the perception's glance (a few Hz).

The reaction delay is a ring of ``n + 1`` rows of :data:`W` values (an array of the operator beside
the record, ``(n + 1, W)``: its length depends on the reaction time), the video part (row layout of
the strategy's ``_vd``: ``T_peg_hole_seen`` (16, row-major), seen, inserted, handle position (3;
1-DoF: ``x`` at 18), handle rotation (9)) and the felt wrench (6; 1-DoF: the force at 30). It
behaves as :class:`~shared_control.operator.delay.DelayLine`: what is read at tick ``k`` is the
observation of tick ``max(0, k - n)``. Since the decisions of tick ``k`` need it before tick
``k``'s observation is stored, the call of tick ``k - 1`` leaves it in the record's ``out`` (for
``n >= 1`` it was pushed at tick ``k - 1`` or earlier; :func:`prime` / :func:`prime1` fill the
ring with the first observation, and every tick when ``n = 0``), together with ``resist = -f_d .
axis`` (1-DoF ``-f_d``), the delayed felt force against the insertion.

The intent per phase (``phase``: :data:`HOLD`, :data:`SEGMENT`, :data:`INSERT`, :data:`WIGGLE`),
with ``dt`` the tick, ``s`` the minimum-jerk profile (:mod:`shared_control.operator.motion`,
Flash & Hogan 1985)::

    SEGMENT  tau = (k + 1 - k0) / n,  T = n dt
             p = p0 + s(tau) dp,  v = s'(tau) dp / T,  a = s''(tau) dp / T^2,
             R = R0 exp(s(tau) phi),  w = s'(tau) (R0 phi) / T            (1-DoF: x, v, a only)
    INSERT   speed = min(1, (k - k_ins) dt / 0.2) v_ins / position_scale
             lead = (p - h_d) . a + speed dt,  p += (speed dt - max(0, lead - cap)) a
             p += y dt (I - a a^T) (h - p)   (yielding, y > 0),  v = speed a,  a_int = w = 0
             (h_d the handle a reaction time ago, h now, cap = push_force / stiffness;
             1-DoF x = min(hi - margin, x + speed dt, x_d + cap))
    WIGGLE   t = (k - k_ph) dt, omega = 2 pi f:  p = b + A (cos omega t - 1) l1 + A sin(omega t) l2,
             R = exp(theta sin(omega t) l1 + s(t / t_half) turn) R_base (and the derivatives);
             1-DoF x = x_base - A (1 - cos omega t)
    HOLD     p += y dt (h - p)  (yielding, y > 0),  v = a = w = 0

and the hand (:mod:`shared_control.operator.arm`): anchor ``h + d`` with ``d = p - h`` shortened
to ``|d| = max_force / k`` when longer, force ``m_ff a + b_ff v`` (the internal model of the arm
and the handle: ``ff_m``, ``ff_b``), torque ``b_r w``. While inserting, the intent is clipped into
the workspace less its margin (:func:`clip`, which the strategy's planning uses too).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared_control.operator import motion as _motion
from shared_control.teleop._kernels import mat3_mul, rotvec_exp_into
from shared_control.uncertainty._kernels import exp_into, rigid_mul

# ---- phases of the per-tick motion
HOLD, SEGMENT, INSERT, WIGGLE = 0, 1, 2, 3
# ---- returned flags: what the delayed observation of the coming tick says (the hole seen, the peg
# seen inserted, the felt force against the insertion over force_limit_N)
F_SEEN, F_INSERTED, F_PUSHED = 1, 2, 4

f8 = np.float64
#: One delayed row of the ring: video (30) + felt wrench (6), and the offsets in it.
W = 36
V_SEEN, V_INS_SEEN, V_P, V_R, V_F = 16, 17, 18, 21, 30

#: The scripted operator's per-tick record. State: the phase's motion and its ticks, the current
#: submovement (1-DoF ``seg_x0``, ``seg_dx``; 6-DoF ``seg_p0``, ``seg_dp``, ``seg_R0``, ``seg_phi``,
#: ``seg_w`` = R0 phi, ``seg_rot`` 1 when it turns), the 1-DoF intent ``x, v, a`` and the wiggle's
#: ``base_x``; the delayed felt push ``resist`` [N], the ring's write index and size; the 1-DoF hand
#: ``hand_f1`` [N], ``hand_a1`` [m]. Parameters (set once): tick ``dt`` [s], insertion speed
#: ``v_ins`` [m/s, slave], ``pscale``, the intent's largest lead ``cap`` [m], ``yield_rate`` [1/s],
#: the wiggle's ``omega`` [rad/s], ``amp`` [m, master], ``half`` [s], ``angle`` [rad]; the workspace
#: (``ws_shape`` 0 box, 1 sphere, 2 cylinder, 3 range; ``ws`` sizes, ``margin`` [m]); the arm
#: (``arm_k`` [N/m], ``arm_lim`` [N], ``arm_rb`` [N m s/rad]) and the hand's feed-forward, the internal model
#: of the arm and the handle it holds (``ff_b`` [N s/m], ``ff_m`` [kg]: :mod:`shared_control.operator.arm`);
#: ``force_limit`` [N]. 6-DoF intent ``p_int``, ``v_int``, ``a_int``, ``R_int``, ``w_int`` (master
#: base frame), scratch ``E``, the insertion's ``axis``, ``lat1``, ``lat2``, the wiggle's
#: ``base_p``, ``base_R``, ``turn`` [rad]; the hand ``hf`` [N], ``ht`` [N m], ``anchor`` [m]; ``out``
#: the delayed row the coming tick's decisions read, and its ``flags``. What :func:`quiet` reads of the
#: decisions: ``prime`` (1 while the next tick primes the ring), ``glance_at`` (the first tick of the
#: next glance), ``wake`` (the first tick a decision or the time-out can be due without a percept),
#: ``done``. The hand's gains: ``arm_b`` [N s/m], ``arm_kr`` [N m/rad].
OPERATOR = np.dtype(
    [(name, f8) for name in (
        "phase", "seg_k0", "seg_n", "ins_k0", "phase_k", "seg_rot", "seg_x0", "seg_dx", "x", "v", "a", "base_x",
        "resist", "ring_i", "ring_n", "hand_f1", "hand_a1", "dt", "v_ins", "pscale", "cap", "yield_rate", "omega",
        "amp", "half", "angle", "ws_shape", "margin", "arm_k", "ff_b", "ff_m", "arm_lim", "arm_rb", "force_limit",
        "flags", "prime", "glance_at", "wake", "done", "arm_b", "arm_kr")]
    + [(name, f8, 3) for name in (
        "ws", "p_int", "v_int", "a_int", "w_int", "seg_p0", "seg_dp", "seg_phi", "seg_w", "axis", "lat1", "lat2",
        "base_p", "turn", "hf", "ht", "anchor")]
    + [(name, f8, (3, 3)) for name in ("R_int", "seg_R0", "E", "base_R")] + [("out", f8, W)]
)


def new_ring(n_delay: int) -> np.ndarray:
    """The ring of a delay by ``n_delay`` ticks: ``(n_delay + 1, W)`` zeros."""
    return np.zeros((n_delay + 1, W))


#: :func:`shared_control.operator.motion.min_jerk` compiled (one definition, the same expressions).
min_jerk = njit(cache=True)(_motion.min_jerk)


# ---------------------------------------------------------------- a glance
@njit(cache=True)
def glance_pose(T, xi, out):  # pragma: no cover - compiled
    """``out = T @ se3.exp(xi)`` (4, 4) for a rigid ``T`` and ``xi`` (6,) ``[rho, phi]``; ``out`` may be ``T``."""
    E, TE = np.empty((4, 4)), np.empty((4, 4))
    exp_into(xi, E)
    rigid_mul(T, E, TE)
    out[:, :] = TE


# ---------------------------------------------------------------- the delay line
@njit(cache=True)
def _observe(row, p_m, R_m, f3, t3, T, seen, ins, one):  # pragma: no cover - compiled
    """A ring row: ``T_peg_hole_seen`` row-major, its two flags, the handle (1-DoF: ``x`` at V_P, ``p_m``
    (1,)) and the felt wrench (1-DoF: the force at V_F, ``f3`` (1,))."""
    row[:16] = T.ravel()
    row[V_SEEN], row[V_INS_SEEN] = (1.0 if seen else 0.0), (1.0 if ins else 0.0)
    n = 1 if one else 3
    row[V_P:V_P + n], row[V_F:V_F + n] = p_m[:n], f3[:n]
    if not one:
        row[V_F + 3:V_F + 6], row[V_R:V_R + 9] = t3, R_m.ravel()


@njit(cache=True)
def _delayed(r, one):  # pragma: no cover - compiled
    """``resist`` and the flags of the delayed row ``out`` (also kept in ``flags``)."""
    o, ax = r.out, r.axis
    r.resist = -o[V_F] if one else -(o[V_F] * ax[0] + o[V_F + 1] * ax[1] + o[V_F + 2] * ax[2])
    flags = (F_PUSHED if r.resist > r.force_limit else 0) | (F_SEEN if o[V_SEEN] > 0.5 else 0)
    flags |= F_INSERTED if o[V_INS_SEEN] > 0.5 else 0
    r.flags = flags
    return flags


@njit(cache=True)
def prime(r, ring, p_m, R_m, f3, t3, T, seen, ins, one):  # pragma: no cover - compiled
    """The first observation fills every ring row (the first push of a DelayLine) and is what the
    decisions of this tick read (1-DoF, ``one``: ``p_m``, ``f3`` (1,) the joystick and its force)."""
    _observe(r.out, p_m, R_m, f3, t3, T, seen, ins, one)
    for i in range(int(r.ring_n)):
        ring[i, :] = r.out
    r.ring_i = 0.0
    return _delayed(r, one)


@njit(cache=True)
def prime1(r, ring, x_m, f, T, seen, ins):  # pragma: no cover - compiled
    """:func:`prime` for the joystick at ``x_m`` with the felt force ``f``."""
    return prime(r, ring, np.array([x_m]), T[:3, :3], np.array([f]), T[:3, 3], T, seen, ins, True)


@njit(cache=True)
def _advance_ring(r, ring, one):  # pragma: no cover - compiled
    """After the row at ``ring_i`` was written and this tick's ``out`` was used: step the index;
    ``out`` := the row the next tick reads, the one written n - 1 ticks ago (n = 1: this tick's)."""
    size = int(r.ring_n)
    i = (int(r.ring_i) + 1) % size
    r.ring_i = i
    r.out[:] = ring[(i + 1) % size, :]
    return _delayed(r, one)


@njit(cache=True)
def quiet(r, k):  # pragma: no cover - compiled
    """True when the strategy's decisions have nothing to do at tick ``k`` (its ``act`` would only run
    :func:`step6` / :func:`step1`): not priming, no glance due (``F_SEEN`` and ``k >= glance_at``), and
    (unless ``done``) no seen insertion, no push over the limit and no time-out (``k >= wake``)."""
    fl = int(r.flags)
    if r.prime != 0.0 or (fl & F_SEEN and k >= r.glance_at):
        return False
    return r.done != 0.0 or not (fl & (F_INSERTED | F_PUSHED) or k >= r.wake)


# ---------------------------------------------------------------- the intent
@njit(cache=True)
def _segment(r, k):  # pragma: no cover - compiled
    """The submovement's minimum-jerk profile at tick ``k``: ``s(tau)``, ``s'(tau) / T``, ``s''(tau) / T^2``."""
    s, ds, dds = min_jerk((k + 1 - r.seg_k0) / r.seg_n)
    Td = r.seg_n * r.dt
    return s, ds / Td, dds / (Td * Td)


# ---------------------------------------------------------------- 6-DoF
@njit(cache=True)
def clip(r, p):  # pragma: no cover - compiled
    """``p`` into the workspace less its margin, in place: a box as ``np.clip``, a sphere scaled onto
    its radius, a cylinder onto its radius and its half-height."""
    shape, m, ws = int(r.ws_shape), r.margin, r.ws
    if shape == 0:  # max with the low bound, then min with the high one
        for i in range(3):
            p[i] = min(max(p[i], -(ws[i] - m)), ws[i] - m)
    elif shape == 1:
        n = math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
        if n > ws[0] - m:
            p *= (ws[0] - m) / n
    else:
        rxy = math.hypot(p[0], p[1])
        if rxy > ws[0] - m:
            f = (ws[0] - m) / rxy
            p[0], p[1] = f * p[0], f * p[1]
        if abs(p[2]) > ws[1] - m:
            p[2] = math.copysign(ws[1] - m, p[2])


@njit(cache=True)
def hand6(r, p_m):  # pragma: no cover - compiled
    """The hand of :mod:`shared_control.operator.arm` from the intent: ``hf``, ``ht``, ``anchor``."""
    kk, lim = r.arm_k, r.arm_lim
    d = r.p_int - p_m
    n2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    if kk * kk * n2 > lim * lim:  # the arm cannot pull harder than max_force_N
        d *= lim / (kk * math.sqrt(n2))
    r.anchor[:] = p_m + d
    r.hf[:] = r.ff_m * r.a_int + r.ff_b * r.v_int
    r.ht[:] = r.arm_rb * r.w_int


@njit(cache=True)
def step6(r, ring, k, p_m, R_m, f3, t3, T, seen, ins):  # pragma: no cover - compiled
    """Tick ``k`` (6-DoF): store the observation, move the intent one tick, the hand; see the module docstring.

    ``r`` the operator's record (:data:`OPERATOR`), ``ring`` its delay ring; ``p_m`` (3,), ``R_m``
    (3, 3) the handle, ``f3``, ``t3`` (3,) the felt force and torque, ``T`` (4, 4) the video's
    ``T_peg_hole_seen``, ``seen``, ``ins`` its flags. Returns the flags of the coming tick's
    delayed row (also in ``r.flags``).
    """
    _observe(ring[int(r.ring_i)], p_m, R_m, f3, t3, T, seen, ins, False)
    ph, dt = int(r.phase), r.dt
    p, v, a, w, Em = r.p_int, r.v_int, r.a_int, r.w_int, r.E
    if ph == SEGMENT:
        s, rate, acc = _segment(r, k)
        p[:], v[:], a[:] = r.seg_dp * s + r.seg_p0, r.seg_dp * rate, r.seg_dp * acc
        if r.seg_rot != 0.0:
            phi = r.seg_phi
            rotvec_exp_into(s * phi[0], s * phi[1], s * phi[2], Em)
            mat3_mul(r.seg_R0, Em, r.R_int)
            w[:] = r.seg_w * rate
    elif ph == INSERT:
        speed = min(1.0, (k - r.ins_k0) * dt / 0.2) * r.v_ins / r.pscale  # 0.2 s to reach the insertion speed
        ax, o = r.axis, r.out  # the handle as felt a reaction time ago at V_P
        lead = (p[0] - o[V_P]) * ax[0] + (p[1] - o[V_P + 1]) * ax[1] + (p[2] - o[V_P + 2]) * ax[2] + speed * dt
        p += (speed * dt - (lead - r.cap if lead > r.cap else 0.0)) * ax
        if r.yield_rate > 0.0:  # the lateral intent drifts towards the handle: yielding to guidance
            d = p_m - p
            along = d[0] * ax[0] + d[1] * ax[1] + d[2] * ax[2]
            p += (r.yield_rate * dt) * (d - along * ax)
        v[:], a[:], w[:] = speed * ax, 0.0, 0.0
        clip(r, p)
    elif ph == WIGGLE:  # a small lateral circle and a rocking about the first lateral axis
        t = (k - r.phase_k) * dt
        om, A_, L1, L2 = r.omega, r.amp, r.lat1, r.lat2
        cs, sn = math.cos(om * t), math.sin(om * t)
        p[:] = r.base_p + (A_ * (cs - 1.0) * L1 + A_ * sn * L2)
        v[:] = -A_ * om * sn * L1 + A_ * om * cs * L2
        a[:] = -A_ * om * om * cs * L1 + -A_ * om * om * sn * L2
        # the orientation correction over the first half of the wiggle, plus the rocking
        sc, dsc, _ = min_jerk(t / r.half)
        e = r.angle * sn * L1 + sc * r.turn
        rotvec_exp_into(e[0], e[1], e[2], Em)
        mat3_mul(Em, r.base_R, r.R_int)
        w[:] = r.angle * om * cs * L1 + dsc / r.half * r.turn
    else:  # wait, settle, done: hold still, or (yielding) let the intent follow the handle
        if r.yield_rate > 0.0:
            p += (r.yield_rate * dt) * (p_m - p)
        v[:], a[:], w[:] = 0.0, 0.0, 0.0
    hand6(r, p_m)
    return _advance_ring(r, ring, False)


# ---------------------------------------------------------------- 1-DoF
@njit(cache=True)
def step1(r, ring, k, x_m, f, T, seen, ins):  # pragma: no cover - compiled
    """Tick ``k`` (1-DoF joystick at ``x_m``, felt force ``f``): as :func:`step6` on the axis.

    Leaves the hand's feed-forward force ``b v + m a`` in ``hand_f1`` and its anchor (``x`` moved
    towards ``x_m`` until ``k |anchor - x_m| <= max_force``) in ``hand_a1``.
    """
    _observe(ring[int(r.ring_i)], np.array([x_m]), T[:3, :3], np.array([f]), T[:3, 3], T, seen, ins, True)
    ph, dt = int(r.phase), r.dt
    if ph == SEGMENT:
        s, rate, acc = _segment(r, k)
        r.x, r.v, r.a = r.seg_x0 + s * r.seg_dx, rate * r.seg_dx, acc * r.seg_dx
    elif ph == INSERT:  # the push is judged from the handle as felt a reaction time ago
        speed = min(1.0, (k - r.ins_k0) * dt / 0.2) * r.v_ins / r.pscale
        r.x = min(r.ws[1] - r.margin, min(r.x + speed * dt, r.out[V_P] + r.cap))
        r.v, r.a = speed, 0.0
    elif ph == WIGGLE:  # in and out along the axis: back by up to 2A, then push again
        t = (k - r.phase_k) * dt
        om, A_ = r.omega, r.amp
        r.x, r.v, r.a = r.base_x - A_ * (1.0 - math.cos(om * t)), -A_ * om * math.sin(om * t), -A_ * om * om * math.cos(om * t)
    else:
        r.v, r.a = 0.0, 0.0
    lead = r.x - x_m
    # the arm cannot pull harder than max_force_N
    r.hand_a1 = x_m + math.copysign(r.arm_lim / r.arm_k, lead) if r.arm_k * abs(lead) > r.arm_lim else r.x
    r.hand_f1 = r.ff_b * r.v + r.ff_m * r.a
    return _advance_ring(r, ring, True)
