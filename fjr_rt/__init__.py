"""The controller side: adaptive fuzzy control, real-time loop, CAN protocol, tuning."""

import plant_emulator as _plant_emulator  # noqa: F401  (sets the numba cache directory first)
