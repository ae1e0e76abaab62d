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
    """isolcpus / nohz_full / rcu_nocbs on the kernel command line, and /sys's list of isolated CPUs."""
    cmdline, why = host.read("/proc/cmdline")
    fix = (f"add isolcpus={cpu} nohz_full={cpu} rcu_nocbs={cpu} irqaffinity=<the other cores> to the kernel "
           "command line (GRUB_CMDLINE_LINUX in /etc/default/grub, then update-grub and reboot)")
    if cmdline is None:
        return Finding("isolation", WARN, f"cannot read /proc/cmdline ({why})", fix)
    options = dict(word.partition("=")[::2] for word in cmdline.split() if "=" in word)
    data, missing, odd = {}, [], []
    for name in ("isolcpus", "nohz_full", "rcu_nocbs"):
        if name not in options:
            missing.append(name)
            continue
        try:
            cpus = parse_cpu_list(options[name])
        except ValueError:
            odd.append(f"{name}={options[name]!r}")
            continue
        data[name] = format_cpu_list(cpus)
        if cpu not in cpus:
            missing.append(f"{name} (lists {data[name] or 'nothing'})")
    isolated, _ = host.read("/sys/devices/system/cpu/isolated")
    data["isolated"] = isolated
    if odd:
        return Finding("isolation", WARN, f"cannot parse {', '.join(odd)} on the kernel command line", fix, data)
    if not missing:
        return Finding("isolation", OK, f"core {cpu} isolated (isolcpus, nohz_full, rcu_nocbs)", data=data)
    return Finding("isolation", WARN, f"core {cpu} not isolated: no {', '.join(missing)} for it (other tasks, "
                   "timer ticks and RCU callbacks run on the loop's core)", fix, data)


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


# interrupts of the devices a rig PC's loop talks through, by their action names in /proc/interrupts
SERIAL_IRQ = re.compile(r"^(ttyS\d+|ttyUSB|serial|xhci_hcd|ehci_hcd|ohci_hcd|uhci_hcd)")


def device_names(host):
    """{interface: kind} of the network and CAN interfaces with a device (lo, ifb, veth: none), and the
    name of their device (``virtio2``, ``0000:03:00.0``), which is what their IRQs are named after."""
    names = {}
    for iface in host.listdir("/sys/class/net"):
        device = host.link_name(f"/sys/class/net/{iface}/device")
        if device is None:
            continue
        kind, _ = host.read(f"/sys/class/net/{iface}/type")
        names[iface] = ("CAN" if kind == "280" else "NIC", device)
    return names


def irq_affinity(host, cpu):
    """The CAN, NIC, serial and USB interrupts: which may land on the loop's core."""
    table, why = host.read("/proc/interrupts")
    fix_for = lambda irqs: (f"move them off core {cpu}: for N in {' '.join(irqs)}; do echo <other cores> > "  # noqa: E731
                            "/proc/irq/$N/smp_affinity_list; done (irqbalance: IRQBALANCE_BANNED_CPULIST="
                            f"{cpu}; or irqaffinity= on the kernel command line)")
    if table is None:
        return Finding("irq_affinity", WARN, f"cannot read /proc/interrupts ({why})", fix_for(["N"]))
    devices = device_names(host)
    watched = []  # (irq, what)
    for line in table.splitlines()[1:]:
        head, _, rest = line.partition(":")
        if not head.strip().isdigit():
            continue
        action = rest.split()[-1] if rest.split() else ""
        what = None
        for iface, (kind, device) in devices.items():
            if action.startswith(iface) or action.startswith(device + "-") or action == device:
                what = f"{kind} {iface}"
        if what is None and SERIAL_IRQ.match(action):
            what = f"serial/USB {action}"
        if what:
            watched.append((head.strip(), what))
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
            unread.append(f"IRQ {irq} ({what})")
        elif cpu in cpus:
            on_core.append((irq, what))
    data = {"watched": [{"irq": int(i), "device": w} for i, w in watched], "on_loop_core": [int(i) for i, _ in on_core]}
    if on_core:
        listed = ", ".join(f"{irq} ({what})" for irq, what in on_core)
        return Finding("irq_affinity", WARN, f"{len(on_core)} of {len(watched)} device interrupts may land on core "
                       f"{cpu}: IRQ {listed}", fix_for([irq for irq, _ in on_core]), data)
    if unread:
        return Finding("irq_affinity", WARN, f"cannot read the affinity of {', '.join(unread)}",
                       fix_for([u.split()[1] for u in unread]), data)
    return Finding("irq_affinity", OK, f"none of the {len(watched)} device interrupts lands on core {cpu}", data=data)


# none of these FAILs: a kernel or a core that is not tuned runs the loop, with late commands
CHECKS = (kernel, isolation, governor, irq_affinity)
