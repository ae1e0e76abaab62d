"""The kernel and the loop's core: PREEMPT_RT, isolated cores, the frequency governor, where interrupts land.

Each function takes the :class:`~rt.doctor.host.Host` and the loop's core
(``cpu``; rt-loop pins its loop to the last core it may use) and returns a
:class:`~rt.doctor.report.Finding`.
"""

import re

from rt.doctor.host import format_cpu_list, parse_cpu_list
from rt.doctor.report import OK, WARN, Finding

RT_KERNEL_FIX = ("boot a PREEMPT_RT kernel (Debian: apt install linux-image-rt-amd64; Ubuntu: pro enable "
                 "realtime-kernel; or build with CONFIG_PREEMPT_RT=y)")


def kernel(host, cpu):
    """PREEMPT_RT: /sys/kernel/realtime is 1 on an RT kernel; /proc/version names the preemption model."""
    realtime, _ = host.read("/sys/kernel/realtime")
    version, why = host.read("/proc/version")
    data = {"realtime": realtime, "version": version}
    if realtime == "1":
        return Finding("kernel", OK, f"PREEMPT_RT ({_release(version) or 'version unread'})", data=data)
    if version is None:
        return Finding("kernel", WARN, f"cannot read /proc/version ({why}): the preemption model is unknown",
                       RT_KERNEL_FIX, data)
    if not version.startswith("Linux version "):
        return Finding("kernel", WARN, f"unrecognised kernel string in /proc/version: {version[:80]!r}",
                       "check the kernel by hand (uname -v names PREEMPT_RT on an RT kernel)", data)
    release = _release(version)
    if re.search(r"\bPREEMPT[_ ]RT\b", version):
        return Finding("kernel", OK, f"PREEMPT_RT ({release})", data=data)
    model = next((m for m in ("PREEMPT_DYNAMIC", "PREEMPT") if re.search(rf"\b{m}\b", version)), None)
    found = (f"not PREEMPT_RT: {release}, {model}" if model else f"not PREEMPT_RT: {release}, no preemption")
    return Finding("kernel", WARN, found + " (expect stalls of hundreds of us under load: late commands)",
                   RT_KERNEL_FIX, data)


def _release(version):
    words = (version or "").split()
    return words[2] if len(words) > 2 and words[:2] == ["Linux", "version"] else None


def isolation(host, cpu):
    """isolcpus / nohz_full / rcu_nocbs on the kernel command line (nohz_full CPUs are RCU no-callback CPUs
    too), and /sys's list of isolated CPUs."""
    cmdline, why = host.read("/proc/cmdline")
    fix = (f"add isolcpus={cpu} nohz_full={cpu} rcu_nocbs={cpu} irqaffinity=<the other cores> to the kernel "
           "command line (GRUB_CMDLINE_LINUX in /etc/default/grub, then update-grub and reboot)")
    if cmdline is None:
        return Finding("isolation", WARN, f"cannot read /proc/cmdline ({why})", fix)
    options = dict(word.partition("=")[::2] for word in cmdline.split() if "=" in word)
    last_cpu = _last_cpu(host)
    data, parsed, missing, odd = {}, {}, [], []
    for name in ("isolcpus", "nohz_full", "rcu_nocbs"):
        if name not in options:
            continue
        try:
            parsed[name] = parse_cpu_list(options[name], last_cpu)
        except ValueError:
            odd.append(f"{name}={options[name]!r}")
            continue
        data[name] = format_cpu_list(parsed[name])
    if "nohz_full" in parsed:  # the kernel makes every nohz_full CPU an RCU no-callback CPU
        parsed["rcu_nocbs"] = parsed.get("rcu_nocbs", set()) | parsed["nohz_full"]
    for name in ("isolcpus", "nohz_full", "rcu_nocbs"):
        if name not in parsed:
            missing.append(name)
        elif cpu not in parsed[name]:
            missing.append(f"{name} (lists {format_cpu_list(parsed[name]) or 'nothing'})")
    isolated, _ = host.read("/sys/devices/system/cpu/isolated")
    data["isolated"] = isolated
    if odd:
        return Finding("isolation", WARN, f"cannot parse {', '.join(odd)} on the kernel command line", fix, data)
    if not missing:
        return Finding("isolation", OK, f"core {cpu} isolated (isolcpus, nohz_full, rcu_nocbs)", data=data)
    return Finding("isolation", WARN, f"core {cpu} not isolated: no {', '.join(missing)} for it (other tasks, "
                   "timer ticks and RCU callbacks run on the loop's core)", fix, data)


