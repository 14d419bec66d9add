"""Compiled (numba) kernels of the remote site's tick: the slave arm's Cartesian impedance law (see
:mod:`shared_control.sim.controller`), the bristle friction (:mod:`shared_control.sim.friction`), the
world's loop reads, and the whole physics and control tick in one call.

The 6x6 / 6x7 algebra runs in plain loops through a few small helpers (:func:`_mv`,
:func:`_mobility6`), without LAPACK or BLAS (a BLAS call costs more than these products) and with
one scratch block per call; the per-patch working values of the friction solve live in the patch
records (:data:`PATCH`) and its 6x6 matrices in the friction record (:data:`FRICTION`), so a tick
allocates almost nothing. The controller's parameters and state are one record (:data:`IMPEDANCE`,
a one-element structured array); :class:`~shared_control.sim.controller.CartesianImpedance`
exposes its fields as named views. :func:`world_step` is ``n`` whole ticks (``mj_step1``, arm 1's
joint targets, the impedance law, the bristle friction, ``mj_step2``) in one compiled call: it
calls MuJoCo's C functions through the addresses :mod:`shared_control.sim.controller` finds in the
library the Python bindings loaded (:func:`_call`), on arrays it rebuilds from their addresses in
one :data:`STEP_ARGS` record (:func:`_at`).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from llvmlite import ir
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

_f8, _i8 = np.float64, np.int64

#: The impedance controller's record: setpoint position [m], rotation (world), twist ``[v, w]``
#: [m/s, rad/s]; stiffness in use, target, largest change per tick [N/m, Nm/rad] (setpoint frame);
#: damping ratios and fixed damping [Ns/m, Nms/rad]; null-space stiffness, damping [Nm/rad, Nms/rad]
#: and posture [rad]; joint torque limits [Nm]; out: the commanded task wrench (world, at the control
#: point) [N, Nm]; 1 with the fixed damping, 0 with the damping-ratio design; state: the eigenvectors
#: of ``J M^-1 J^T`` of the last tick (the Jacobi warm start).
IMPEDANCE = np.dtype([
    ("x_d", _f8, 3), ("R_d", _f8, (3, 3)), ("v_d", _f8, 6),
    ("k_cur", _f8, 6), ("k_target", _f8, 6), ("k_step", _f8, 6), ("zeta", _f8, 6), ("damping", _f8, 6),
    ("k_null", _f8, 7), ("d_null", _f8, 7), ("q_null", _f8, 7), ("tau_max", _f8, 7),
    ("wrench", _f8, 6), ("use_damping", _i8), ("V", _f8, (6, 6)),
])

#: Smallest eigenvalue of ``J M^-1 J^T`` used when forming the task-space inertia (near a singularity
#: the inertia along the lost direction is capped at 1e6 kg instead of growing without bound).
EIG_MIN = 1e-6
_JACOBI_SWEEPS = 12


# ------------------------------------------------------------------------------------------ small algebra
@njit(cache=True, inline="always")
def _mv(A, x, out, d=None):  # pragma: no cover - compiled
    """``out = A x`` for ``A`` (r, c) (a transposed view gives ``A^T x``), summed in column order; with
    ``d`` (c,), ``out = A diag(d) x`` (each term ``A_ij d_j x_j``)."""
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j] if d is None else A[i, j] * d[j] * x[j]
        out[i] = s


@njit(cache=True, inline="always")
def _dot3(a, b):  # pragma: no cover - compiled
    """``a . b`` of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def _cross(a0, a1, a2, b):  # pragma: no cover - compiled
    """``a x b`` (a tuple) of the 3-vectors ``a = (a0, a1, a2)`` and ``b``."""
    return a1 * b[2] - a2 * b[1], a2 * b[0] - a0 * b[2], a0 * b[1] - a1 * b[0]


@njit(cache=True, inline="always")
def _in_plane(a0, a1, a2, n):  # pragma: no cover - compiled
    """``a - (a . n) n`` (a tuple): ``a`` projected onto the plane of the unit normal ``n``."""
    d = a0 * n[0] + a1 * n[1] + a2 * n[2]
    return a0 - d * n[0], a1 - d * n[1], a2 - d * n[2]


@njit(cache=True)
def _mobility6(jminv, jac, out):  # pragma: no cover - compiled
    """``out`` (6, 6) = J M^-1 J^T, the operational-space mobility Lambda^-1 (Khatib 1987), from
    ``jminv`` = J M^-1 and ``jac`` = J (6, n); symmetric by construction (upper triangle, mirrored)."""
    for i in range(6):
        for j in range(i, 6):
            s = 0.0
            for c in range(jac.shape[1]):
                s += jminv[i, c] * jac[j, c]
            out[i, j] = s
            out[j, i] = s


@njit(cache=True, inline="always")
def _rot(M, p, q, c, s):  # pragma: no cover - compiled
    """Columns ``p``, ``q`` of ``M`` turned by the plane rotation ``[[c, s], [-s, c]]`` (rows: pass ``M.T``)."""
    for k in range(M.shape[0]):
        mp, mq = M[k, p], M[k, q]
        M[k, p] = c * mp - s * mq
        M[k, q] = s * mp + c * mq


@njit(cache=True)
def sym_eig6(A, V, w):  # pragma: no cover - compiled
    """Eigen-decomposition of the symmetric 6x6 ``A = V diag(w) V^T`` by cyclic Jacobi rotations.

    ``V`` (6, 6) holds a starting basis on entry (the previous tick's, so one or two sweeps
    suffice) and the eigenvectors on exit; ``A`` is overwritten. Golub & Van Loan, *Matrix
    Computations*, 4th ed., alg. 8.5.3 (two-sided rotations, Rutishauser's stable formulas).
    """
    B = np.empty((6, 6))  # B = A V, then A <- V^T B (upper triangle, mirrored)
    for j in range(6):
        _mv(A, V[:, j], B[:, j])
    for j in range(6):
        _mv(V.T, B[:, j], A[:, j])
    scale = 0.0
    for i in range(6):
        scale += A[i, i] * A[i, i]
        for j in range(i + 1, 6):
            A[j, i] = A[i, j]
    for _ in range(_JACOBI_SWEEPS):
        off = 0.0
        for p in range(5):
            for q in range(p + 1, 6):
                off += A[p, q] * A[p, q]
        if off <= 1e-30 * scale:
            break
        for p in range(5):
            for q in range(p + 1, 6):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                tau = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if tau >= 0.0 else -1.0) / (abs(tau) + np.sqrt(1.0 + tau * tau))
                c = 1.0 / np.sqrt(1.0 + t * t)
                _rot(A, p, q, c, t * c)
                _rot(A.T, p, q, c, t * c)
                _rot(V, p, q, c, t * c)
    for i in range(6):
        w[i] = A[i, i]


