"""The driver contract, run against every registered driver: sim, can (python-can's virtual bus, the fake DAQ
on the other end), serial (a real pseudo-terminal, the fake DAQ on its master side), shm (a segment under
/dev/shm, the fake DAQ's compiled clock writing it) and replay (a recording)."""

import uuid
from pathlib import Path

import numpy as np
import pytest

import drivers
from drivers import DriverIOError, DriverUnavailableError, driver_class
from drivers.fake_daq import can_daq, pty_daq
from drivers.shm_daq import ShmDaq
from hil.rig import model_rotor, plant_config, rig_layout
from rt.session import run
from hil.config import RigConfig, overlay
from rt.links import CAN_RATE_HZ, SERIAL_RATE_HZ, unique_channel


def _plant(rate_hz):
    config = RigConfig().replace("loop", rate_hz=rate_hz)
    return plant_config(config, model_rotor(config))


def _with_daq(request, daq):
    daq.start()

    def finish():
        daq.stop()
        daq.close()

    request.addfinalizer(finish)


def _layout():
    return rig_layout(model_rotor(RigConfig()))


def make_sim(request):
    return driver_class("sim")(_plant(10_000.0))


def make_can(request):
    channel = unique_channel()
    _with_daq(request, can_daq(_plant(CAN_RATE_HZ), interface="virtual", channel=channel, pace="lockstep"))
    return driver_class("can")(CAN_RATE_HZ, _layout(), interface="virtual", channel=channel, watchdog_s=2.0)


def make_serial(request):
    daq = pty_daq(_plant(SERIAL_RATE_HZ), pace="lockstep")
    _with_daq(request, daq)
    return driver_class("serial")(SERIAL_RATE_HZ, _layout(), device=daq.device, watchdog_s=2.0)


@pytest.fixture(scope="module")
def sim_recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "run.h5"
    assert run(overlay(RigConfig(), pace="fast", duration_s=0.05), record=path).exit_status == 0
    return path


def make_shm(request):
    path = Path("/dev/shm") / f"rotorsense-contract-{uuid.uuid4().hex[:12]}"
    _with_daq(request, ShmDaq(_plant(10_000.0), path=path, pace="lockstep"))
    return driver_class("shm")(10_000.0, _layout(), path=path, watchdog_s=2.0)


def make_replay(request):
    return driver_class("replay")(request.getfixturevalue("sim_recording"), _layout(), pace="fast")


FACTORIES = {"sim": make_sim, "can": make_can, "serial": make_serial, "shm": make_shm, "replay": make_replay}


@pytest.fixture(params=sorted(FACTORIES))
def driver(request):
    made = FACTORIES[request.param](request)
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
    with pytest.raises(DriverUnavailableError, match="unknown driver 'nope' .drivers: can, replay, serial, shm, sim"):
        driver_class("nope")
