"""The devices a loop talks through: CAN interfaces, USB serial adapters, /dev/shm for the shm driver.

None of them is needed by every rig: a machine without CAN interfaces is OK
for --driver serial or shm, and the lines say which driver needs what.
"""

import json
import os
import stat
import struct

from drivers import shm_layout as sl
from rt.doctor.report import FAIL, OK, WARN, Finding

ARPHRD_CAN = "280"
CAN_FD_MTU = "72"
CAN_UP_FIX = "ip link set {name} up type can bitrate 1000000 dbitrate 5000000 fd on restart-ms 100 (or a " \
             "systemd-networkd .network file, docs/deployment.md)"


def can_details(host, name):
    """(the linkinfo of ``ip -details -json link show dev NAME``, None) or (None, why)."""
    out, why = host.command(["ip", "-details", "-json", "link", "show", "dev", name])
    if out is None:
        return None, why
    try:
        return json.loads(out)[0].get("linkinfo", {}), None
    except (ValueError, IndexError, AttributeError, TypeError):
        return None, "ip printed no JSON link"


def can(host, cpu):
    """Every CAN interface (type 280): up, CAN FD (MTU 72), bit rates, controller state and restart-ms."""
    names = [n for n in host.listdir("/sys/class/net") if host.read(f"/sys/class/net/{n}/type")[0] == ARPHRD_CAN]
    if not names:
        return [Finding("can", OK, "no CAN interface (needed for --driver can only; docs/deployment.md sets one "
                        "up, vcan for tests)")]
    findings = []
    for name in names:
        state, _ = host.read(f"/sys/class/net/{name}/operstate")
        mtu, _ = host.read(f"/sys/class/net/{name}/mtu")
        info, why = can_details(host, name)
        data = {"interface": name, "operstate": state, "mtu": mtu}
        kind = (info or {}).get("info_kind")
        if kind == "vcan" or (info is None and host.link_name(f"/sys/class/net/{name}/device") is None):
            verdict = OK if state in ("up", "unknown") else WARN
            findings.append(Finding("can", verdict, f"{name}: virtual (vcan), {state}, MTU {mtu} (for tests: "
                                    "rt-fake-daq --link can --channel " + name + ")",
                                    "" if verdict == OK else f"ip link set {name} up", data))
            continue
        problems = []
        details = ""
        if info is not None:
            can_data = info.get("info_data", {})
            bitrate = can_data.get("bittiming", {}).get("bitrate")
            dbitrate = can_data.get("data_bittiming", {}).get("bitrate")
            modes = can_data.get("ctrlmode", [])
            controller = can_data.get("state")
            restart = can_data.get("restart_ms")
            data.update(bitrate=bitrate, data_bitrate=dbitrate, ctrlmode=modes, state=controller, restart_ms=restart)
            details = (f", bitrate {bitrate}, data bitrate {dbitrate}, FD {'on' if 'FD' in modes else 'off'}, "
                       f"controller {controller}, restart-ms {restart}")
            if controller == "BUS-OFF":
                problems.append("the controller is bus-off")
            if not restart:
                problems.append("restart-ms 0: a bus-off needs a manual restart")
        else:
            details = f" (bit rates not read: {why})"
        if state != "up":
            problems.append(f"it is {state}")
        if mtu != CAN_FD_MTU:
            problems.append(f"MTU {mtu}, not 72: CAN FD is off (the DBC's frames are 64-byte CAN FD frames)")
        found = f"{name}: {state}, MTU {mtu}{details}"
        if problems:
            findings.append(Finding("can", WARN, f"{found}; {'; '.join(problems)}", CAN_UP_FIX.format(name=name),
                                    data))
        else:
            findings.append(Finding("can", OK, found, data=data))
    return findings


