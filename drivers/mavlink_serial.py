"""The ``serial`` driver: sample blocks in MAVLink 2 TUNNEL messages, through any pymavlink connection.

    rt-loop --driver serial --device /dev/ttyUSB0 --baud 921600 --rate 2000
    rt-loop --driver serial --device udpin:0.0.0.0:14550 --rate 2000   # a network DAQ

Message choice: TUNNEL (id 385, common.xml) carries up to 128 bytes of
payload whose encoding the sender states in ``payload_type``; values above
32767 are reserved for local use, so rotorsense uses 32768 (DAQ -> rig PC,
sample blocks) and 32769 (rig PC -> DAQ, command blocks). The payload is
exactly the block of docs/wire-formats.md without its CRC-32 (MAVLink 2
has its own CRC-16 with the message's CRC_EXTRA, and an 8-bit sequence): one
decoder for CAN and serial, any MAVLink tool parses the frames, and no
custom dialect has to be generated and shipped. DEBUG_FLOAT_ARRAY was the
alternative: float32 values would double the bytes of int16 counts on a
line that carries 9 bytes per 100 us tick. The channel codings are the
DBC's (one source); blocks hold ``samples_per_block`` samples (5 by default:
8 + 5 x 12 x 2 = 128 bytes).

Loss: MAVLink CRC failures are counted as CRC failures (the block is gone:
its samples are counted lost when the next block arrives), gaps of the
MAVLink sequence apart. Reconnect policy: a read or write failure (the
device vanished, the DAQ closed the line) is a link fault; the driver
reopens the connection every 0.2 s for ``reconnect_s``; the actuators stay
at the offset until the fault is reset.
"""

import os
import select
import time

from drivers.budget import BudgetError, serial_budget
from drivers.canbus import formats
from drivers.dbc import rig_formats
from drivers.link import LinkDriver, LinkEvent, Received
from drivers.wire import BlockFormat
from dsp.clock import monotonic_ns
from hil.daq import LineFull

os.environ.setdefault("MAVLINK20", "1")

PAYLOAD_TYPE_SAMPLES = 32768
PAYLOAD_TYPE_COMMANDS = 32769
TUNNEL_PAYLOAD_BYTES = 128
TUNNEL_FIELD_BYTES = 5  # target_system, target_component, payload_type (2), payload_length
DEFAULT_SAMPLES_PER_BLOCK = 5


def serial_formats(samples_per_block=DEFAULT_SAMPLES_PER_BLOCK, dbc="", spec=None):
    """(input, command) BlockFormats of the serial link, no CRC-32: the channel codings of the DBC file
    ``dbc``, or ("") those the rig description ``spec`` gives (:func:`drivers.dbc.rig_formats`)."""
    if not dbc:
        if spec is None:
            raise ValueError("serial_formats: give a DBC file or the rig's spec")
        return rig_formats(spec, samples_per_block, crc=False)
    daq, command, _ = formats(dbc, spec)
    return (BlockFormat(daq.channels, samples_per_block, daq.count_bytes, crc=False),
            BlockFormat(command.channels, samples_per_block, command.count_bytes, crc=False))


def serial_link_budget(input_format, command_format, rate_hz, baud):
    """The bus budget of blocks in TUNNEL messages at ``rate_hz`` samples/s over ``baud`` (8N1)."""
    if input_format.size_bytes > TUNNEL_PAYLOAD_BYTES:
        most = (TUNNEL_PAYLOAD_BYTES - 8) // (len(input_format.channels) * input_format.count_bytes)
        raise BudgetError(f"a block of {input_format.samples} samples is {input_format.size_bytes} bytes, a TUNNEL "
                          f"message holds {TUNNEL_PAYLOAD_BYTES}: use at most {most} samples per block")
    overhead = TUNNEL_FIELD_BYTES
    return serial_budget((input_format.size_bytes + overhead, command_format.size_bytes + overhead),
                         (rate_hz / input_format.samples, rate_hz / command_format.samples), baud)


