"""The driver contract (template methods) and the one error hierarchy.

A driver moves sample frames in and actuator commands out::

    with driver_class("sim")(config) as driver:   # open() on enter, close() on exit
        frame = driver.read()                      # (channels,) float64, names in driver.channels
        driver.write(command_v)                    # (driver.actuators,) stack voltages, V

Subclasses implement ``_open``, ``_read``, ``_write`` and ``_close``; the
base class checks state and shapes and turns every failure into a
:class:`DriverError` subclass, so callers handle one hierarchy.
"""

from abc import ABC, abstractmethod

import numpy as np


class DriverError(Exception):
    """Any driver failure."""


class DriverInitError(DriverError):
    """The driver could not be opened (bad configuration, device missing)."""


class DriverIOError(DriverError):
    """A read or write failed, or the driver is used while closed."""


class DriverTimeoutError(DriverError):
    """No frame arrived in time."""


class DriverUnavailableError(DriverError):
    """Unknown driver name, or a package it needs is not installed."""


class Driver(ABC):
    """Template for every driver. ``channels``: names of the frame columns and ``actuators``: how many
    stack voltages a command holds (both set by ``_open``, from the rig description)."""

    def __init__(self):
        self._is_open = False
        self.channels = ()
        self.actuators = 0

    @property
    def is_open(self):
        return self._is_open

    def open(self):
        if self._is_open:
            return self
        try:
            self._open()
        except DriverError:
            raise
        except Exception as error:  # noqa: BLE001 - everything a device can raise becomes one type
            raise DriverInitError(f"{type(self).__name__}: cannot open: {error}") from error
        self._is_open = True
        return self

    def read(self):
        """The next frame, (len(channels),) float64."""
        self._require_open("read")
        frame = self._read()
        if frame.shape != (len(self.channels),):
            raise DriverIOError(f"{type(self).__name__}: frame of shape {frame.shape}, expected ({len(self.channels)},)")
        return frame

    def write(self, command_v):
        """Send one voltage (V) per actuator."""
        self._require_open("write")
        command = np.asarray(command_v, dtype=np.float64)
        if command.shape != (self.actuators,):
            raise DriverIOError(f"{type(self).__name__}: command must have shape ({self.actuators},), got {command.shape}")
        self._write(command)

    def close(self):
        """Close; calling it again does nothing."""
        if not self._is_open:
            return
        self._is_open = False
        self._close()

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
        return False

    def filled_channels(self):
        """The frame channels this driver's frames fill, known before it opens (the others come as NaN):
        None = every channel (the sim; a shared-memory DAQ writes whole frames, NaN where it measures
        nothing). ValueError or OSError where what decides it cannot be read (a bad DBC file): :meth:`open`
        reports the same."""
        return None

    def _require_open(self, action):
        if not self._is_open:
            raise DriverIOError(f"{type(self).__name__}: cannot {action}: the driver is closed")

    # -- to implement ---------------------------------------------------------
    @classmethod
    @abstractmethod
    def from_config(cls, config, layout, plant=None):
        """The driver a rig config (hil.config.RigConfig) describes in its [driver] and [loop] sections, not
        opened; ``layout``: the rig's hil.layout.RigLayout; ``plant``: the sim's hil.plant.PlantConfig."""

    @abstractmethod
    def _open(self):
        """Connect; set ``self.channels``."""

    @abstractmethod
    def _read(self):
        """Return the next frame."""

    @abstractmethod
    def _write(self, command_v):
        """Send a checked (actuators,) command."""

    @abstractmethod
    def _close(self):
        """Release the device."""
