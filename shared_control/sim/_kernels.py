"""Compiled (numba) kernel of the Cartesian impedance law; see :mod:`shared_control.sim.controller`.

One call per control tick does all the 6x6 / 6x7 algebra in plain loops (no LAPACK, no temporary
arrays beyond a few small ones), so the Python and dispatch overhead is paid once and the kernel
compiles in seconds. The controller's parameters and state live in one float64 vector whose layout
is given by the ``P_*`` offsets below; :class:`~shared_control.sim.controller.CartesianImpedance`
exposes named views into it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# layout of the parameter/state vector
P_XD, P_RD, P_VD = 0, 3, 12            # setpoint position (3), rotation (9, row-major), twist (6)
P_KCUR, P_KTGT, P_KSTEP = 18, 24, 30   # stiffness in use, target, largest change per tick (6 each)
P_ZETA, P_DAMP = 36, 42                # damping ratios, fixed damping (6 each)
P_KN, P_DN, P_QN = 48, 55, 62          # null-space stiffness, damping, posture (7 each)
P_TAUMAX = 69                          # torque limits (7)
P_WRENCH = 76                          # out: commanded task wrench (6)
P_USE_DAMP = 82                        # 1.0: fixed damping, 0.0: damping-ratio design
P_EVEC = 83                            # state: eigenvectors of J M^-1 J^T of the last tick (36)
P_SIZE = 119

#: Smallest eigenvalue of ``J M^-1 J^T`` used when forming the task-space inertia (near a singularity
#: the inertia along the lost direction is capped at 1e6 kg instead of growing without bound).
EIG_MIN = 1e-6
_JACOBI_SWEEPS = 12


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
        i = 0
        if R[1, 1] > R[i, i]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        a0 = 0.5 * (R[i, 0] + R[0, i])
        a1 = 0.5 * (R[i, 1] + R[1, i])
        a2 = 0.5 * (R[i, 2] + R[2, i])
        if i == 0:
            a0 = R[0, 0] - c
        elif i == 1:
            a1 = R[1, 1] - c
        else:
            a2 = R[2, 2] - c
        n = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        s = 1.0 if v0 * a0 + v1 * a1 + v2 * a2 >= 0 else -1.0
        out[0], out[1], out[2] = s * theta * a0 / n, s * theta * a1 / n, s * theta * a2 / n
        return
    k = 0.5 + theta * theta / 12.0 if theta < 1e-4 else theta / s2
    out[0] = k * v0
    out[1] = k * v1
    out[2] = k * v2


@njit(cache=True)
def sym_eig6(A, V, w):  # pragma: no cover - compiled
    """Eigen-decomposition of the symmetric 6x6 ``A = V diag(w) V^T`` by cyclic Jacobi rotations.

    ``V`` (6, 6) holds a starting basis on entry (the previous tick's, so one or two sweeps
    suffice) and the eigenvectors on exit; ``A`` is overwritten. Golub & Van Loan, *Matrix
    Computations*, 4th ed., alg. 8.5.3 (two-sided rotations, Rutishauser's stable formulas).
    """
    n = 6
    B = np.empty((n, n))  # B = A V
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += A[i, k] * V[k, j]
            B[i, j] = s
    for i in range(n):  # A <- V^T B
        for j in range(i, n):
            s = 0.0
            for k in range(n):
                s += V[k, i] * B[k, j]
            A[i, j] = s
            A[j, i] = s
    scale = 0.0
    for i in range(n):
        scale += A[i, i] * A[i, i]
    for _ in range(_JACOBI_SWEEPS):
        off = 0.0
        for p in range(n - 1):
            for q in range(p + 1, n):
                off += A[p, q] * A[p, q]
        if off <= 1e-30 * scale:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                tau = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if tau >= 0.0 else -1.0) / (abs(tau) + np.sqrt(1.0 + tau * tau))
                c = 1.0 / np.sqrt(1.0 + t * t)
                s = t * c
                for k in range(n):
                    akp, akq = A[k, p], A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(n):
                    apk, aqk = A[p, k], A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
                for k in range(n):
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p] = c * vkp - s * vkq
                    V[k, q] = s * vkp + c * vkq
    for i in range(n):
        w[i] = A[i, i]


@njit(cache=True)
def impedance_torque(jac, jminv, dof0, qpos, qvel, qpos0, bias, x, xmat, P, tau_out):  # pragma: no cover
    """Joint torques ``tau_out`` (7,) of the Cartesian impedance law for one arm.

    ``jac`` (6, nv) is the control point's Jacobian ``[Jp; Jr]`` (``mj_jacSite``), ``jminv`` (6, nv)
    ``J M^-1`` (``mj_solveM``); the arm's joints start at dof ``dof0`` and qpos address ``qpos0`` of
    the full ``qpos``, ``qvel``, ``bias`` (``qfrc_bias``). ``x`` (3,), ``xmat`` (9,) the control
    point's pose; ``P`` the parameter/state vector (module docstring). Updates the stiffness in use
    (bounded rate), the commanded wrench and the eigenvector warm start in ``P``.
    """
    n = 7
    J = np.empty((6, n))
    A = np.empty((6, n))
    qd = np.empty(n)
    for r in range(6):
        for c in range(n):
            J[r, c] = jac[r, dof0 + c]
            A[r, c] = jminv[r, dof0 + c]
    for c in range(n):
        qd[c] = qvel[dof0 + c]
    # Lambda^-1 = J M^-1 J^T (Khatib 1987), eigen-decomposed: Lambda = V diag(1/w) V^T
    Li = np.empty((6, 6))
    for i in range(6):
        for j in range(i, 6):
            s = 0.0
            for c in range(n):
                s += A[i, c] * J[j, c]
            Li[i, j] = s
            Li[j, i] = s
    V = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            V[i, j] = P[P_EVEC + 6 * i + j]
    w = np.empty(6)
    sym_eig6(Li, V, w)
    for i in range(6):
        for j in range(6):
            P[P_EVEC + 6 * i + j] = V[i, j]
        if w[i] < EIG_MIN:
            w[i] = EIG_MIN
    # stiffness moves towards its target at a bounded rate
    for i in range(6):
        dk = P[P_KTGT + i] - P[P_KCUR + i]
        step = P[P_KSTEP + i]
        dk = min(step, max(-step, dk))
        P[P_KCUR + i] += dk
    # pose error (world): x_d - x and log(R_d R^T)
    Rd = np.empty((3, 3))
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Rd[i, j] = P[P_RD + 3 * i + j]
            R[i, j] = xmat[3 * i + j]
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            E[i, j] = Rd[i, 0] * R[j, 0] + Rd[i, 1] * R[j, 1] + Rd[i, 2] * R[j, 2]
    e = np.empty(6)
    er = np.empty(3)
    rotation_log(E, er)
    for i in range(3):
        e[i] = P[P_XD + i] - x[i]
        e[3 + i] = er[i]
    # velocity error with the setpoint twist fed forward
    ev = np.empty(6)
    for r in range(6):
        s = 0.0
        for c in range(n):
            s += J[r, c] * qd[c]
        ev[r] = P[P_VD + r] - s
    # F = K e + D ev, K = blockdiag(Rd diag(k) Rd^T); both applied as Rd (diag (Rd^T v))
    F = np.zeros(6)
    use_fixed = P[P_USE_DAMP] > 0.5
    for b in range(2):
        o = 3 * b
        le = np.empty(3)
        lv = np.empty(3)
        for a in range(3):
            le[a] = Rd[0, a] * e[o] + Rd[1, a] * e[o + 1] + Rd[2, a] * e[o + 2]
            lv[a] = Rd[0, a] * ev[o] + Rd[1, a] * ev[o + 1] + Rd[2, a] * ev[o + 2]
        for a in range(3):
            ka = P[P_KCUR + o + a] * le[a]
            if use_fixed:
                ka += P[P_DAMP + o + a] * lv[a]
            for i in range(3):
                F[o + i] += Rd[i, a] * ka
    if not use_fixed:
        # factorization design (Albu-Schaeffer, Ott, Frese & Hirzinger, ICRA 2003):
        # D = L Z S + S Z L, L = Lambda^1/2 = V diag(w^-1/2) V^T, S = K^1/2, Z = diag(zeta)
        sv = np.empty(6)  # S ev
        for b in range(2):
            o = 3 * b
            lv = np.empty(3)
            for a in range(3):
                lv[a] = np.sqrt(P[P_KCUR + o + a]) * (Rd[0, a] * ev[o] + Rd[1, a] * ev[o + 1] + Rd[2, a] * ev[o + 2])
            for i in range(3):
                sv[o + i] = Rd[i, 0] * lv[0] + Rd[i, 1] * lv[1] + Rd[i, 2] * lv[2]
        lev = np.empty(6)  # L ev
        t = np.empty(6)
        for k in range(6):
            s = 0.0
            for i in range(6):
                s += V[i, k] * ev[i]
            t[k] = s / np.sqrt(w[k])
        for i in range(6):
            s = 0.0
            for k in range(6):
                s += V[i, k] * t[k]
            lev[i] = s
        # L Z (S ev)
        for k in range(6):
            s = 0.0
            for i in range(6):
                s += V[i, k] * P[P_ZETA + i] * sv[i]
            t[k] = s / np.sqrt(w[k])
        for i in range(6):
            s = 0.0
            for k in range(6):
                s += V[i, k] * t[k]
            F[i] += s
        # S Z (L ev)
        for b in range(2):
            o = 3 * b
            lv = np.empty(3)
            for a in range(3):
                z = 0.0
                for i in range(3):
                    z += Rd[i, a] * P[P_ZETA + o + i] * lev[o + i]
                lv[a] = np.sqrt(P[P_KCUR + o + a]) * z
            for i in range(3):
                F[o + i] += Rd[i, 0] * lv[0] + Rd[i, 1] * lv[1] + Rd[i, 2] * lv[2]
    for i in range(6):
        P[P_WRENCH + i] = F[i]
    # tau = J^T F + (I - J^T Lambda J M^-1) tau0 + bias, tau0 = Kn (qn - q) - Dn qd
    tau0 = np.empty(n)
    for c in range(n):
        tau0[c] = P[P_KN + c] * (P[P_QN + c] - qpos[qpos0 + c]) - P[P_DN + c] * qd[c]
    y = np.empty(6)
    for r in range(6):
        s = 0.0
        for c in range(n):
            s += A[r, c] * tau0[c]
        y[r] = s
    t = np.empty(6)
    for k in range(6):
        s = 0.0
        for i in range(6):
            s += V[i, k] * y[i]
        t[k] = s / w[k]
    g = np.empty(6)  # F - Lambda y
    for i in range(6):
        s = 0.0
        for k in range(6):
            s += V[i, k] * t[k]
        g[i] = F[i] - s
    for c in range(n):
        s = tau0[c] + bias[dof0 + c]
        for r in range(6):
            s += J[r, c] * g[r]
        lim = P[P_TAUMAX + c]
        tau_out[c] = min(lim, max(-lim, s))


@njit(cache=True)
def is_rigid_transform(T, tol):  # pragma: no cover - compiled
    """True when ``T`` (4, 4) is finite, its rotation orthonormal to ``tol`` with det +1, last row 0 0 0 1."""
    for i in range(4):
        for j in range(4):
            if not np.isfinite(T[i, j]):
                return False
    if T[3, 0] != 0.0 or T[3, 1] != 0.0 or T[3, 2] != 0.0 or T[3, 3] != 1.0:
        return False
    for i in range(3):
        for j in range(3):
            s = T[0, i] * T[0, j] + T[1, i] * T[1, j] + T[2, i] * T[2, j]
            if abs(s - (1.0 if i == j else 0.0)) > tol:
                return False
    det = (T[0, 0] * (T[1, 1] * T[2, 2] - T[1, 2] * T[2, 1])
           - T[0, 1] * (T[1, 0] * T[2, 2] - T[1, 2] * T[2, 0])
           + T[0, 2] * (T[1, 0] * T[2, 1] - T[1, 1] * T[2, 0]))
    return abs(det - 1.0) <= tol


@njit(cache=True)
def support_to_wrench(f_s, t_s, R_s, p_s, weight, com, point, out):  # pragma: no cover - compiled
    """Wrench on the supported object's partner from a support F/T sensor, about ``point`` (world).

    ``f_s``, ``t_s`` (3,) are the parent's force and torque on the body (sensor frame ``R_s``, row-
    major (9,), at ``p_s``); the body is at rest under its ``weight`` (3,) applied at ``com``. What
    the body receives from its other contacts is ``-(f + weight)``, so its partner receives
    ``f + weight`` and, about ``p_s``, ``t + (com - p_s) x weight``; moved to ``point``.
    """
    f = np.empty(3)
    t = np.empty(3)
    for i in range(3):
        f[i] = R_s[3 * i] * f_s[0] + R_s[3 * i + 1] * f_s[1] + R_s[3 * i + 2] * f_s[2] + weight[i]
        t[i] = R_s[3 * i] * t_s[0] + R_s[3 * i + 1] * t_s[1] + R_s[3 * i + 2] * t_s[2]
    r0, r1, r2 = com[0] - p_s[0], com[1] - p_s[1], com[2] - p_s[2]
    t[0] += r1 * weight[2] - r2 * weight[1]
    t[1] += r2 * weight[0] - r0 * weight[2]
    t[2] += r0 * weight[1] - r1 * weight[0]
    r0, r1, r2 = p_s[0] - point[0], p_s[1] - point[1], p_s[2] - point[2]
    out[0], out[1], out[2] = f[0], f[1], f[2]
    out[3] = t[0] + r1 * f[2] - r2 * f[1]
    out[4] = t[1] + r2 * f[0] - r0 * f[2]
    out[5] = t[2] + r0 * f[1] - r1 * f[0]


@njit(cache=True)
def load_setpoint(T, twist, tol, P):  # pragma: no cover - compiled
    """Validate ``T`` (4, 4) and ``twist`` (6,) and write them into ``P``; False (and ``P`` untouched) if invalid."""
    if not is_rigid_transform(T, tol):
        return False
    for i in range(6):
        if not np.isfinite(twist[i]):
            return False
    for i in range(3):
        P[P_XD + i] = T[i, 3]
        for j in range(3):
            P[P_RD + 3 * i + j] = T[i, j]
    for i in range(6):
        P[P_VD + i] = twist[i]
    return True


# layout of the constant vector of loop_signals (indices stored as floats)
Q_ADR_F, Q_ADR_T, Q_FLANGE, Q_TIP, Q_PEG, Q_TIP_BODY, Q_ROOT, Q_WEIGHT = 0, 1, 2, 3, 4, 5, 6, 7
Q_SIZE = 10


@njit(cache=True)
def loop_signals(sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, Q, ft, cmd, twist):  # pragma: no cover
    """The teleoperation loop's three per-tick reads in one call, each into a (6,) array.

    ``ft``: the environment wrench on the peg from the flange sensor, weight removed (world, about
    the tip), the same operations as :meth:`World.contact_wrench_from_flange`; ``cmd``: the commanded
    task wrench ``P[P_WRENCH:]``; ``twist``: the peg tip's twist ``[v, w]`` (world), the operations of
    MuJoCo's ``mj_objectVelocity`` (site, world axes): the body's ``cvel`` ``[w, v]`` taken at
    ``subtree_com`` of its root and moved to the site, ``v - (p - c) x w``. ``sd`` etc. are MjData's
    ``sensordata``, ``site_xpos``, ``site_xmat``, ``xipos``, ``cvel``, ``subtree_com``; ``Q`` the constant
    vector (``Q_*`` layout: sensor addresses, site and body ids, the peg's weight).
    """
    af, at = int(Q[Q_ADR_F]), int(Q[Q_ADR_T])
    fl, tip, peg = int(Q[Q_FLANGE]), int(Q[Q_TIP]), int(Q[Q_PEG])
    w = np.empty(6)
    support_to_wrench(sd[af:af + 3], sd[at:at + 3], site_xmat[fl], site_xpos[fl], Q[Q_WEIGHT:Q_WEIGHT + 3],
                      xipos[peg], site_xpos[tip], w)
    for i in range(6):
        ft[i] = -w[i]
        cmd[i] = P[P_WRENCH + i]
    b, r = int(Q[Q_TIP_BODY]), int(Q[Q_ROOT])
    p = site_xpos[tip]
    d0, d1, d2 = p[0] - subtree_com[r, 0], p[1] - subtree_com[r, 1], p[2] - subtree_com[r, 2]
    w0, w1, w2 = cvel[b, 0], cvel[b, 1], cvel[b, 2]
    twist[0] = cvel[b, 3] - (d1 * w2 - d2 * w1)
    twist[1] = cvel[b, 4] - (d2 * w0 - d0 * w2)
    twist[2] = cvel[b, 5] - (d0 * w1 - d1 * w0)
    twist[3], twist[4], twist[5] = w0, w1, w2
