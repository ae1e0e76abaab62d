"""Physics of the rig: FE rotor model, rotor spec files, piezo stack, and the discrete HIL plant.

DOF order, per shaft node ``n`` (thesis eq. 5.25): ``4n + 0`` lateral
displacement y (horizontal, m), ``4n + 1`` slope in the x-y plane
(rad, dy/dx for a slender beam), ``4n + 2`` lateral displacement z (vertical,
up, m), ``4n + 3`` slope in the x-z plane (rad). The shaft spins about +x,
turning +y towards +z. The active bearing's own DOFs follow the shaft's.
"""

import dsp  # noqa: F401,E402 - dsp.cache keeps numba's on-disk cache in step with the kernel sources
