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

    @classmethod
    def from_config(cls, config, layout, plant=None):
        if plant is None:
            raise DriverInitError("sim: needs the plant's PlantConfig (hil.rig.plant_config)")
        return cls(plant)

    def _open(self):
        try:
            self.plant = Plant(self.plant_config)
        except ValueError as error:
            raise DriverInitError(f"the plant: {error}") from None
        self.channels = tuple(self.plant.channels)
        self.actuators = self.plant.layout.n_actuators
        self._frame = self.plant.run(self.plant.offset_v[None, :])[0]  # the first frame, at t = one period

    def _read(self):
        return self._frame.copy()

    def _write(self, command_v):
        frame = np.empty(len(self.channels))
        plant_step(self.plant.kernel, self.plant.state, command_v, frame)
        self._frame = frame

    def _close(self):
        self.plant = None

    def kernel(self):
        """(hil.plant.PlantKernel, PlantKernelState, first frame) for the compiled loop."""
        self._require_open("hand its kernel to the loop")
        return self.plant.kernel, self.plant.state, self._frame.copy()
