"""The ``can`` driver: sample blocks in CAN FD frames through any python-can interface.

    rt-loop --driver can --interface socketcan --channel can0 --rate 5000
    rt-loop --driver can --interface virtual --channel rig      # against tools/fake_daq.py in one process

Frames are DAQ_BLOCK (DAQ -> rig PC) and COMMAND_BLOCK (rig PC -> DAQ) of the
DBC file given, or of the DBC generated from the rig description
(:func:`drivers.dbc.generate_dbc`; for the IMS preset the same as
``drivers/dbc/ims_daq.dbc``): their block formats are derived from it and
checked against the rig's channels (:mod:`drivers.dbc`). CAN has no sequence numbers or
end-to-end check: the block's seq, sample index and CRC-32 are the driver's.
Error frames (socketcan reports controller state only so) are decoded: bus-off
and error-passive are link faults; a full transmit queue too. Reconnect policy:
the controller restarts itself (``ip link set canX type can restart-ms 100``);
the driver resumes taking blocks when they flow again, the actuators stay at
the offset until the fault is reset.
"""

from drivers.budget import can_budget
from drivers.can_errors import decode_error_frame, error_frame_bytes
from drivers.dbc import block_format, generate_dbc, load_database, load_dbc_text
from drivers.link import LinkDriver, LinkEvent, Received
from drivers.wire import WireFormatError
from dsp.clock import monotonic_ns

INPUT_FRAME = "DAQ_BLOCK"
COMMAND_FRAME = "COMMAND_BLOCK"