@njit(cache=True, inline="always")
def _eig_apply(V, w, x, t, out, half, d=None):  # pragma: no cover - compiled
    """``out = V diag(w)^-p V^T x`` (6,) with ``p = 1/2`` when ``half``, else 1 (with ``d`` (6,), ``V^T diag(d) x``):
    ``Lambda^1/2 x`` or ``Lambda x`` for ``Lambda^-1 = V diag(w) V^T``; ``t`` (6,) scratch."""
    _mv(V.T, x, t, d)
    for i in range(6):
        t[i] /= np.sqrt(w[i]) if half else w[i]
    _mv(V, t, out)


@njit(cache=True)
def _spd_inv6(A, out):  # pragma: no cover - compiled
    """``out = A^-1`` for the symmetric positive definite 6x6 ``A`` by Cholesky ``A = L L^T`` (``L``
    overwrites ``A``'s lower triangle); False (``out`` untouched) if ``A`` is not positive definite."""
    for j in range(6):  # column j of L: s = A_ij - sum_k<j L_ik L_jk; L_jj = sqrt(s), L_ij = s / L_jj (i > j)
        for i in range(j, 6):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            if i == j and s <= 0.0:
                return False
            A[i, j] = np.sqrt(s) if i == j else s / A[j, j]
    for c in range(6):  # L y = e_c, then L^T x = y, in column c of out
        for i in range(6):
            s = 1.0 if i == c else 0.0
            for k in range(i):
                s -= A[i, k] * out[k, c]
            out[i, c] = s / A[i, i]
        for i in range(5, -1, -1):
            s = out[i, c]
            for k in range(i + 1, 6):
                s -= A[k, i] * out[k, c]
            out[i, c] = s / A[i, i]
    return True


