"""Vision loss handled as a filter would: with 60 % of the frames dropped the estimate stays usable,
its covariance grows with the arms' motion while frames are missing and shrinks when they return,
and it stays consistent (NEES); past the timeout it is stale for every policy."""

from __future__ import annotations

import numpy as np
import pytest

from shared_control.errors import InputError
from shared_control.estimation.sources import Flag
from shared_control.sim.params import CameraPath, Scene
from shared_control.sim.world import World
from shared_control.uncertainty import se3
from shared_control.uncertainty.consistency import nees_bounds
from shared_control.vision import ErrorScales, Perception, PerceptionConfig, estimate_error

#: The default scenario's approach (0.9 -> 0.45 m over 6 s) and error-model scales.
PATH = CameraPath(kind="approach", start_distance_m=0.9, end_distance_m=0.45, start_s=0.0, duration_s=6.0)
LAB = ErrorScales(hand_eye=0.01, base=0.01)


def _trace(world, p, n):
    """Per estimator output after the first found frame: (tick, position sigma [m], valid, found this tick)."""
    rows = []
    p.tick(0)
    for _ in range(n):
        world.step()
        p.tick(world.tick)
        t = world.tick
        if t % 10 == 0 and p.estimate is not None:
            C = p.estimate.cov_hole
            found = t % 80 == 0 and p.last_vision.found
            rows.append((t, float(np.sqrt(np.trace(C[:3, :3]) / 3.0)), p.estimate.valid, found))
    return rows


def test_sixty_percent_dropped_frames_usable_growing_and_shrinking():
    w = World(Scene(camera_path=PATH))
    p = Perception(w, PerceptionConfig(drop_probability=0.6, scales=LAB), np.random.default_rng(7))
    rows = _trace(w, p, 2400)
    assert np.mean([r[2] for r in rows]) >= 0.95  # usable after the first frame
    assert p.frames["dropped"] >= 0.45 * p.frames["total"]
    grew = shrank = 0
    for a, b in zip(rows, rows[1:]):
        if b[3]:  # a frame came back: the motion allowance is reset (and the camera is closer)
            shrank += b[1] < a[1]
        else:  # no frame: it never shrinks, and it grows while the arms move
            assert b[1] >= a[1]
            grew += b[1] > a[1]
    gaps = sum(1 for a, b in zip(rows, rows[1:]) if b[3] and b[0] - a[0] == 10 and not a[3])
    assert grew > 100 and shrank >= 0.9 * gaps > 5


def test_lost_frames_grow_the_covariance_and_a_returning_frame_resets_it():
    """Two perceptions of one approaching world with the same seed, one losing 60 % of the frames: while
    frames are missing the lossy one's covariance is never below the one it had at its last frame (PSD
    order) and strictly above it once the arms have moved; at every frame that comes back it equals (to
    round-off) the covariance of the one that saw every frame: the allowance for motion is dropped with
    the old frame, as a filter's update would."""
    w = World(Scene(camera_path=PATH))
    lossy = Perception(w, PerceptionConfig(drop_probability=0.6, scales=LAB), np.random.default_rng(7))
    every = Perception(w, PerceptionConfig(drop_probability=0.0, scales=LAB), np.random.default_rng(7))
    lossy.tick(0)
    every.tick(0)
    returns = above = 0
    missed = False
    C_last = None if lossy.estimate is None else lossy.estimate.cov_hole.copy()
    for _ in range(2000):
        w.step()
        lossy.tick(w.tick)
        every.tick(w.tick)
        t = w.tick
        if lossy.estimate is None:  # no frame found yet
            continue
        C = lossy.estimate.cov_hole
        if t % 80 == 0 and lossy.last_vision.found:  # a frame: the same covariance as with every frame
            np.testing.assert_allclose(C, every.estimate.cov_hole, rtol=1e-12,
                                       atol=1e-12 * np.abs(C).max())
            returns += missed
            missed = False
            C_last = C.copy()
        elif t % 10 == 0 and C_last is not None:
            missed = missed or t % 80 == 0
            lam = np.linalg.eigvalsh(0.5 * ((C - C_last) + (C - C_last).T))
            assert lam[0] >= -1e-12 * np.abs(C_last).max(), t
            above += missed and np.trace(C) > np.trace(C_last)
    assert returns > 5 and above > 50