def serial(host, cpu):
    """USB serial adapters: who may open them, and the FTDI latency timer (16 ms by default: a block of
    samples waits up to that long in the adapter)."""
    devices = [d for d in host.listdir("/dev") if d.startswith(("ttyUSB", "ttyACM"))]
    if not devices:
        return [Finding("serial", OK, "no USB serial adapter (/dev/ttyUSB*, /dev/ttyACM*; needed for --driver "
                        "serial only)")]
    findings = []
    for device in devices:
        driver = host.link_name(f"/sys/class/tty/{device}/device/driver")
        data = {"device": f"/dev/{device}", "driver": driver}
        problems, fixes = [], []
        latency, why = host.read(f"/sys/bus/usb-serial/devices/{device}/latency_timer")
        if latency is not None:
            data["latency_timer_ms"] = latency
            if latency.isdigit() and int(latency) > 1:
                problems.append(f"latency timer {latency} ms (a block waits in the adapter that long)")
                fixes.append(f"echo 1 > /sys/bus/usb-serial/devices/{device}/latency_timer, for good a udev rule "
                             "(docs/deployment.md)")
        elif driver == "ftdi_sio":
            problems.append(f"cannot read its latency timer ({why})")
            fixes.append("check /sys/bus/usb-serial/devices/ by hand")
        if host.is_this_machine and not os.access(host.path(f"/dev/{device}"), os.R_OK | os.W_OK):
            problems.append("this user cannot open it")
            fixes.append("add the user to the dialout group (or a udev rule's GROUP=)")
        found = f"/dev/{device} ({driver or 'driver unknown'})"
        if problems:
            findings.append(Finding("serial", WARN, f"{found}: {'; '.join(problems)}", "; ".join(fixes), data))
        else:
            extra = f", latency timer {latency} ms" if latency is not None else ""
            findings.append(Finding("serial", OK, found + extra, data=data))
    return findings


def shared_memory(host, cpu, needed_bytes):
    """/dev/shm for --driver shm: a tmpfs with room for a segment of ``needed_bytes``; segments left there."""
    if not host.exists("/dev/shm"):
        return Finding("shm", FAIL, "no /dev/shm: --driver shm cannot make its segment",
                       "mount a tmpfs there (mount -t tmpfs tmpfs /dev/shm; systemd does at boot)")
    try:
        stat = os.statvfs(host.path("/dev/shm"))
        free = stat.f_bavail * stat.f_frsize
    except OSError as error:
        return Finding("shm", WARN, f"cannot stat /dev/shm ({error.strerror})", "check the mount by hand")
    mounts, _ = host.read("/proc/mounts")
    fs = next((line.split()[2] for line in (mounts or "").splitlines()
               if len(line.split()) > 2 and line.split()[1] == "/dev/shm"), None)
    left = _segments(host)
    data = {"free_bytes": free, "needed_bytes": needed_bytes, "filesystem": fs, "segments": left}
    if free < needed_bytes:
        return Finding("shm", FAIL, f"/dev/shm has {free / 2**20:.1f} MiB free, a segment of this rig needs "
                       f"{needed_bytes / 2**20:.1f} MiB", "mount -o remount,size=64M /dev/shm (or free it)", data)
    dead = [s for s in left if s["state"] != "ended" and s["writer_alive"] is False]
    where = f"{free / 2**20:.0f} MiB free ({fs or 'filesystem unknown'}), a segment of this rig needs " \
            f"{needed_bytes / 2**20:.1f} MiB"
    if fs is not None and fs != "tmpfs":
        return Finding("shm", WARN, f"/dev/shm is {fs}, not tmpfs: {where}", "mount a tmpfs on /dev/shm", data)
    if dead:
        names = ", ".join(s["path"] for s in dead)
        return Finding("shm", WARN, f"{where}; left by a DAQ that died: {names}",
                       "the next rt-fake-daq replaces it; a DAQ of your own should remove it at start (rm it)", data)
    return Finding("shm", OK, where + (f"; {len(left)} segment(s) there" if left else ""), data=data)


def _segments(host):
    """The rotorsense segments under /dev/shm: path, writer pid, its state, whether the pid lives."""
    found = []
    for name in host.listdir("/dev/shm"):
        path = host.path(f"/dev/shm/{name}")
        try:  # regular files only: opening a FIFO there would wait for a writer forever
            if not stat.S_ISREG(os.lstat(path).st_mode):
                continue
            with open(path, "rb") as handle:
                head = handle.read(sl.HEADER_BYTES)
        except OSError:
            continue
        if len(head) < sl.HEADER_BYTES or head[:8] != sl.MAGIC:
            continue
        words = struct.unpack_from("<64q", head)
        pid, state = words[sl.H_WRITER_PID], words[sl.H_WRITER_STATE]
        alive = sl.pid_alive(pid) if host.is_this_machine else None
        found.append({"path": f"/dev/shm/{name}", "writer_pid": pid, "writer_alive": alive,
                      "state": {sl.WRITER_PREPARING: "preparing", sl.WRITER_STREAMING: "streaming",
                                sl.WRITER_ENDED: "ended"}.get(state, str(state))})
    return found