@njit(cache=True)
def _solve3(A, b, x):  # pragma: no cover - compiled
    """``x = A^-1 b`` for a 3x3 ``A`` (Cramer's rule; ``A = I + dt D G`` is well conditioned)."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    x[0] = (b[0] * c00 + A[0, 1] * (A[1, 2] * b[2] - b[1] * A[2, 2]) + A[0, 2] * (b[1] * A[2, 1] - A[1, 1] * b[2])) / det
    x[1] = (A[0, 0] * (b[1] * A[2, 2] - A[1, 2] * b[2]) + b[0] * c01 + A[0, 2] * (A[1, 0] * b[2] - b[1] * A[2, 0])) / det
    x[2] = (A[0, 0] * (A[1, 1] * b[2] - b[1] * A[2, 1]) + A[0, 1] * (b[1] * A[2, 0] - A[1, 0] * b[2]) + b[0] * c02) / det


@njit(cache=True)
def rotation_log(R, out):  # pragma: no cover - compiled
    """Axis-angle vector ``out`` (3,) of the rotation matrix ``R`` (3, 3)."""
    # theta = atan2(sin, cos) is well conditioned at every angle (arccos is not near 0 and pi)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    s2 = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)  # 2 sin(theta)
    theta = np.arctan2(0.5 * s2, c)
    if theta > np.pi - 1e-6:
        # near pi the antisymmetric part vanishes; the symmetric part is c I + (1 - c) n n^T, so its
        # column i with the largest diagonal, less c I, is n_i (1 - c) n
        i = 0 if R[0, 0] >= max(R[1, 1], R[2, 2]) else (1 if R[1, 1] >= R[2, 2] else 2)
        for j in range(3):
            out[j] = 0.5 * (R[i, j] + R[j, i])
        out[i] = R[i, i] - c
        n = np.sqrt(_dot3(out, out))
        s = 1.0 if v0 * out[0] + v1 * out[1] + v2 * out[2] >= 0 else -1.0
        for j in range(3):
            out[j] = s * theta * out[j] / n
        return
    k = 0.5 + theta * theta / 12.0 if theta < 1e-4 else theta / s2
    out[0], out[1], out[2] = k * v0, k * v1, k * v2


@njit(cache=True)
def impedance_torque(jac, jminv, dof0, qpos, qvel, qpos0, bias, x, xmat, P, tau_out):  # pragma: no cover
    """Joint torques ``tau_out`` (7,) of the Cartesian impedance law for one arm.

    ``jac`` (6, nv) is the control point's Jacobian ``[Jp; Jr]`` (``mj_jacSite``), ``jminv`` (6, nv)
    ``J M^-1`` (``mj_solveM``); the arm's joints start at dof ``dof0`` and qpos address ``qpos0`` of
    the full ``qpos``, ``qvel``, ``bias`` (``qfrc_bias``). ``x`` (3,), ``xmat`` (9,) the control
    point's pose; ``P`` (1,) :data:`IMPEDANCE`. Updates the stiffness in use (bounded rate), the
    commanded wrench and the eigenvector warm start in ``P``.
    """
    c0 = P[0]
    J, A, qd = jac[:, dof0:dof0 + 7], jminv[:, dof0:dof0 + 7], qvel[dof0:dof0 + 7]
    Rd, V, k, F = c0.R_d, c0.V, c0.k_cur, c0.wrench
    buf = np.empty((15, 6))  # scratch: nine rows, then Li
    e, ev, w, t, sv, lev, tmp, y, g, Li = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6], buf[7], buf[8], buf[9:]
    m3, tau0 = np.empty((3, 3)), np.empty(7)
    # Lambda^-1 = J M^-1 J^T (Khatib 1987), eigen-decomposed: Lambda = V diag(1/w) V^T (V: the warm start)
    _mobility6(A, J, Li)
    sym_eig6(Li, V, w)
    for i in range(6):
        w[i] = max(w[i], EIG_MIN)
        # stiffness moves towards its target at a bounded rate
        k[i] += min(c0.k_step[i], max(-c0.k_step[i], c0.k_target[i] - k[i]))
    # pose error (world): x_d - x and log(R_d R^T)
    R = xmat.reshape(3, 3)
    for i in range(3):
        _mv(R, Rd[i], m3[i])
        e[i] = c0.x_d[i] - x[i]
    rotation_log(m3, e[3:6])
    # velocity error with the setpoint twist fed forward
    _mv(J, qd, ev)
    for r in range(6):
        ev[r] = c0.v_d[r] - ev[r]
    # F = K e + D ev, K = blockdiag(Rd diag(k) Rd^T); both applied as Rd (diag (Rd^T v))
    use_fixed = c0.use_damping != 0
    le, lv, ka = m3[0], m3[1], m3[2]
    for o in (0, 3):
        _mv(Rd.T, e[o:o + 3], le)
        _mv(Rd.T, ev[o:o + 3], lv)
        for a in range(3):
            ka[a] = k[o + a] * le[a]
            if use_fixed:
                ka[a] += c0.damping[o + a] * lv[a]
        _mv(Rd, ka, F[o:o + 3])
        for a in range(3):  # S ev, S = K^1/2 (below)
            lv[a] = np.sqrt(k[o + a]) * lv[a]
        _mv(Rd, lv, sv[o:o + 3])
    if not use_fixed:
        # factorization design (Albu-Schaeffer, Ott, Frese & Hirzinger, ICRA 2003):
        # D = L Z S + S Z L, L = Lambda^1/2 = V diag(w^-1/2) V^T, S = K^1/2, Z = diag(zeta)
        _eig_apply(V, w, ev, t, lev, True)  # L ev
        _eig_apply(V, w, sv, t, tmp, True, c0.zeta)  # L Z (S ev)
        for i in range(6):
            F[i] += tmp[i]
        for o in (0, 3):  # S Z (L ev)
            _mv(Rd.T, lev[o:o + 3], lv, c0.zeta[o:o + 3])
            for a in range(3):
                lv[a] = np.sqrt(k[o + a]) * lv[a]
            _mv(Rd, lv, le)
            for i in range(3):
                F[o + i] += le[i]
    # tau = J^T F + (I - J^T Lambda J M^-1) tau0 + bias, tau0 = Kn (qn - q) - Dn qd
    for c in range(7):
        tau0[c] = c0.k_null[c] * (c0.q_null[c] - qpos[qpos0 + c]) - c0.d_null[c] * qd[c]
    _mv(A, tau0, y)
    _eig_apply(V, w, y, t, g, False)  # g = F - Lambda y
    for i in range(6):
        g[i] = F[i] - g[i]
    for c in range(7):
        s = tau0[c] + bias[dof0 + c]
        for r in range(6):
            s += J[r, c] * g[r]
        tau_out[c] = min(c0.tau_max[c], max(-c0.tau_max[c], s))


@njit(cache=True)
def is_rigid_transform(T, tol):  # pragma: no cover - compiled
    """True when ``T`` (4, 4) is finite, its rotation orthonormal to ``tol`` with det +1, last row 0 0 0 1."""
    for i in range(4):
        for j in range(4):
            e = 1.0 if i == j else 0.0  # the identity's entry: the last row's, the columns' dot products'
            if not np.isfinite(T[i, j]) or (i == 3 and T[i, j] != e):
                return False
            if i < 3 and j < 3 and abs(_dot3(T[:3, i], T[:3, j]) - e) > tol:
                return False
    det = _dot3(T[0], _cross(T[1, 0], T[1, 1], T[1, 2], T[2]))  # row 0 . (row 1 x row 2)
    return abs(det - 1.0) <= tol


@njit(cache=True)
def support_to_wrench(f_s, t_s, R_s, p_s, weight, com, point, out):  # pragma: no cover - compiled
    """Wrench on the supported object's partner from a support F/T sensor, about ``point`` (world).

    ``f_s``, ``t_s`` (3,) are the parent's force and torque on the body (sensor frame ``R_s``, row-
    major (9,), at ``p_s``); the body is at rest under its ``weight`` (3,) applied at ``com``. What
    the body receives from its other contacts is ``-(f + weight)``, so its partner receives
    ``f + weight`` and, about ``p_s``, ``t + (com - p_s) x weight``; moved to ``point``.
    """
    f, t, R = np.empty(3), np.empty(3), R_s.reshape(3, 3)
    _mv(R, f_s, f)
    _mv(R, t_s, t)
    c = _cross(com[0] - p_s[0], com[1] - p_s[1], com[2] - p_s[2], weight)
    for i in range(3):
        out[i] = f[i] = f[i] + weight[i]
        t[i] += c[i]
    r0, r1, r2 = p_s[0] - point[0], p_s[1] - point[1], p_s[2] - point[2]
    out[3] = t[0] + r1 * f[2] - r2 * f[1]
    out[4] = t[1] + r2 * f[0] - r0 * f[2]
    out[5] = t[2] + r0 * f[1] - r1 * f[0]


@njit(cache=True)
def load_setpoint(T, twist, tol, P):  # pragma: no cover - compiled
    """Validate ``T`` (4, 4) and ``twist`` (6,) and write them into the controller's record ``P`` (1,)
    :data:`IMPEDANCE`; False (and ``P`` untouched) if invalid."""
    if not is_rigid_transform(T, tol):
        return False
    for i in range(6):
        if not np.isfinite(twist[i]):
            return False
    c = P[0]
    c.x_d[:] = T[:3, 3]
    c.R_d[:, :] = T[:3, :3]
    c.v_d[:] = twist
    return True


# layout of the constant vector of loop_signals (indices stored as floats)
Q_ADR_F, Q_ADR_T, Q_FLANGE, Q_TIP, Q_PEG, Q_TIP_BODY, Q_ROOT, Q_WEIGHT = 0, 1, 2, 3, 4, 5, 6, 7
Q_SIZE = 10


@njit(cache=True)
def loop_signals(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, ft, cmd, twist):  # pragma: no cover
    """The teleoperation loop's three per-tick reads in one call, each into a (6,) array.

    ``ft``: the environment wrench on the peg from the flange sensor, weight removed (world, about
    the tip), the same operations as :meth:`World.contact_wrench_from_flange`; ``cmd``: the commanded
    task wrench ``P[0].wrench`` (:data:`IMPEDANCE`); ``twist``: the peg tip's twist ``[v, w]`` (world), the operations of
    MuJoCo's ``mj_objectVelocity`` (site, world axes): the body's ``cvel`` ``[w, v]`` taken at
    ``subtree_com`` of its root and moved to the site, ``v - (p - c) x w``. ``sd`` etc. are MjData's
    ``sensordata``, ``site_xpos``, ``site_xmat``, ``xipos``, ``cvel``, ``subtree_com``; ``Q`` the constant
    vector (``Q_*`` layout: sensor addresses, site and body ids, the peg's weight).
    """
    af, at = int(Q[Q_ADR_F]), int(Q[Q_ADR_T])
    fl, tip, peg = int(Q[Q_FLANGE]), int(Q[Q_TIP]), int(Q[Q_PEG])
    support_to_wrench(sd[af:af + 3], sd[at:at + 3], site_xmat[fl], site_xpos[fl], Q[Q_WEIGHT:Q_WEIGHT + 3],
                      xipos[peg], site_xpos[tip], ft)
    for i in range(6):
        ft[i] = -ft[i]
    cmd[:] = P[0].wrench
    b, r = int(Q[Q_TIP_BODY]), int(Q[Q_ROOT])
    p = site_xpos[tip]
    c = _cross(p[0] - subtree_com[r, 0], p[1] - subtree_com[r, 1], p[2] - subtree_com[r, 2], cvel[b])
    for i in range(3):
        twist[i], twist[3 + i] = cvel[b, 3 + i] - c[i], cvel[b, i]


# ------------------------------------------------------------------------------------------ MuJoCo's C API
# Calls of MuJoCo's C functions by address (``mjModel*``, ``mjData*`` as integers: the bindings'
# ``_address``) and arrays rebuilt from addresses; the addresses are runtime arguments, so the
# kernels that use them stay cacheable.
_I8P = ir.IntType(8).as_pointer()


@intrinsic
def _voidptr(typingctx, addr):
    """The integer ``addr`` as a ``void*``."""
    def codegen(context, builder, sig, args):
        return builder.inttoptr(args[0], _I8P)
    return types.voidptr(types.int64), codegen


@njit(cache=True)
def _at(addr, shape, dtype):  # pragma: no cover - compiled
    """The C-contiguous array of ``shape`` and ``dtype`` (a scalar type or a record dtype) at address ``addr``."""
    return carray(_voidptr(addr), shape, dtype)


@intrinsic
def _call(typingctx, fn, m, d, *args):
    """``fn(m, d, ...)``, a ``void (const mjModel*, mjData*, ...)`` C function: each further argument an
    array (passed as ``mjtNum*``, C-contiguous float64) or an integer (passed as ``int``); e.g.
    ``mj_step1(m, d)``, ``mj_jacSite(m, d, jacp, jacr, site)``, ``mj_forwardSkip(m, d, stage, skip)``."""
    def codegen(context, builder, sig, llargs):
        vals, tys = [builder.inttoptr(llargs[1], _I8P), builder.inttoptr(llargs[2], _I8P)], [_I8P, _I8P]
        for ty, v in zip(sig.args[3], cgutils.unpack_tuple(builder, llargs[3]), strict=True):
            if isinstance(ty, types.Array):
                tys.append(ir.DoubleType().as_pointer())
                vals.append(builder.bitcast(context.make_array(ty)(context, builder, v).data, tys[-1]))
            else:
                tys.append(ir.IntType(32))
                vals.append(builder.trunc(v, tys[-1]))
        builder.call(builder.inttoptr(llargs[0], ir.FunctionType(ir.VoidType(), tys).as_pointer()), vals)
        return context.get_dummy_value()
    return types.void(types.int64, types.int64, types.int64, types.StarArgTuple(args)), codegen


@intrinsic
def _setjmp(typingctx, buf):
    """C's ``_setjmp(buf)`` (``buf`` the address of a ``jmp_buf``): 0 now, 1 when :func:`_longjmp` comes back."""
    def codegen(context, builder, sig, args):
        fnty = ir.FunctionType(ir.IntType(32), [_I8P])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "_setjmp")
        fn.attributes.add("returns_twice")
        return builder.sext(builder.call(fn, [builder.inttoptr(args[0], _I8P)]), ir.IntType(64))
    return types.int64(types.int64), codegen