def _last_cpu(host):
    """The highest CPU number the kernel knows (/sys/devices/system/cpu/possible), for ``N`` in CPU lists."""
    possible, _ = host.read("/sys/devices/system/cpu/possible")
    try:
        return max(parse_cpu_list(possible)) if possible else None
    except ValueError:
        return None


def governor(host, cpu):
    """The loop core's cpufreq governor: ``performance`` keeps the clock from ramping down between ticks."""
    base = f"/sys/devices/system/cpu/cpu{cpu}/cpufreq"
    fix = f"cpupower frequency-set -g performance (or echo performance > {base}/scaling_governor)"
    if not host.exists(base):
        return Finding("governor", OK, f"no cpufreq for core {cpu} (a VM, or the firmware sets the clock): "
                       "nothing to set", data={"governor": None})
    value, why = host.read(f"{base}/scaling_governor")
    if value is None:
        return Finding("governor", WARN, f"cannot read {base}/scaling_governor ({why})", fix)
    if value == "performance":
        return Finding("governor", OK, f"core {cpu}: performance", data={"governor": value})
    return Finding("governor", WARN, f"core {cpu}: {value} (the clock ramps down between ticks: slower, "
                   "jittery ticks)", fix, {"governor": value})


# interrupts of the devices a rig PC's loop talks through, by the names drivers give them in /proc/interrupts
SERIAL_IRQ = re.compile(r"^(ttyS\d+|ttyUSB|serial|xhci_hcd|ehci_hcd|ohci_hcd|uhci_hcd)")
CAN_DRIVER_IRQ = re.compile(r"^(peak_pci|peak_pciefd|kvaser_pci|kvaser_pciefd|ems_pci|plx_pci|sja1000|m_can|tcan4x5x|"
                            r"flexcan|mcp251x|mcp251xfd|c_can|ifi_canfd|ctucanfd|esd_402_pci|can\d)")
PCI_ADDRESS = re.compile(r"[0-9a-f]{4}:[0-9a-f]{2}:[0-9a-f]{2}\.[0-9a-f]")


def net_devices(host):
    """{interface: (kind, device name, IRQ numbers from sysfs)} of the network and CAN interfaces that have a
    device (lo, ifb, veth: none). The IRQs: the device's MSI vectors, or its parent's (a virtio NIC sits on
    a PCI function), and its legacy ``irq``."""
    found = {}
    for iface in host.listdir("/sys/class/net"):
        base = f"/sys/class/net/{iface}/device"
        device = host.link_name(base)
        if device is None:
            continue
        kind, _ = host.read(f"/sys/class/net/{iface}/type")
        irqs = {n for n in host.listdir(f"{base}/msi_irqs") if n.isdigit()}
        if not irqs and not PCI_ADDRESS.fullmatch(device):  # a virtio device: its PCI function holds the vectors
            irqs = {n for n in host.listdir(f"{base}/../msi_irqs") if n.isdigit()}
        legacy, _ = host.read(f"{base}/irq")
        if not irqs and legacy and legacy.isdigit() and legacy != "0":  # INTx only when no MSI (else unused)
            irqs.add(legacy)
        found[iface] = ("CAN" if kind == "280" else "NIC", device, irqs)
    return found


