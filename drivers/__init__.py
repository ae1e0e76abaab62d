"""Driver adapters behind one interface: ``open``, ``read``, ``write``, idempotent ``close``.

Drivers are looked up by name in :data:`REGISTRY` and imported lazily, so an
optional package missing for one driver (python-can, pymavlink) never breaks
``import drivers`` or the others. See docs/drivers.md for the contract.
"""

import importlib

from drivers.base import (Driver, DriverError, DriverInitError, DriverIOError, DriverTimeoutError,
                          DriverUnavailableError)

REGISTRY = {
    "sim": ("drivers.sim", "SimDriver"),
    "can": ("drivers.canbus", "CanDriver"),
    "serial": ("drivers.mavlink_serial", "SerialDriver"),
    "shm": ("drivers.shm", "ShmDriver"),
    "replay": ("drivers.replay", "ReplayDriver"),
}


def driver_class(name):
    """The driver class registered as ``name`` (DriverUnavailableError if unknown or not installable)."""
    try:
        module_name, class_name = REGISTRY[name]
    except KeyError:
        raise DriverUnavailableError(f"unknown driver {name!r} (drivers: {', '.join(sorted(REGISTRY))})") from None
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise DriverUnavailableError(f"driver {name!r} needs a package that is not installed: {error}") from None
    return getattr(module, class_name)


__all__ = ["REGISTRY", "Driver", "DriverError", "DriverInitError", "DriverIOError", "DriverTimeoutError",
           "DriverUnavailableError", "driver_class"]