@intrinsic
def _longjmp(typingctx, buf):
    """C's ``_longjmp(buf, 1)``: back to the :func:`_setjmp` that filled ``buf``; does not return."""
    def codegen(context, builder, sig, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, ir.IntType(32)])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "_longjmp")
        fn.attributes.add("noreturn")
        builder.call(fn, [builder.inttoptr(args[0], _I8P), ir.Constant(ir.IntType(32), 1)])
        return context.get_dummy_value()
    return types.void(types.int64), codegen


#: The addresses :func:`world_step` calls (``CartesianImpedance.step_args``): MuJoCo's functions, the
#: model and data, the control site, the arm's first dof and qpos address; ``mjSTAGE_VEL``; and where
#: the bristle tick reads MuJoCo's variable-size results (byte offsets,
#: :func:`shared_control.sim.controller.mujoco_data_layout`): ``ncon``, ``nefc`` and the pointers
#: ``contact``, ``efc_force``, ``efc_R`` in ``mjData``; ``sizeof(mjContact)`` and its fields ``pos``,
#: ``frame``, ``geom``, ``efc_address`` (0 everywhere when the layout is unknown: no bristle tick).
C_API = np.dtype([(name, _i8) for name in (
    "step1", "step2", "jac_site", "solve_m", "m", "d", "site", "dof0", "qpos0", "forward_skip", "stage_vel", "d_ncon",
    "d_nefc", "d_contact", "d_efc_force", "d_efc_R", "con_size", "con_pos", "con_frame", "con_geom", "con_efc")])


# ------------------------------------------------------------------------------------------ friction
# The bristle friction of :mod:`shared_control.sim.friction` (equations and sources there).

#: One friction patch: the contacts of one (moving geom, fixed geom) pair; world frame, SI units.
#: ``active`` 1 when the pair had contacts on the last tick; ``z`` (3,) the translational bristle
#: deflection [m] (in the tangent plane) and ``theta`` the torsional one about the normal [rad];
#: ``f`` (3,) the friction force [N] and ``m`` the torsional moment about the normal [N m] applied on
#: the moving body; ``c_rel`` (3,) the force-weighted centre less the reference point [m]; ``n`` (3,)
#: the unit normal from the fixed geom into the moving one; ``r`` the torsional radius [m] (0: no
#: torsional friction); ``fn`` the normal force [N]; ``stick`` 1 stuck (inside the cone), 0 sliding
#: at mu fn; ``ncon`` the contacts in the patch. The solve's working values of the tick (patch
#: coordinates t1, t2, r n): ``fn0`` the pre-solve's normal force [N], ``wsum`` the sum of the
#: contacts' weights (their normal forces, 1e-12 at least), ``c`` (3,) the centre [m], ``first``
#: the first contact (its frame gives t1), ``T`` (2, 3) the tangents t1, t2, ``S`` (3, 6) the slip
#: directions as unit wrenches about the reference point, ``AS`` (3, 6) ``A6 S^T`` row by row,
#: ``G`` (3, 3) ``S A6 S^T``, ``NQ`` (6,) ``sum_i w_i / R_i`` (the normal force falls by ``NQ .``
#: the change of acceleration), ``Z``, ``F`` (3,) the bristle and the friction under trial, ``sep``
#: 1 when the patch separates (no normal force: its rows left the mobility).
PATCH = np.dtype([
    ("active", _i8), ("z", _f8, 3), ("theta", _f8), ("f", _f8, 3), ("m", _f8), ("c_rel", _f8, 3), ("n", _f8, 3),
    ("r", _f8), ("fn", _f8), ("stick", _i8), ("ncon", _i8),
    ("fn0", _f8), ("wsum", _f8), ("c", _f8, 3), ("first", _i8), ("T", _f8, (2, 3)), ("S", _f8, (3, 6)),
    ("AS", _f8, (3, 6)), ("G", _f8, (3, 3)), ("NQ", _f8, 6), ("Z", _f8, 3), ("F", _f8, 3), ("sep", _i8),
])