class CanEndpoint:
    """One end of the CAN link: python-can bus, the frame ids it sends and takes, error frames decoded.

    Used by the driver (sends COMMAND_BLOCK, takes DAQ_BLOCK) and by the fake DAQ (the reverse).
    """

    def __init__(self, bus, send_id, send_length, receive_id, fd=True):
        self.bus = bus
        self.send_id = send_id
        self.send_length = send_length
        self.receive_id = receive_id
        self.fd = fd
        self.foreign_frames = 0

    def send(self, payload):
        import can

        data = bytes(payload) + bytes(self.send_length - len(payload))
        self.bus.send(can.Message(arbitration_id=self.send_id, is_extended_id=False, is_fd=self.fd,
                                  bitrate_switch=self.fd, data=data))

    def send_corrupted(self, payload):
        """Send ``payload`` with one byte flipped inside its counts (the fake DAQ's injector)."""
        damaged = bytearray(payload)
        damaged[len(damaged) // 2] ^= 0x5A
        self.send(bytes(damaged))

    def send_condition(self, condition):
        """Send the error frame a controller in ``condition`` (bus_off, restarted, ...) sends (the fake DAQ's)."""
        self.send_error_frame(*error_frame_bytes(condition))

    def send_error_frame(self, error_class, data):
        import can

        self.bus.send(can.Message(arbitration_id=error_class, is_extended_id=False, is_error_frame=True, data=data))

    def receive(self, timeout_s):
        message = self.bus.recv(timeout_s)
        if message is None:
            return []
        arrival = monotonic_ns()
        if message.is_error_frame:
            frame = decode_error_frame(message.arbitration_id, message.data)
            return [LinkEvent(name, fault=frame.fault and name in ("bus_off", "error_passive"))
                    for name in frame.conditions]
        if message.arbitration_id != self.receive_id or message.is_remote_frame:
            self.foreign_frames += 1
            return []
        return [Received(bytes(message.data), arrival)]


def formats(dbc_path=None, spec=None):
    """(input BlockFormat, command BlockFormat, database) of a DBC file, or (``dbc_path`` empty) of the DBC
    generated from the rig description ``spec`` (a hil.spec.RotorSpec)."""
    from cantools.database import UnsupportedDatabaseFormatError

    if dbc_path:
        try:
            database = load_database(dbc_path)
        except UnsupportedDatabaseFormatError as error:
            raise WireFormatError(f"{dbc_path}: not a DBC file cantools reads ({str(error).splitlines()[0]})") from None
    elif spec is not None:
        database = load_dbc_text(generate_dbc(spec))
    else:
        raise ValueError("formats: give a DBC file or the rig's spec to generate one from")
    try:
        daq, command = database.get_message_by_name(INPUT_FRAME), database.get_message_by_name(COMMAND_FRAME)
    except KeyError as error:
        raise WireFormatError(f"{dbc_path or 'the generated DBC'}: no frame {error.args[0]!r} (a rig's DBC has "
                              f"{INPUT_FRAME} and {COMMAND_FRAME}; rt-layout --dbc FILE writes one)") from None
    return block_format(daq), block_format(command), database


def can_link_budget(input_format, command_format, rate_hz, bitrate=1_000_000, data_bitrate=5_000_000, fd=True):
    """The bus budget of the DAQ and command blocks at ``rate_hz`` samples/s on one CAN bus."""
    return can_budget((input_format.size_bytes, command_format.size_bytes),
                      (rate_hz / input_format.samples, rate_hz / command_format.samples), bitrate, data_bitrate, fd=fd)


class CanDriver(LinkDriver):
    """``CanDriver(rate_hz, layout, interface="socketcan", channel="can0", bitrate=1e6, data_bitrate=5e6, dbc="")``;
    ``dbc`` "" = generated from the rig description (``layout.spec``)."""

    def __init__(self, rate_hz, layout, interface="socketcan", channel="can0", bitrate=1_000_000,
                 data_bitrate=5_000_000, dbc="", fd=True, **link_options):
        super().__init__(rate_hz, layout, **link_options)
        self.interface = interface
        self.channel = channel
        self.bitrate = int(bitrate)
        self.data_bitrate = int(data_bitrate)
        self.dbc = dbc
        self.fd = fd
        self.endpoint = None

    @classmethod
    def from_config(cls, config, layout, plant=None):
        d = config.driver
        return cls(config.loop.rate_hz, interface=d.interface, channel=d.channel, bitrate=d.bitrate,
                   data_bitrate=d.data_bitrate, dbc=d.dbc, **cls.link_options(config, layout))

    def _prepare(self):
        self.input_format, self.command_format, self._database = formats(self.dbc, self.layout.spec)

    def _connect(self):
        import can

        command = self._database.get_message_by_name(COMMAND_FRAME)
        daq = self._database.get_message_by_name(INPUT_FRAME)
        options = {"fd": self.fd} if self.interface != "virtual" else {}
        if self.interface not in ("virtual",):
            options.update(bitrate=self.bitrate, data_bitrate=self.data_bitrate)
        try:
            bus = can.Bus(interface=self.interface, channel=self.channel, **options)
        except (can.CanError, OSError, ValueError, ImportError) as error:
            raise OSError(f"python-can interface {self.interface!r} channel {self.channel!r}: {error}") from None
        self.endpoint = CanEndpoint(bus, command.frame_id, command.length, daq.frame_id, fd=self.fd)

    def _receive(self, timeout_s):
        return self.endpoint.receive(timeout_s)

    def _send(self, payload):
        import can

        try:
            self.endpoint.send(payload)
        except can.CanOperationError as error:
            # ENOBUFS on socketcan: the transmit queue is full, the bus does not take our frames
            self.counters.events["transmit_queue_full"] = self.counters.events.get("transmit_queue_full", 0) + 1
            raise OSError(f"transmit queue full: {error}") from None

    def _disconnect(self):
        if self.endpoint is not None:
            self.endpoint.bus.shutdown()
            self.endpoint = None

    def budget(self):
        return can_link_budget(self.input_format, self.command_format, self.rate_hz, self.bitrate, self.data_bitrate,
                               self.fd)

    def describe(self):
        return f"python-can {self.interface} {self.channel}, CAN {'FD ' if self.fd else ''}{self.bitrate / 1e6:g}" + \
            (f"/{self.data_bitrate / 1e6:g}" if self.fd else "") + " Mbit/s"
