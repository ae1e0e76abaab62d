"""The simulated plant as a driver: the HIL plant of hil.plant, stepped in lockstep with the loop.

Through the Python interface each ``write`` steps the plant one sample period
and the next ``read`` returns the frame measured at the new time. The
compiled loop does not go through Python at all: it takes the plant's kernel
arrays (:meth:`SimDriver.kernel`) and calls ``plant_step`` itself, which is
what makes a simulated run bit-identical whatever the wall clock does.
"""

import numpy as np

from drivers.base import Driver, DriverInitError
from hil.plant import Plant, plant_step


class SimDriver(Driver):
    """``SimDriver(plant_config)``: a :class:`hil.plant.PlantConfig` describes the simulated rig."""

    def __init__(self, plant_config):
        super().__init__()
        self.plant_config = plant_config
        self.plant = None
        self._frame = None

    def _open(self):
        try:
            self.plant = Plant(self.plant_config)
        except ValueError as error:
            raise DriverInitError(f"sim: {error}") from None
        self.channels = tuple(self.plant.channels)
        offset = self.plant.scalars[2]
        self._frame = self.plant.run(np.full((1, 4), offset))[0]  # the first frame, at t = one period

    def _read(self):
        return self._frame.copy()

    def _write(self, command_v):
        state = self.plant.state
        frame = np.empty(len(self.channels))
        plant_step(*self.plant.kernel_args(), state.modal, state.electric, state.clock, state.rng, command_v, frame)
        self._frame = frame

    def _close(self):
        self.plant = None

    def kernel(self):
        """(kernel argument tuple, state tuple, first frame) for the compiled loop."""
        self._require_open("hand its kernel to the loop")
        state = self.plant.state
        return self.plant.kernel_args(), (state.modal, state.electric, state.clock, state.rng), self._frame.copy()