#: The friction block: parameters; ``w_applied`` (6,) the friction wrench on body a about the
#: reference point ``[f, tau]`` (world) of the last tick; out: ``sweeps`` (Gauss-Seidel sweeps of the
#: last solve, all passes) and ``npatch`` (patches in contact); the solve's working values: ``Lam``
#: (Lambda), ``H`` (the Hessian), ``A6 = H^-1`` (6, 6), the twists ``V``, ``Vp`` (now, and as the
#: pre-solve predicts) and ``Y`` (the twist change per dt of the forces under trial) (6,).
FRICTION = np.dtype([
    ("mu", _f8), ("sigma0", _f8), ("zeta", _f8), ("dt", _f8), ("r_min", _f8), ("tol", _f8), ("max_sweeps", _i8),
    ("body_a", _i8), ("body_b", _i8), ("nb", _i8), ("w_applied", _f8, 6), ("sweeps", _i8), ("npatch", _i8),
    ("Lam", _f8, (6, 6)), ("H", _f8, (6, 6)), ("A6", _f8, (6, 6)), ("V", _f8, 6), ("Vp", _f8, 6), ("Y", _f8, 6),
])


@njit(cache=True)
def _relax(p):  # pragma: no cover - compiled
    """Patch ``p`` out of contact: its bristle relaxed, nothing applied."""
    p.active, p.theta, p.m, p.fn, p.r = 0, 0.0, 0.0, 0.0, 0.0
    p.z[:] = 0.0
    p.f[:] = 0.0


@njit(cache=True)
def bristle_release(frs, patches, xfrc):  # pragma: no cover - compiled
    """No contact: every bristle relaxed, nothing applied (the applied wrench and both bodies' ``xfrc`` rows
    zeroed, no patches, no sweeps); ``frs`` the (1,) array of the :data:`FRICTION` record."""
    fr = frs[0]
    for s in range(patches.shape[0]):
        _relax(patches[s])
    fr.w_applied[:] = 0.0
    xfrc[fr.body_a, :] = 0.0
    xfrc[fr.body_b, :] = 0.0
    fr.npatch, fr.sweeps = 0, 0