class FdPort:
    """A file descriptor as a byte port (the fake DAQ's pty master), never blocking in a write.

    With nobody reading the other end, a blocking write into a full pty waits for ever, and it holds
    the line so that closing it waits too: the fake DAQ could then end neither on its own nor on
    Ctrl-C. The fd is made non-blocking: a write waits for room in short selects, so closing the line
    never waits for it, and after ``write_timeout_s`` without room it raises OSError, which ends the
    DAQ's thread with the reason (long enough for a rig PC that is still compiling its loop). With
    ``drop_when_full`` (a real-time DAQ: its sample clock never waits for the line) a message the line
    has no room for at all raises :class:`hil.daq.LineFull` instead, and nothing of it is written; one
    the line took in part is finished if room comes within ``finish_s`` (one block period is plenty for a
    reader), else it is cut there and LineFull raised: the clock stalls that long at most, and the
    reader's parser discards the cut message (a real line's overrun does the same).
    """

    def __init__(self, fd, write_timeout_s=60.0, drop_when_full=False, finish_s=0.01):
        self.fd = fd
        self.write_timeout_s = write_timeout_s
        self.drop_when_full = drop_when_full
        self.finish_s = finish_s
        os.set_blocking(fd, False)

    def write(self, data):
        view = memoryview(data)
        deadline = time.monotonic() + (self.finish_s if self.drop_when_full else self.write_timeout_s)
        first = True
        while view:
            try:
                written = os.write(self.fd, view)
            except BlockingIOError:  # no room at all just now: wait for some below
                written = 0
                if first and self.drop_when_full:
                    raise LineFull("the line has no room: nobody reads it") from None
            first = False
            view = view[written:]
            if view:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    if self.drop_when_full:
                        raise LineFull(f"the line took {len(data) - len(view)} of {len(data)} bytes: cut")
                    raise OSError(f"the line took no data for {self.write_timeout_s:g} s: nobody reads it")
                select.select([], [self.fd], [], min(remaining, 0.1))

    def read(self, timeout_s):
        ready, _, _ = select.select([self.fd], [], [], timeout_s)
        if not ready:
            return b""
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return b""
        if not data:
            raise OSError("the other end closed the line")
        return data


class MavutilPort:
    """A pymavlink connection (serial device, udp, tcp) as a byte port."""

    def __init__(self, connection):
        self.connection = connection

    def write(self, data):
        if self.connection.write(data) == -1 or getattr(self.connection, "portdead", False):
            raise OSError(f"{self.connection.address}: write failed, the device is gone")

    def read(self, timeout_s):
        if not self.connection.select(timeout_s):
            return b""
        return self.connection.recv(4096) or b""


class MavlinkEndpoint:
    """One end of the MAVLink link: TUNNEL messages of ``send_type`` out, of ``receive_type`` in."""

    def __init__(self, port, send_type, receive_type, system, component=1):
        from pymavlink.dialects.v20 import common

        self._common = common
        self.port = port
        self.send_type = send_type
        self.receive_type = receive_type
        self.mav = common.MAVLink(port, system, component)
        self.mav.robust_parsing = True
        self._last_seq = None

    def send(self, payload):
        if len(payload) > TUNNEL_PAYLOAD_BYTES:
            raise ValueError(f"a {len(payload)}-byte block exceeds TUNNEL's {TUNNEL_PAYLOAD_BYTES} bytes")
        data = list(payload) + [0] * (TUNNEL_PAYLOAD_BYTES - len(payload))
        self.mav.send(self._common.MAVLink_tunnel_message(0, 0, self.send_type, len(payload), data))

    def encode(self, payload):
        """The bytes :meth:`send` would write (the fake DAQ corrupts them on purpose)."""
        data = list(payload) + [0] * (TUNNEL_PAYLOAD_BYTES - len(payload))
        message = self._common.MAVLink_tunnel_message(0, 0, self.send_type, len(payload), data)
        frame = message.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return frame

    def send_corrupted(self, payload):
        """Write the message of ``payload`` with one byte of its payload flipped: its CRC fails."""
        message = bytearray(self.encode(payload))
        message[10 + TUNNEL_FIELD_BYTES + 4] ^= 0x5A  # inside the block, past the MAVLink 2 header
        self.port.write(bytes(message))

    def receive(self, timeout_s):
        data = self.port.read(timeout_s)
        if not data:
            return []
        arrival = monotonic_ns()
        items = []
        for message in self.mav.parse_buffer(data) or []:
            kind = message.get_type()
            if kind == "BAD_DATA":
                reason = getattr(message, "reason", "")
                items.append(LinkEvent("crc_failure" if "CRC" in reason else "bad_data", detail=reason))
                continue
            if kind != "TUNNEL" or message.payload_type != self.receive_type:
                continue
            seq = message.get_seq()
            if self._last_seq is not None and (seq - self._last_seq - 1) % 256:
                items.append(LinkEvent("mavlink_seq_gap"))
            self._last_seq = seq
            items.append(Received(bytes(message.payload[:message.payload_length]), arrival))
        return items


