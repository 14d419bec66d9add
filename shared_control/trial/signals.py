"""The per-tick signals of a trial: their names, shapes and frames, and the preallocated buffers.

Written by the loop (:mod:`shared_control.trial.loop`), read by the metrics, the recordings and the
studies.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Below this environment force [N] the peg counts as out of contact for the metrics (the
#: taskboard sensor's force with the peg resting lightly is several times larger; its noise floor
#: in free motion is below 1e-6 N).
CONTACT_MIN_N = 0.1
#: Every this many ticks the loop checks that the state is finite.
FINITE_CHECK_TICKS = 50

#: Per-tick signals: name -> trailing shape. World (task) frame unless the comment says otherwise.
SIGNALS: dict[str, tuple[int, ...]] = {
    "depth_m": (),            # insertion depth of the peg tip along the hole axis (truth) [m]
    "p_peg": (3,),            # true peg tip position, world [m]
    "f_env": (3,),            # true environment force on the peg (taskboard sensor, weight removed) [N]
    "contact": (),            # 1.0 when |f_env| > CONTACT_MIN_N
    "t_env": (3,),            # true environment torque on the peg about its tip (taskboard sensor) [Nm]
    "f_ft": (3,),             # true wrist contact force (flange sensor's wrench, peg weight removed) [N]
    "t_ft": (3,),             # true wrist contact torque about the tip [Nm]
    "w_env_sensed": (6,),     # the taskboard F/T sensor's reading of [f_env, t_env] (sensing.ft_sensor) [N, Nm]
    "w_ft_sensed": (6,),      # the wrist F/T sensor's reading of [f_ft, t_ft], what is fed back [N, Nm]
    "ft_force_over": (2,),    # 1.0 where the true force left the wrist (0) / taskboard (1) sensor's force range
    "slave_power": (),        # power of the commanded wrench on the peg, F_cmd . v + T_cmd . w [W]
    "f_felt": (3,),           # force of the master's motor on the hand, task axes, master units [N]
    "f_fb": (3,),             # its feedback part (after saturation / TDPA, same factor) [N]
    "f_guid": (3,),           # its guidance part [N]
    "f_fb_link": (3,),        # the feedback as the link delivers it, before TDPA and saturation (s_f x the wrist reading) [N]
    "t_felt": (3,),           # torque of a 6-DoF master's motor on the hand, task axes [Nm]
    "t_fb": (3,),             # its feedback part (the wrist sensor's torque; after saturation / TDPA) [Nm]
    "t_guid": (3,),           # its guidance part [Nm]
    "f_guid_slave": (6,),     # guidance wrench computed at the remote site, world, at the tip
    "axis": (3,),             # 1-DoF: the joystick axis (z of the alignment reference) in the task frame
    "f_hand": (3,),           # the hand's force on the handle, master frame (1-DoF: column 0) [N]
    "v_master": (3,),         # master velocity, master frame (1-DoF: column 0) [m/s]
    "w_master": (3,),         # master angular velocity (6-DoF) [rad/s]
    "p_master": (3,),         # master position (1-DoF: column 0) [m]
    "r_master": (3,),         # 6-DoF handle orientation, rotation vector log(R) in the master base frame [rad]
    "gain_diag": (6,),        # guidance gain matrix in use, diagonal [N/m x3, Nm/rad x3]
    "gain_scale": (6,),       # per-direction fraction of nominal
    "cov": (6, 6),            # estimator's cov_hole (hole frame, SI), as guidance saw it (NaN before the first)
    "est_valid": (),          # 1.0 when the estimate is valid
    "est_err": (6,),          # e = log(T_peg_hole_used^-1 T_peg_hole_true), hole frame (held between updates)
    "nees": (),               # xi^T cov_hole^-1 xi (held between estimator updates)
    "stiffness": (6,),        # slave stiffness in use [N/m, Nm/rad]
    # for recordings (shared_control.recording): the scene's pose, the estimate in the world, vision, TDPA books
    "qpos": (14,),            # MuJoCo joint positions: arm 1 (camera) joints 1-7, then arm 2 (slave) joints 1-7 [rad]
    "R_peg": (3, 3),          # true peg-tip orientation, world
    "T_world_hole_est": (4, 4),  # estimated hole in the world, T_world_peg T_peg_hole_est (held; NaN before the first)
    "vision": (4,),           # at a camera frame's tick: [1, found, dropped, matching score]; zeros elsewhere
    "energy": (5,),           # TDPA only: master port in, out, dissipated, slave port in [J], master controller active
    "energy_slave": (3,),     # TDPA only: slave port out, dissipated [J] (TDPN; 0 with force-only TDPA), its controller active
    "drift": (6,),            # TDPN only: received setpoint less loaded one, p_r - p_u and log(R_r R_u^T), world [m, rad]
}

#: One row of :class:`Signals`: a structured dtype with one field per entry of :data:`SIGNALS` (the loop's
#: compiled tick writes a row by field name).
ROW = np.dtype([(name, np.float64, shape) for name, shape in SIGNALS.items()])


class Signals:
    """Preallocated per-tick signals (``n`` rows; ``used`` of them filled).

    ``rows`` (n,) of dtype :data:`ROW` holds them; ``arrays[name]`` and ``signals[name]`` (the filled
    rows) are views of one field, shape ``(n, *SIGNALS[name])``.
    """

    def __init__(self, n: int, tick_s: float) -> None:
        self.n, self.used, self.tick_s = int(n), 0, float(tick_s)
        self.rows = np.zeros(self.n, dtype=ROW)
        self.arrays = {k: self.rows[k] for k in SIGNALS}
        for k in ("cov", "est_err", "nees", "T_world_hole_est"):
            self.arrays[k].fill(np.nan)

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        return self.arrays[name][: self.used]

    @property
    def t_s(self) -> Array:
        """Trial time of each filled row [s]."""
        return np.arange(self.used, dtype=np.float64) * self.tick_s