@njit(cache=True)
def bristle_friction(frs, patches, slots, ncon, con_geom, con_pos, con_frame, con_efc, efc_force, efc_R, qvel, qacc,
                     qacc_warmstart, jac, jminv, ref, xipos, xfrc):  # pragma: no cover - compiled
    """One tick of bristle friction between body a (moving) and body b (fixed); see :mod:`shared_control.sim.friction`.

    Call after MuJoCo's constraint solve of this tick with last tick's friction still in ``xfrc``
    (the pre-solve: ``efc_force`` the normal forces, ``qacc`` the accelerations). ``slots`` (2, ngeom)
    maps a geom to its index among body a's (row 0) / body b's (row 1) colliding geoms (-1: neither);
    ``con_*`` the contact list's ``geom`` (n, 2), ``pos`` (n, 3), ``frame`` (n, 9) and
    ``efc_address`` (n,) for its first ``ncon`` rows (condim 1: one normal row each; an empty
    ``efc_address`` when every contact of the model has condim 1: its rows are then the last
    ``ncon`` of ``efc_force``, in contact order); ``qvel``, ``qacc``,
    ``qacc_warmstart`` MuJoCo's (nv,) arrays; ``jac`` (6, nv) ``[Jp; Jr]`` of body a at the reference
    point ``ref`` (3,), ``jminv`` (6, nv) ``jac M^-1``; ``xipos`` the bodies' centres of mass. Steps: (1) each bristle moves
    by the displacement that happened on the last tick (``dt`` times the velocity ``qvel`` now at
    last tick's centre), is projected onto the new tangent plane and clipped to the cone; (2) the
    patches of this tick (force-weighted centre, normal, torsional radius); (3) block Gauss-Seidel
    over the patches of the backward-Euler stick trial with the constrained mobility, sliding at
    ``mu fn`` where the trial leaves the cone, ``fn`` the normal force the solve will give with the
    friction under trial (its linear response ``fn - N_q . dacc``), repeated with the mobility
    recomputed without a patch that this takes to zero normal force (the active set: it separates);
    (4) the friction wrench into ``xfrc`` (body a) and its reaction (body b). Writes the patch
    records, ``fr.w_applied``, ``fr.sweeps`` (over all passes), ``fr.npatch``;
    ``qacc_warmstart`` gets the pre-solve's ``qacc`` (the next solve starts there). ``frs`` is the (1,)
    array of the :data:`FRICTION` record (an array passes to compiled code faster than a record).
    """
    fr = frs[0]
    off = efc_force.shape[0] - ncon if con_efc.shape[0] == 0 else -1
    dt, mu, s0, nslot = fr.dt, fr.mu, fr.sigma0, patches.shape[0]
    V, Vp, Y, H, A6 = fr.V, fr.Vp, fr.Y, fr.H, fr.A6
    # twist of body a at ref now, and the one the pre-solve predicts for the end of the tick
    _mv(jac, qvel, V)
    _mv(jac, qvel + dt * qacc, Vp)
    qacc_warmstart[:] = qacc
    # (1) the bristles of last tick's patches move with the body
    for s in range(nslot):
        p = patches[s]
        if p.active != 0:
            cr = p.c_rel
            p.z[0] += dt * (V[0] + V[4] * cr[2] - V[5] * cr[1])
            p.z[1] += dt * (V[1] + V[5] * cr[0] - V[3] * cr[2])
            p.z[2] += dt * (V[2] + V[3] * cr[1] - V[4] * cr[0])
            p.theta += dt * _dot3(p.n, V[3:])
        p.ncon, p.fn0, p.wsum, p.r = 0, 0.0, 0.0, 0.0
        p.c[:] = 0.0
        p.n[:] = 0.0
    # (2) this tick's patches: each contact's slot, its normal turned into body a; the contacts with
    # force as unit normal wrenches about ref (into body a) with 1 / R (0: not in the mobility)
    cs, cf, Wc = np.full(ncon, -1, dtype=np.int64), np.zeros(ncon), np.zeros((ncon, 7))  # slot, weight, wrench
    for i in range(ncon):
        ia, ib, sgn = slots[0, con_geom[i, 1]], slots[1, con_geom[i, 0]], 1.0
        if ia < 0 or ib < 0:  # geom1 of body a: the normal points from geom1 to geom2, out of body a
            ia, ib, sgn = slots[0, con_geom[i, 0]], slots[1, con_geom[i, 1]], -1.0
            if ia < 0 or ib < 0:
                continue
        cs[i] = s = ia * fr.nb + ib
        a = off + i if off >= 0 else con_efc[i]
        f = max(0.0, efc_force[a])
        w = cf[i] = f if f > 0.0 else 1e-12  # a patch without force: the plain mean
        p = patches[s]
        p.fn0 += f
        p.wsum += w
        for k in range(3):
            Wc[i, k] = sgn * con_frame[i, k]
            p.c[k] += w * con_pos[i, k]
            p.n[k] += w * Wc[i, k]
        if p.ncon == 0:
            p.first = i
        p.ncon += 1
        Wc[i, 3], Wc[i, 4], Wc[i, 5] = _cross(con_pos[i, 0] - ref[0], con_pos[i, 1] - ref[1], con_pos[i, 2] - ref[2], Wc[i])
        Wc[i, 6] = 1.0 / efc_R[a] if efc_force[a] > 0.0 else 0.0
    # per patch: centre, normal, tangent basis (t1 from the first contact's frame, t2 = n x t1), torsional
    # radius, the rows S (as wrenches about ref), the bristle in this tick's patch coordinates clipped to the
    # cone and the warm start from last tick's force (both zero for a patch new in contact: out of contact, a
    # patch is relaxed)
    act = np.empty(nslot, dtype=np.int64)  # the slots in contact
    npatch, zmax = 0, mu / s0
    for s in range(nslot):
        p = patches[s]
        if p.ncon == 0:
            _relax(p)
            continue
        act[npatch] = s
        npatch += 1
        n, t1, t2, S, Z, F = p.n, p.T[0], p.T[1], p.S, p.Z, p.F
        nn = np.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
        for k in range(3):
            p.c[k] /= p.wsum
            n[k] /= nn
        a0, a1, a2 = _in_plane(con_frame[p.first, 3], con_frame[p.first, 4], con_frame[p.first, 5], n)
        na = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        t1[0], t1[1], t1[2] = a0 / na, a1 / na, a2 / na
        t2[0], t2[1], t2[2] = _cross(n[0], n[1], n[2], t1)
        for i in range(ncon):  # torsional radius: sum_j fn_j |p_j - c|_t / fn (the moment arm of a full rotational slip)
            if cs[i] == s:
                e0, e1, e2 = _in_plane(con_pos[i, 0] - p.c[0], con_pos[i, 1] - p.c[1], con_pos[i, 2] - p.c[2], n)
                p.r += cf[i] * np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) / p.wsum
        if p.r < fr.r_min:
            p.r = 0.0
        for j in range(2):
            S[j, :3] = p.T[j]
            S[j, 3], S[j, 4], S[j, 5] = _cross(p.c[0] - ref[0], p.c[1] - ref[1], p.c[2] - ref[2], p.T[j])
        S[2, :3] = 0.0
        for k in range(3):
            S[2, 3 + k] = p.r * n[k]
        p.z[0], p.z[1], p.z[2] = _in_plane(p.z[0], p.z[1], p.z[2], n)
        if p.r == 0.0:
            p.theta = 0.0
        zt = np.sqrt(p.z[0] ** 2 + p.z[1] ** 2 + p.z[2] ** 2 + (p.r * p.theta) ** 2)
        if zt > zmax:
            p.z[:] *= zmax / zt
            p.theta *= zmax / zt
        for j in range(2):
            Z[j], F[j] = _dot3(p.z, p.T[j]), _dot3(p.f, p.T[j])
        Z[2], F[2] = (p.r * p.theta, p.m / p.r) if p.r > 0.0 else (0.0, 0.0)
        p.sep, p.stick, p.fn = 0, 1, p.fn0
    if npatch == 0:  # contacts, none of them between a and b: nothing to apply
        bristle_release(frs, patches, xfrc)
        return
    act = act[:npatch]
    # constrained mobility of body a at ref: A6 = (Lambda + N^T R^-1 N)^-1, Lambda = (J M^-1 J^T)^-1
    _mobility6(jminv, jac, H)
    if not _spd_inv6(H, fr.Lam):
        _mobility6(jminv, jac, H)
        for i in range(6):  # a singular chain: treat the lost directions as very heavy
            H[i, i] += 1e-9
        _spd_inv6(H, fr.Lam)
    v3 = np.empty((6, 3))  # scratch: Dg, rhs, x, then Mx (3, 3)
    Dg, rhs, x, Mx = v3[0], v3[1], v3[2], v3[3:]
    sweeps = 0
    # active set: solve; a patch whose normal force the friction under trial takes to zero separates, its
    # normal rows leave the constrained mobility and the friction is solved again (at most one pass per patch)
    for _apass in range(npatch + 1):
        H[:, :] = fr.Lam
        for s in act:
            patches[s].NQ[:] = 0.0
        for i in range(ncon):
            ir = Wc[i, 6]
            if ir != 0.0 and patches[cs[i]].sep == 0:
                NQ = patches[cs[i]].NQ
                for j in range(6):
                    NQ[j] += ir * Wc[i, j]
                    for k in range(6):
                        H[j, k] += ir * Wc[i, j] * Wc[i, k]
        _spd_inv6(H, A6)
        # Y = A6 (W - W_applied): the twist change (per dt) of the forces under trial
        _mv(A6, fr.w_applied, Y)
        for r in range(6):
            Y[r] = -Y[r]
        for s in act:
            p = patches[s]
            for j in range(3):
                _mv(A6, p.S[j], p.AS[j])
                _mv(p.S, p.AS[j], p.G[:, j])
                for r in range(6):
                    Y[r] += p.AS[j, r] * p.F[j]
        for _sweep in range(fr.max_sweeps):
            sweeps += 1
            change = 0.0
            for s in act:
                p = patches[s]
                S, AS, G, Z, F = p.S, p.AS, p.G, p.Z, p.F
                x[:] = 0.0
                if p.sep == 1:
                    p.fn, p.stick = 0.0, 0
                else:
                    # the normal force as the solve will give it with the friction under trial (its linear response)
                    fnq = p.fn0
                    for r in range(6):
                        fnq -= p.NQ[r] * Y[r]
                    p.fn = fnq = max(0.0, fnq)
                    k_b, fmax = s0 * fnq, mu * fnq
                    gt = G[0, 0] + G[1, 1]
                    m_t = 2.0 / gt if gt > 1e-12 else 1e12
                    m_r = 1.0 / G[2, 2] if G[2, 2] > 1e-12 else 1e12
                    c_t = 2.0 * fr.zeta * np.sqrt(k_b * m_t)
                    Dg[0], Dg[1], Dg[2] = k_b * dt + c_t, k_b * dt + c_t, k_b * dt + 2.0 * fr.zeta * np.sqrt(k_b * m_r)
                    # (I + dt Dg G) x = -(k Z + Dg b), b the patch velocity predicted without this patch's own
                    # trial force; without torsion (r = 0) the rows S[2] and so G's row and column 2 are zero,
                    # and the third direction decouples with x[2] = 0
                    for i in range(3):
                        b = 0.0
                        for r in range(6):
                            b += S[i, r] * (Vp[r] + dt * Y[r])
                        for j in range(3):
                            b -= dt * G[i, j] * F[j]
                            Mx[i, j] = (1.0 if i == j else 0.0) + dt * Dg[i] * G[i, j]
                        rhs[i] = -(k_b * Z[i] + Dg[i] * b)
                    _solve3(Mx, rhs, x)
                    fm = np.sqrt(_dot3(x, x))
                    p.stick = 1 if fm <= fmax else 0
                    if fm > fmax:  # radial return onto the cone: the trial's direction, mu fn
                        x[:] *= fmax / fm if fm > 0.0 else 0.0
                for j in range(3):
                    dF = x[j] - F[j]
                    if dF != 0.0:
                        change = max(change, abs(dF))
                        for r in range(6):
                            Y[r] += AS[j, r] * dF
                        F[j] = x[j]
            if change <= fr.tol:
                break
        more = False
        for s in act:
            p = patches[s]
            if p.sep == 0 and p.fn0 > 0.0 and p.fn <= 0.0:
                p.sep, more = 1, True
        if not more:
            break
    # (4) the wrench on body a about ref, into xfrc at the centres of mass; the records
    W = fr.w_applied
    W[:] = 0.0
    for s in act:
        p = patches[s]
        p.m, p.active = p.F[2] * p.r, 1
        for j in range(3):  # j: the world axis of f and c_rel, the patch coordinate of F
            p.f[j] = p.F[0] * p.T[0, j] + p.F[1] * p.T[1, j]
            p.c_rel[j] = p.c[j] - ref[j]
            for r in range(6):
                W[r] += p.S[j, r] * p.F[j]
    for body, sgn in ((fr.body_a, 1.0), (fr.body_b, -1.0)):
        d0, d1, d2 = ref[0] - xipos[body, 0], ref[1] - xipos[body, 1], ref[2] - xipos[body, 2]
        xfrc[body, :3] = sgn * W[:3]
        xfrc[body, 3] = sgn * (W[3] + d1 * W[2] - d2 * W[1])
        xfrc[body, 4] = sgn * (W[4] + d2 * W[0] - d0 * W[2])
        xfrc[body, 5] = sgn * (W[5] + d0 * W[1] - d1 * W[0])
    fr.sweeps, fr.npatch = sweeps, npatch


