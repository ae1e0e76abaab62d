"""The fake DAQ (hil.daq.FakeDaq) behind a real bus endpoint: python-can (any interface) or a pseudo-terminal.

The DAQ-side endpoints are the drivers' own (:class:`drivers.canbus.CanEndpoint`,
:class:`drivers.mavlink_serial.MavlinkEndpoint`), so the fake DAQ speaks
exactly the frames and messages the rig PC's drivers take.
"""

import fcntl
import os
import struct
import termios
import tty

from drivers.canbus import COMMAND_FRAME, INPUT_FRAME, CanEndpoint, formats
from drivers.mavlink_serial import (PAYLOAD_TYPE_COMMANDS, PAYLOAD_TYPE_SAMPLES, FdPort, MavlinkEndpoint,
                                    serial_formats, serial_link_budget)
from hil.daq import FakeDaq


def can_daq(plant_config, interface="virtual", channel="rig", dbc=None, **options):
    """A FakeDaq on a python-can bus, sending DAQ_BLOCK and taking COMMAND_BLOCK of the DBC (default: the one
    generated from the plant's spec, as the rig PC's can driver does)."""
    import can

    input_format, command_format, database = formats(dbc, plant_config.rotor.spec)
    daq, command = database.get_message_by_name(INPUT_FRAME), database.get_message_by_name(COMMAND_FRAME)
    bus = can.Bus(interface=interface, channel=channel)
    endpoint = CanEndpoint(bus, daq.frame_id, daq.length, command.frame_id)
    return FakeDaq(plant_config, endpoint, input_format, command_format, on_close=bus.shutdown, **options)


def pty_daq(plant_config, samples_per_block=5, dbc="", **options):
    """A FakeDaq on the master side of a new pseudo-terminal; ``fake.device`` is the slave's path. Its blocks
    carry the channels of the DBC ``dbc`` ("": generated from the plant's spec, as the serial driver's)."""
    input_format, command_format = serial_formats(samples_per_block, dbc, spec=plant_config.rotor.spec)
    serial_link_budget(input_format, command_format, 1.0, 921_600)  # a block TUNNEL cannot hold: refused here
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line discipline: bytes pass as they are
    # the DAQ never waits for a full line: a block nobody reads is not sent (counted), so its clock (real
    # time) or its offers to a rig PC not yet there (lockstep) go on, and it ends when told to
    port = FdPort(master, drop_when_full=True)
    endpoint = MavlinkEndpoint(port, PAYLOAD_TYPE_SAMPLES, PAYLOAD_TYPE_COMMANDS, system=1)
    fds = {"master": master, "slave": slave}

    def close_line():
        """Both ends of the pty: the rig PC's reads then fail (a hang-up)."""
        for key in ("slave", "master"):
            if fds[key] is not None:
                os.close(fds[key])
                fds[key] = None

    def unread_bytes():
        """Bytes written to the line that the rig PC has not read yet (0 once the pty is closed)."""
        try:
            return struct.unpack("i", fcntl.ioctl(fds["slave"], termios.FIONREAD, b"\0\0\0\0"))[0]
        except (OSError, TypeError):  # closed meanwhile (a disconnect, the end)
            return 0

    fake = FakeDaq(plant_config, endpoint, input_format, command_format, on_disconnect=close_line,
                   on_close=close_line, unread_bytes=unread_bytes, **options)
    fake.device = os.ttyname(slave)
    return fake
