"""Suite-wide test settings: numba's kernel cache, deterministic hypothesis runs, headless
matplotlib and MuJoCo rendering."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# Headless rendering for the camera-image tests: MuJoCo reads this once, when first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import shared_control

# The kernels' cache folder of this version of their sources, as the command line uses: before
# any test module imports a kernel module (numba fixes a kernel's cache folder when it is defined).
shared_control.configure_numba_cache()

from hypothesis import HealthCheck, settings  # noqa: E402

# Derandomized and database-free: the same examples on every machine, so CI cannot flake.
settings.register_profile(
    "shared-control",
    derandomize=True,
    database=None,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("shared-control")
