"""Suite-wide test settings: deterministic hypothesis runs, headless matplotlib and MuJoCo rendering."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# Headless rendering for the camera-image tests: MuJoCo reads this once, when first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

from hypothesis import HealthCheck, settings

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
