"""The documented link rigs run against the fake DAQ in one process: python-can's virtual bus or a real pty.

Config builders at the link rates docs/drivers.md documents (CAN FD at 5 kHz, MAVLink serial at 2 kHz),
the fake DAQ a config's driver talks to, one DAQ-paced run, and the 1X amplitude of a recorded column: what
the link tests and ``tools/bench_links.py`` share.
"""

import itertools
import os

import numpy as np

from drivers.fake_daq import can_daq, pty_daq
from hil.rig import model_rotor, plant_config
from rt.build import build
from hil.config import RigConfig
from rt.runner import run_against_daq

CAN_RATE_HZ = 5000.0  # 12 channels and 4 commands at 10 kHz do not fit CAN FD 1/5 Mbit/s; at 5 kHz they do
SERIAL_RATE_HZ = 2000.0  # 921600 baud carries 12 int16 channels at 2 kHz in blocks of 5 samples
_channels = itertools.count()


def unique_channel():
    """A virtual CAN channel no other run in this process uses (the virtual bus is per process, shared by name)."""
    return f"test-{os.getpid()}-{next(_channels)}"


def link_config(driver_fields, rate_hz, **sections):
    """A rig config for ``driver`` at ``rate_hz`` (the self-sensing filter derived from the rate)."""
    cfg = RigConfig().replace("loop", rate_hz=rate_hz, duration_s=0.4, pace="fast")
    cfg = cfg.replace("driver", **driver_fields)
    for section, changes in sections.items():
        cfg = cfg.replace(section, **changes)
    return cfg


def fake_daq_for(cfg, **options):
    """The fake DAQ the config's driver talks to, with the plant the sim driver would run, sending the blocks
    of the config's ``[driver].dbc``."""
    plant = plant_config(cfg.replace("driver", name="sim"), model_rotor(cfg))
    if cfg.driver.name == "can":
        return can_daq(plant, interface="virtual", channel=cfg.driver.channel, dbc=cfg.driver.dbc or None, **options)
    return pty_daq(plant, samples_per_block=cfg.driver.samples_per_block, dbc=cfg.driver.dbc, **options)


def can_setup(**sections):
    channel = unique_channel()
    return link_config({"name": "can", "interface": "virtual", "channel": channel, "watchdog_ms": 500.0},
                       CAN_RATE_HZ, **sections)


def serial_config(device, **sections):
    return link_config({"name": "serial", "device": device, "watchdog_ms": 500.0}, SERIAL_RATE_HZ,
                       safety={"watchdog_ticks": 25}, **sections)


def run_against(cfg, daq):
    """Run the loop of ``cfg`` with ``daq`` on the other end; (setup, ring rows, summary, daq)."""
    setup = build(cfg)
    run = run_against_daq(setup, daq)
    rows, _ = setup.ring.reader().read()
    return setup, rows, run.summary(), daq


def one_x_amplitude(rows, column, speed_rpm):
    """0-peak amplitude of the 1X of ``rows[:, column]`` at ``speed_rpm``: a least-squares fit of cos, sin and
    an offset over the rows' time column (column 0, s); rows (n, columns) of a ring or a recording."""
    t = rows[:, 0]
    omega = 2 * np.pi * speed_rpm / 60
    basis = np.column_stack([np.cos(omega * t), np.sin(omega * t), np.ones_like(t)])
    coeffs, *_ = np.linalg.lstsq(basis, rows[:, column], rcond=None)
    return abs(coeffs[0] - 1j * coeffs[1])
