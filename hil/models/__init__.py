"""Motor models as numba kernels: BLDC (paper 000, eqs. 1-13) and DC (paper 001, eq. 22); the PI
controller; the scenario's speed reference (hil.models.reference)."""