class SerialDriver(LinkDriver):
    """``SerialDriver(rate_hz, layout, device="/dev/ttyUSB0", baud=921600, samples_per_block=5, dbc="")``."""

    # a tty hands a full buffer over in pieces (the kernel moves it on asynchronously, later under load):
    # a backlog may pause for a millisecond or two, a live DAQ pauses a whole block period between blocks
    backlog_quiet = 0.8

    def __init__(self, rate_hz, layout, device="/dev/ttyUSB0", baud=921_600,
                 samples_per_block=DEFAULT_SAMPLES_PER_BLOCK, dbc="", **link_options):
        super().__init__(rate_hz, layout, **link_options)
        self.device = device
        self.baud = int(baud)
        self.samples_per_block = int(samples_per_block)
        self.dbc = dbc
        self.endpoint = None

    @classmethod
    def from_config(cls, config, layout, plant=None):
        d = config.driver
        return cls(config.loop.rate_hz, device=d.device, baud=d.baud, samples_per_block=d.samples_per_block,
                   dbc=d.dbc, **cls.link_options(config, layout))

    def _open_connection(self):
        from pymavlink import mavutil

        connection = mavutil.mavlink_connection(self.device, baud=self.baud, source_system=255, source_component=1,
                                                dialect="common")
        return MavlinkEndpoint(MavutilPort(connection), PAYLOAD_TYPE_COMMANDS, PAYLOAD_TYPE_SAMPLES, 255)

    def _prepare(self):
        self.input_format, self.command_format = serial_formats(self.samples_per_block, self.dbc, self.layout.spec)

    def _connect(self):
        try:
            self.endpoint = self._open_connection()
        except Exception as error:  # noqa: BLE001 - serial, socket and pymavlink errors alike
            raise OSError(f"pymavlink connection {self.device!r}: {error}") from None

    def _receive(self, timeout_s):
        if self.endpoint is None:
            time.sleep(timeout_s)
            return []
        try:
            return self.endpoint.receive(timeout_s)
        except Exception as error:  # noqa: BLE001
            return [LinkEvent("disconnect", fault=True, detail=str(error))]

    def _send(self, payload):
        if self.endpoint is None:
            raise OSError("the connection is down")
        self.endpoint.send(payload)  # a failure is a link fault (LinkDriver); the rx thread reconnects

    def _recover(self):
        self._drop_connection()
        deadline = time.monotonic() + self.reconnect_s
        while self._running.is_set() and time.monotonic() < deadline:
            time.sleep(0.2)
            try:
                self.endpoint = self._open_connection()
                return True
            except Exception:  # noqa: BLE001 - not back yet
                continue
        return False

    def _drop_connection(self):
        endpoint, self.endpoint = self.endpoint, None
        if endpoint is not None:
            try:
                endpoint.port.connection.close()
            except Exception:  # noqa: BLE001 - closing a dead port may fail too; counted, nothing else to do
                self.counters.events["close_failed"] = self.counters.events.get("close_failed", 0) + 1

    def _disconnect(self):
        self._drop_connection()

    def budget(self):
        return serial_link_budget(self.input_format, self.command_format, self.rate_hz, self.baud)

    def describe(self):
        return f"MAVLink 2 TUNNEL over {self.device} at {self.baud} baud"