@njit(cache=True)
def _bristle_tick(a, frs, patches, slots, on, qvel, qacc, qwarm, jac, jminv, ref, xipos, xfrc):  # pragma: no cover
    """The bristle friction's part of a tick, what :meth:`BristleFriction.step` does through the bindings: with
    contacts, ``mj_forwardSkip(m, d, mjSTAGE_VEL, 1)`` (the pre-solve) and :func:`bristle_friction` on MuJoCo's
    contact list and constraint rows read through the ``C_API`` record ``a`` (copied into small contiguous
    arrays); without, :func:`bristle_release` once after the last contact tick. ``on`` (1,): 1 after a
    contact tick."""
    ncon = int(_at(a.d + a.d_ncon, 1, np.int32)[0])
    if ncon > 0:
        _call(a.forward_skip, a.m, a.d, a.stage_vel, 1)
        nefc = int(_at(a.d + a.d_nefc, 1, np.int32)[0])
        base = _at(a.d + a.d_contact, 1, np.int64)[0]
        geom, efc = np.empty((ncon, 2), dtype=np.int32), np.empty(ncon, dtype=np.int32)
        pos, frame = np.empty((ncon, 3)), np.empty((ncon, 9))
        for i in range(ncon):
            c = base + i * a.con_size
            geom[i] = _at(c + a.con_geom, 2, np.int32)
            efc[i] = _at(c + a.con_efc, 1, np.int32)[0]
            pos[i] = _at(c + a.con_pos, 3, np.float64)
            frame[i] = _at(c + a.con_frame, 9, np.float64)
        force = _at(_at(a.d + a.d_efc_force, 1, np.int64)[0], nefc, np.float64)
        R = _at(_at(a.d + a.d_efc_R, 1, np.int64)[0], nefc, np.float64)
        bristle_friction(frs, patches, slots, ncon, geom, pos, frame, efc, force, R, qvel, qacc, qwarm, jac, jminv, ref,
                         xipos, xfrc)
        on[0] = 1
    elif on[0] != 0:
        bristle_release(frs, patches, xfrc)
        on[0] = 0


#: One world step's arrays by address, so that ``World.step`` passes one argument to the compiled
#: step (a call with two dozen arrays costs more to dispatch than a free tick's physics): the
#: addresses of the :data:`C_API` record, the controller's ``jac``, ``jminv`` (6, nv) and record,
#: MjData's ``qpos`` (nq,), ``qvel``, ``qacc``, ``qacc_warmstart``, ``qfrc_bias`` (nv,), the control
#: site's ``xpos`` (3,) and ``xmat`` (9,), arm 2's and arm 1's ``ctrl`` (7,), ``xipos`` (nbody, 3),
#: ``xfrc_applied`` (nbody, 6); arm 1's target table (nq1, 7) from ``q1_start``; the friction's
#: record, patches (npatch,), slots (2, ngeom) and ``on`` (1,) (``bristle`` 0: MuJoCo's friction,
#: none of these). Every array is C-contiguous float64 (int64 for ``slots``, ``on``) and must live,
#: unmoved, as long as the record is used.
#: The last three are MuJoCo's error hook (:func:`error_guard`; 0: none).
STEP_ARGS = np.dtype([(name, _i8) for name in (
    "api", "jac", "jminv", "P", "qpos", "qvel", "qacc", "qwarm", "bias", "x", "xmat", "tau", "ctrl1", "xipos", "xfrc",
    "q1", "fr", "patches", "slots", "on", "nq", "nv", "nbody", "ngeom", "nq1", "q1_start", "npatch", "bristle",
    "user_error", "handler", "jmpbuf")])


