"""vbes: visually-grounded libraries of behaviors (Yang, Tung, Zhang et al., CoRL 2021)."""

import os

# Headless rendering must be chosen before MuJoCo is first imported anywhere.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
