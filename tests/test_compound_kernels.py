"""The compiled kernels equal the numpy references (compounding and Monte-Carlo sampling).

Fourth order has its one production body in the kernel; the reference here is Barfoot & Furgale
(2014), sec. III, transcribed in numpy on (..., 6, 6) stacks (see :mod:`shared_control.uncertainty.compound`).
"""

from __future__ import annotations

import numpy as np
import pytest

from shared_control.uncertainty import _kernels, compound, montecarlo, se3

from test_compound import random_chain

_kernels.warm_up()  # one compile (or cache load) for the whole module


def _op1(M):
    return M - np.trace(M, axis1=-2, axis2=-1)[..., None, None] * np.eye(3)


def _op2(M, N):
    return _op1(M) @ _op1(N) + _op1(N @ M)


def _fourth_terms_reference(S1, S2):
    tr = lambda M: np.swapaxes(M, -1, -2)  # noqa: E731
    a_rr, a_rp, a_pp = S1[..., :3, :3], S1[..., :3, 3:], S1[..., 3:, 3:]
    b_rr, b_rp, b_pp = S2[..., :3, :3], S2[..., :3, 3:], S2[..., 3:, 3:]
    A1, A2, B = np.zeros(S1.shape), np.zeros(S1.shape), np.empty(S1.shape)
    A1[..., :3, :3] = A1[..., 3:, 3:] = _op1(a_pp)
    A1[..., :3, 3:] = _op1(a_rp + tr(a_rp))
    A2[..., :3, :3] = A2[..., 3:, 3:] = _op1(b_pp)
    A2[..., :3, 3:] = _op1(b_rp + tr(b_rp))
    B[..., :3, :3] = _op2(a_pp, b_rr) + _op2(tr(a_rp), b_rp) + _op2(a_rp, tr(b_rp)) + _op2(a_rr, b_pp)
    B[..., :3, 3:] = _op2(a_pp, tr(b_rp)) + _op2(tr(a_rp), b_pp)
    B[..., 3:, :3] = tr(B[..., :3, 3:])
    B[..., 3:, 3:] = _op2(a_pp, b_pp)
    sym = A1 @ S2 + A2 @ S1
    return (sym + tr(sym)) / 12.0 + B / 4.0


def _reference(Ts, Cs, method):
    """Either method in numpy, one pair at a time: first order from compound, fourth order as above."""
    if method == "first_order":
        return compound.compound_chain_first_order(Ts, Cs)
    T, cov = Ts[..., 0, :, :], Cs[..., 0, :, :]
    for k in range(1, Ts.shape[-3]):
        J = se3.adjoint_inv(Ts[..., k, :, :])
        S1 = J @ cov @ np.swapaxes(J, -1, -2)
        T, cov = T @ Ts[..., k, :, :], S1 + Cs[..., k, :, :] + _fourth_terms_reference(S1, Cs[..., k, :, :])
    return T, cov


def test_fourth_order_terms_equal_the_reference() -> None:
    rng = np.random.default_rng(8)
    S = np.stack([random_chain(rng, 2)[1] for _ in range(20)])
    ref = _fourth_terms_reference(S[:, 0], S[:, 1])
    np.testing.assert_allclose(compound.fourth_order_terms(S[:, 0], S[:, 1]), ref,
                               rtol=0.0, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("method", compound.METHODS)
@pytest.mark.parametrize("n_links", [1, 2, 6, 17])
def test_batched_kernels_equal_numpy(method: str, n_links: int) -> None:
    rng = np.random.default_rng(n_links)
    chains = [random_chain(rng, n_links) for _ in range(50)]
    Ts = np.stack([c[0] for c in chains])
    Cs = np.stack([c[1] for c in chains])
    T_ref, S_ref = _reference(Ts, Cs, method)
    T_k, S_k = compound.compound_chain(Ts, Cs, method, backend="numba")
    np.testing.assert_allclose(T_k, T_ref, atol=1e-12)
    scale = np.abs(S_ref).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(S_k - S_ref) <= 1e-12 * scale)
    assert np.all(np.isfinite(S_k))