@njit(cache=True)
def world_step(n, tick, sa):  # pragma: no cover - compiled
    """``n`` physics and control ticks from ``tick`` on the arrays of the (1,) :data:`STEP_ARGS` record
    ``sa``; 0, or 1 when MuJoCo raised an error.

    Per tick: ``mj_step1``, arm 1's joint targets (row ``clip(t - q1_start, 0, nq1 - 1)`` of its table at
    tick ``t``), the impedance law (``mj_jacSite``, ``mj_solveM``, :func:`impedance_torque`), with
    ``bristle`` :func:`_bristle_tick` (the reference point: the control site), ``mj_step2``. The same calls
    in the same order as ``World.step``'s Python loop, bit for bit.

    With ``jmpbuf`` set (:func:`error_guard`), MuJoCo's ``mju_user_error`` (at ``user_error``) points
    to the guard's handler during the call: a MuJoCo error jumps back here (``_setjmp``/``_longjmp``,
    the calls in between abandoned), the hook is restored and 1 returned, the message in the guard's
    buffer. Otherwise MuJoCo's default handler would end the process.
    """
    s = sa[0]
    guarded, hook = s.jmpbuf != 0, _at(s.user_error, 1, np.int64)
    old = hook[0] if guarded else 0
    if guarded:
        hook[0] = s.handler
        if _setjmp(s.jmpbuf) != 0:
            hook[0] = old
            return 1
    nv, f8 = s.nv, np.float64
    a = _at(s.api, 1, C_API)[0]
    jac, jminv, P = _at(s.jac, (6, nv), f8), _at(s.jminv, (6, nv), f8), _at(s.P, 1, IMPEDANCE)
    qpos, qvel, bias = _at(s.qpos, s.nq, f8), _at(s.qvel, nv, f8), _at(s.bias, nv, f8)
    x, xmat, tau, ctrl1 = _at(s.x, 3, f8), _at(s.xmat, 9, f8), _at(s.tau, 7, f8), _at(s.ctrl1, 7, f8)
    q1 = _at(s.q1, (s.nq1, 7), f8)
    frs, patches, on = _at(s.fr, 1, FRICTION), _at(s.patches, s.npatch, PATCH), _at(s.on, 1, np.int64)
    qacc, qwarm, slots = _at(s.qacc, nv, f8), _at(s.qwarm, nv, f8), _at(s.slots, (2, s.ngeom), np.int64)
    xipos, xfrc = _at(s.xipos, (s.nbody, 3), f8), _at(s.xfrc, (s.nbody, 6), f8)
    for k in range(n):
        _call(a.step1, a.m, a.d)
        ctrl1[:] = q1[min(max(tick + k - s.q1_start, 0), s.nq1 - 1)]
        _call(a.jac_site, a.m, a.d, jac[0:3], jac[3:6], a.site)
        _call(a.solve_m, a.m, a.d, jminv, jac, 6)
        impedance_torque(jac, jminv, a.dof0, qpos, qvel, a.qpos0, bias, x, xmat, P, tau)
        if s.bristle != 0:
            _bristle_tick(a, frs, patches, slots, on, qvel, qacc, qwarm, jac, jminv, x, xipos, xfrc)
        _call(a.step2, a.m, a.d)
    if guarded:
        hook[0] = old
    return 0


#: :func:`loop_step`'s results: MuJoCo raised an error in the step (the tick not done); the step was
#: done but MuJoCo's warnings of a bad position, velocity or acceleration moved (an unstable state).
STEP_ERROR, STEP_UNSTABLE = 1, 2


@njit(cache=True)
def loop_step(tick, sa, warn, wq):  # pragma: no cover - compiled
    """One tick of :func:`world_step` from ``tick`` for a compiled loop, then the check ``World.step``
    makes after it: 0, :data:`STEP_ERROR` (MuJoCo raised; the guard's message says what) or
    :data:`STEP_UNSTABLE` when the sum of the warning counts ``warn[wq[0:-1]]`` (MjData's
    ``warning.number``, int32) differs from ``wq[-1]`` (their sum when the world was built)."""
    if world_step(1, tick, sa):
        return STEP_ERROR
    n = 0
    for i in range(wq.shape[0] - 1):
        n += warn[wq[i]]
    return STEP_UNSTABLE if n != wq[-1] else 0


def entry_point(dispatcher, *args):
    """The compiled overload of the numba ``dispatcher`` for the types of ``args``, callable without the
    dispatcher's per-call type resolution (it is loaded or compiled by a call with ``args``, which must
    do nothing); the dispatcher itself where no overload matches. Only for arguments whose types
    never change (the same arrays every call, integers)."""
    dispatcher(*args)
    key = tuple(dispatcher.typeof_pyval(a) for a in args)
    cres = dispatcher.overloads.get(key)
    return dispatcher if cres is None else cres.entry_point


#: The guard's state, one per process: the ``jmp_buf`` (words 0-63) and the message (bytes 512-1535);
#: the handler finds it through the symbol :data:`_GUARD_SYMBOL`, registered with the JIT's linker
#: before the handler is loaded (so its code, cached on disk, holds no address).
_GUARD = np.zeros(64 + 128, dtype=np.int64)
_GUARD_SYMBOL = "shared_control_mujoco_error_guard"
_GUARD_MSG = 512


@intrinsic
def _guard_addr(typingctx):
    """The address of :data:`_GUARD` (the external symbol :data:`_GUARD_SYMBOL`)."""
    def codegen(context, builder, sig, args):
        mod = builder.module
        g = mod.globals.get(_GUARD_SYMBOL)
        if g is None:
            g = ir.GlobalVariable(mod, ir.IntType(8), name=_GUARD_SYMBOL)
            g.linkage = "external"
        return builder.ptrtoint(g, ir.IntType(64))
    return types.int64(), codegen


def _handler(text):  # pragma: no cover - compiled
    """MuJoCo's error handler during a compiled step: ``text`` into the guard's message, then back."""
    base = _guard_addr()
    src = carray(text, (1023,), np.uint8)
    dst = _at(base + _GUARD_MSG, 1024, np.uint8)
    i = 0
    while i < 1023 and src[i] != 0:
        dst[i] = src[i]
        i += 1
    dst[i] = 0
    _longjmp(base)


@functools.cache
def error_guard() -> tuple[int, int, np.ndarray]:
    """``(handler, jmpbuf, message)`` for :func:`world_step`'s guard: the address of a C function
    ``void (const char* msg)`` that copies ``msg`` into ``message`` (1024 bytes, NUL-terminated) and
    jumps back to the guard, the address of the guard's ``jmp_buf`` (512 bytes), and the message
    buffer. One per process; the compiled calls hold the GIL, so one runs at a time."""
    import llvmlite.binding as llvm

    llvm.add_symbol(_GUARD_SYMBOL, int(_GUARD.ctypes.data))
    sig = types.void(types.voidptr)
    fn = njit(sig, cache=True)(_handler)
    cres: Any = fn.overloads[sig.args]
    address = cres.library.get_pointer_to_function(cres.fndesc.llvm_cfunc_wrapper_name)  # its C entry
    return int(address), int(_GUARD.ctypes.data), _GUARD.view(np.uint8)[_GUARD_MSG:_GUARD_MSG + 1024]
