"""CAN error frames, decoded as Linux's SocketCAN writes them (include/uapi/linux/can/error.h).

SocketCAN reports the controller's state only through error frames: the
error class in the identifier bits, details in the data bytes. python-can
hands them over as messages with ``is_error_frame`` set and the class bits
in ``arbitration_id``. Bus-off and error-passive are faults (the node may
no longer transmit, or soon will not); warnings, protocol and ACK errors are
counted. The numbers are the kernel's ABI.
"""

from dataclasses import dataclass

ERR_TX_TIMEOUT = 0x001
ERR_LOSTARB = 0x002
ERR_CRTL = 0x004
ERR_PROT = 0x008
ERR_TRX = 0x010
ERR_ACK = 0x020
ERR_BUSOFF = 0x040
ERR_BUSERROR = 0x080
ERR_RESTARTED = 0x100

# data[1] when ERR_CRTL is set
CRTL_RX_OVERFLOW = 0x01
CRTL_TX_OVERFLOW = 0x02
CRTL_RX_WARNING = 0x04
CRTL_TX_WARNING = 0x08
CRTL_RX_PASSIVE = 0x10
CRTL_TX_PASSIVE = 0x20
CRTL_ACTIVE = 0x40

CLASS_NAMES = ((ERR_TX_TIMEOUT, "tx_timeout"), (ERR_LOSTARB, "lost_arbitration"), (ERR_PROT, "protocol_error"),
               (ERR_TRX, "transceiver_error"), (ERR_ACK, "no_ack"), (ERR_BUSERROR, "bus_error"))
CRTL_NAMES = ((CRTL_RX_OVERFLOW, "rx_overflow"), (CRTL_TX_OVERFLOW, "tx_overflow"),
              (CRTL_RX_WARNING, "rx_warning"), (CRTL_TX_WARNING, "tx_warning"), (CRTL_ACTIVE, "error_active"))


@dataclass(frozen=True)
class ErrorFrame:
    """What one error frame says: the names of its conditions, and whether one of them is a fault."""

    conditions: tuple
    fault: bool


def decode_error_frame(error_class, data):
    """Decode the class bits (``arbitration_id`` of the error frame) and its data bytes."""
    data = bytes(data) + bytes(8)
    conditions = []
    fault = False
    if error_class & ERR_BUSOFF:
        conditions.append("bus_off")
        fault = True
    if error_class & ERR_CRTL:
        controller = data[1]
        if controller & (CRTL_RX_PASSIVE | CRTL_TX_PASSIVE):
            conditions.append("error_passive")
            fault = True
        conditions += [name for bit, name in CRTL_NAMES if controller & bit]
    if error_class & ERR_RESTARTED:
        conditions.append("restarted")
    conditions += [name for bit, name in CLASS_NAMES if error_class & bit]
    return ErrorFrame(tuple(conditions) or ("unspecified_error",), fault)


def error_frame_bytes(*conditions):
    """(class bits, data (8,)) of an error frame stating ``conditions`` (names as decoded): the fake DAQ's injector."""
    error_class, data = 0, bytearray(8)
    for condition in conditions:
        if condition == "bus_off":
            error_class |= ERR_BUSOFF
        elif condition == "error_passive":
            error_class |= ERR_CRTL
            data[1] |= CRTL_TX_PASSIVE | CRTL_RX_PASSIVE
        elif condition == "restarted":
            error_class |= ERR_RESTARTED
        elif condition in dict((n, b) for b, n in CRTL_NAMES):
            error_class |= ERR_CRTL
            data[1] |= dict((n, b) for b, n in CRTL_NAMES)[condition]
        elif condition in dict((n, b) for b, n in CLASS_NAMES):
            error_class |= dict((n, b) for b, n in CLASS_NAMES)[condition]
        else:
            raise ValueError(f"unknown error condition {condition!r}")
    return error_class, bytes(data)