def _named(token, iface, device):
    """Whether an action name in /proc/interrupts is the interface's: ``enp3s0``, ``enp3s0-rx-0``,
    ``virtio2-input.0``, ``mlx5_comp0@pci:0000:03:00.0`` (not ``eth10`` for ``eth1``)."""
    for name in (iface, device):
        if token == name or token.startswith((name + "-", name + ":", name + "@")):
            return True
    return bool(PCI_ADDRESS.fullmatch(device)) and device in token


def watched_interrupts(table, devices):
    """[(IRQ, what)] of the lines of /proc/interrupts (``table``) that belong to a CAN, NIC, serial or USB
    device: by the IRQ numbers sysfs gives the interfaces, then by the action names after the counts."""
    lines = table.splitlines()
    cpus = len(lines[0].split()) if lines else 0
    by_number = {irq: f"{kind} {iface}" for iface, (kind, _, irqs) in devices.items() for irq in irqs}
    watched = []
    for line in lines[1:]:
        head, _, rest = line.partition(":")
        irq = head.strip()
        if not irq.isdigit():
            continue
        words = rest.split()[cpus:]  # chip, hardware IRQ and trigger, then the actions, comma-separated
        tokens = [t for w in words for t in w.split(",") if t]
        what = by_number.get(irq)
        for token in tokens:
            if what:
                break
            what = next((f"{kind} {iface}" for iface, (kind, device, _) in devices.items()
                         if _named(token, iface, device)), None)
            if what is None and CAN_DRIVER_IRQ.match(token):
                what = f"CAN {token}"
            elif what is None and SERIAL_IRQ.match(token):
                what = f"serial/USB {token}"
        if what:
            watched.append((irq, what))
    return watched


def irq_affinity(host, cpu):
    """The CAN, NIC, serial and USB interrupts: which may land on the loop's core."""
    table, why = host.read("/proc/interrupts")

    def fix_for(irqs):
        return (f"move them off core {cpu}: for N in {' '.join(irqs)}; do echo <other cores> > "
                "/proc/irq/$N/smp_affinity_list; done (irqbalance: IRQBALANCE_BANNED_CPULIST="
                f"{cpu}; or irqaffinity= on the kernel command line)")

    if table is None:
        return Finding("irq_affinity", WARN, f"cannot read /proc/interrupts ({why})",
                       f"check where the device interrupts land by hand (cat /proc/interrupts); {fix_for(['IRQ'])}")
    watched = watched_interrupts(table, net_devices(host))
    if not watched:
        return Finding("irq_affinity", OK, "no CAN, NIC, serial or USB interrupt found in /proc/interrupts")
    on_core, unread = [], []
    for irq, what in watched:
        affinity, why = host.read(f"/proc/irq/{irq}/effective_affinity_list")
        if affinity is None:
            affinity, why = host.read(f"/proc/irq/{irq}/smp_affinity_list")
        try:
            cpus = parse_cpu_list(affinity) if affinity is not None else None
        except ValueError:
            cpus = None
        if cpus is None:
            unread.append((irq, what))
        elif cpu in cpus:
            on_core.append((irq, what))
    data = {"watched": [{"irq": int(i), "device": w} for i, w in watched], "on_loop_core": [int(i) for i, _ in on_core]}
    if on_core:
        listed = ", ".join(f"{irq} ({what})" for irq, what in on_core)
        return Finding("irq_affinity", WARN, f"{len(on_core)} of {len(watched)} device interrupts may land on core "
                       f"{cpu}: IRQ {listed}", fix_for([irq for irq, _ in on_core]), data)
    if unread:
        return Finding("irq_affinity", WARN, "cannot read the affinity of " + ", ".join(
            f"IRQ {irq} ({what})" for irq, what in unread), fix_for([irq for irq, _ in unread]), data)
    return Finding("irq_affinity", OK, f"none of the {len(watched)} device interrupts lands on core {cpu}", data=data)


# none of these FAILs: a kernel or a core that is not tuned runs the loop, with late commands
CHECKS = (kernel, isolation, governor, irq_affinity)