def test_no_motion_no_growth_and_stale_past_the_timeout():
    w = World()  # camera held, nothing moves
    p = Perception(w, PerceptionConfig(drop_probability=1.0, vision_timeout_s=0.5), np.random.default_rng(1))
    p.tick(0)  # drop_probability 1 drops every frame: no estimate at all
    assert p.estimate is None
    p = Perception(w, PerceptionConfig(vision_timeout_s=0.5), np.random.default_rng(1))
    p.tick(0)
    C0 = p.estimate.cov_hole.copy()
    p._drop_p = 1.0  # from now on every frame is lost (the test reaches in to cut the camera)
    for t in range(1, 700):
        p.tick(t)
        if t % 10 == 0:
            np.testing.assert_array_equal(p.estimate.cov_hole, C0)  # a static world: the age adds nothing
            assert p.estimate.valid == (t <= 500) and bool(p.estimate.flags & Flag.STALE) == (t > 500)


@pytest.mark.parametrize("kw, match", [
    (dict(vision_timeout_s=0.05), r"vision_timeout_s: 0.05 s is shorter than one frame period \(0.08 s"),
    (dict(vision_timeout_s=0.0805), r"vision_timeout_s"),
    (dict(motion_sigma_per_m=-0.1), r"motion_sigma_per_m: expected a finite number in \[0, 1\]"),
])
def test_bad_process_model_settings(kw, match):
    with pytest.raises(InputError, match=match):
        PerceptionConfig(**kw)


@pytest.mark.slow
def test_nees_with_sixty_percent_dropped_frames_is_consistent():
    """16 seeds on one approaching world (perception does not act on it), 60 % of frames dropped: the
    mean NEES over the seeds and the estimator outputs of 1.5 s is inside the 95 % bounds of 16 seeds
    (the allowance for motion makes it conservative, not inconsistent: below 6, within the bounds)."""
    n = 16
    w = World(Scene(camera_path=PATH))
    cfg = PerceptionConfig(drop_probability=0.6, scales=LAB)
    ps = [Perception(w, cfg, np.random.default_rng(30_000 + s)) for s in range(n)]
    for p in ps:
        p.tick(0)
    per_seed: list[list[float]] = [[] for _ in range(n)]
    for _ in range(1500):
        w.step()
        for p in ps:
            p.tick(w.tick)
        if w.tick % 10 == 0:
            T_true = se3.inv(w.T_hole_peg_true())
            for i, p in enumerate(ps):
                if p.estimate is not None:
                    per_seed[i].append(estimate_error(p.estimate, T_true)[1])
    lo, hi = nees_bounds(6, n, 0.95)
    assert lo < np.mean([np.mean(v) for v in per_seed]) < hi


@pytest.mark.slow
def test_a_trial_with_sixty_percent_of_frames_dropped_keeps_its_estimate_usable():
    """The default scenario, 4 s of a trial with perception.drop_probability = 0.6: the estimate is valid
    on at least 95 % of the ticks after the first camera frame that found the hole."""
    import shared_control as sc

    scenario = sc.replace(sc.load_scenario("lab_6dof"), {"perception.drop_probability": 0.6,
                                                         "scenario.time_limit_s": 4.0})
    res = sc.run_trial(scenario, gains="precision", operator="careful_expert", seed=3)
    sig = sc.trial_signals(res, ["est_valid", "vision"])
    frames = sig["vision"][:, 0] > 0.5
    found = np.flatnonzero(frames & (sig["vision"][:, 1] > 0.5))
    assert found.size > 5 and 0.45 < np.mean(sig["vision"][frames, 2]) < 0.75  # about 60 % of frames lost
    assert np.mean(sig["est_valid"][found[0]:] > 0.5) >= 0.95
