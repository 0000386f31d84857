"""The robot: plant model, drive and sensor models, and the stiff reference solver.

Imports nothing of fjr_rt. Its kernels (and fjr_rt's) are compiled into a numba cache keyed
by the source version (:mod:`plant_emulator.numba_cache`).
"""