@pytest.mark.parametrize("method", compound.METHODS)
def test_single_chain_kernel_equals_numpy(method: str) -> None:
    Ts, Cs = random_chain(np.random.default_rng(9), 6)
    T_ref, S_ref = _reference(Ts, Cs, method)
    T_k, S_k = compound.compiled_chain(Ts, Cs, method)
    np.testing.assert_allclose(T_k, T_ref, atol=1e-12)
    np.testing.assert_allclose(S_k, S_ref, rtol=1e-11, atol=1e-13 * np.abs(S_ref).max())
    T_p, S_p = compound.compiled_chain(Ts[:2], Cs[:2], method)
    T_n, S_n = _reference(Ts[:2], Cs[:2], method)
    np.testing.assert_allclose(T_p, T_n, atol=1e-12)
    np.testing.assert_allclose(S_p, S_n, rtol=1e-11, atol=1e-13 * np.abs(S_n).max())


def test_kernels_handle_small_and_zero_covariances() -> None:
    Ts = np.tile(se3.transform(se3.rot_z(0.3), [0.1, 0.2, 0.3]), (1, 4, 1, 1))
    Cs = np.zeros((1, 4, 6, 6))
    Cs[0, 2, 5, 5] = 1e-12
    for method in compound.METHODS:
        _, S_ref = _reference(Ts, Cs, method)
        _, S_k = compound.compound_chain(Ts, Cs, method, backend="numba")
        np.testing.assert_allclose(S_k, S_ref, rtol=1e-12, atol=1e-28)


@pytest.mark.parametrize("method", ["exp", "linear"])
def test_monte_carlo_kernel_equals_numpy_with_the_same_draws(method: str) -> None:
    rng = np.random.default_rng(4)
    Ts, Cs = random_chain(rng, 8)
    Cs[3] *= 400.0  # rotation sigma up to 100 deg: the closed-form branch of exp, not only the series
    a = montecarlo.sample_chain(Ts, Cs, 2000, np.random.default_rng(1), method, backend="numpy")
    b = montecarlo.sample_chain(Ts, Cs, 2000, np.random.default_rng(1), method, backend="numba")
    np.testing.assert_allclose(b, a, atol=1e-12 * max(1.0, float(np.abs(a).max())))


def test_shared_callees_keep_their_own_flags_whoever_compiles_them_first(tmp_path) -> None:
    """The kernels that are not inlined are shared by the batched chains and the per-tick callers
    (vision, guidance): whichever caller compiles them first in a process, they must keep IEEE
    arithmetic, since numba hands an unstated flag down from the caller being compiled and reuses
    that machine code for every later caller. Checked in a child process with its own empty cache
    that compiles the batched kernel first: no compiled kernel of the module has fast-math
    instructions, and ``mat_mul`` then sums left to right bit for bit as plain IEEE doubles do."""
    import os
    import subprocess
    import sys

    code = (
        "import re, numpy as np\n"
        "from shared_control.uncertainty import _kernels as K\n"
        "Ts, Cs = np.tile(np.eye(4), (2, 3, 1, 1)), np.tile(np.eye(6), (2, 3, 1, 1))\n"
        "Ts[..., :3, 3] = np.arange(18.0).reshape(2, 3, 3) / 7.0\n"
        "K.chains(Ts, Cs, True, np.empty((2, 4, 4)), np.empty((2, 6, 6)))\n"
        "rng = np.random.default_rng(5)\n"
        "A, B, out = rng.normal(size=(6, 6)), rng.normal(size=(6, 6)), np.empty((6, 6))\n"
        "K.mat_mul(A, B, out)\n"
        "ref = [[sum((A[i, k] * B[k, j] for k in range(1, 6)), A[i, 0] * B[0, j]) for j in range(6)]\n"
        "       for i in range(6)]\n"
        "fast = re.compile(r'= f(add|sub|mul|div) (fast|reassoc|contract|nnan|ninf|nsz|arcp|afn)')\n"
        "for name in ('mat_mul', '_fourth_terms', 'chains'):\n"
        "    d = getattr(K, name)\n"
        "    print(name, [bool(fast.search(d.inspect_llvm(s))) for s in d.overloads])\n"
        "print('mat_mul', 'ieee' if out.tobytes() == np.array(ref).tobytes() else 'differs')\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "SHARED_CONTROL_NUMBA_DIGEST")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")  # empty: every kernel compiles in the child
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True,
                         check=True).stdout.split("\n")
    assert out[:4] == ["mat_mul [False]", "_fourth_terms [False]", "chains [False]", "mat_mul ieee"]
