"""The driver contract, run against every registered driver that can run here (today: sim)."""

import numpy as np
import pytest

import drivers
from drivers import DriverIOError, DriverUnavailableError, driver_class
from rt.build import plant_config, load_rotor
from rt.config import RigConfig


def make_sim():
    config = RigConfig()
    return driver_class("sim")(plant_config(config, load_rotor(config.sim.spec)))


FACTORIES = {"sim": make_sim}


@pytest.fixture(params=sorted(FACTORIES))
def driver(request):
    made = FACTORIES[request.param]()
    yield made
    made.close()


def test_every_registered_driver_has_a_contract_factory():
    assert set(drivers.REGISTRY) == set(FACTORIES)


def test_open_read_write_close_and_frames_advance(driver):
    with driver as opened:
        assert opened.is_open and len(opened.channels) > 12
        first = opened.read()
        assert first.shape == (len(opened.channels),) and first.dtype == np.float64
        opened.write(np.full(4, 500.0))
        second = opened.read()
        assert second[0] > first[0]  # time advanced by one period
    assert not driver.is_open


def test_close_is_idempotent_and_closed_use_is_refused(driver):
    driver.open()
    driver.close()
    driver.close()
    with pytest.raises(DriverIOError, match="closed"):
        driver.read()
    with pytest.raises(DriverIOError, match="closed"):
        driver.write(np.zeros(4))


def test_wrong_command_shape_is_refused(driver):
    with driver:
        with pytest.raises(DriverIOError, match=r"shape \(4,\)"):
            driver.write(np.zeros(3))


def test_unknown_driver_is_unavailable_with_the_list():
    with pytest.raises(DriverUnavailableError, match="unknown driver 'nope' .drivers: sim"):
        driver_class("nope")
