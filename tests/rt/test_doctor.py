"""rt-doctor's checks against fake /proc, /sys and /dev trees: a tuned rig PC reads OK throughout; each
problem (a missing file, an odd kernel string, no permission, a value that needs a fix) is one clear line
with its fix, never a traceback; the exit status follows the worst line. The compiled-cache check reads
numba's own index of a kernel compiled here, before and after."""

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rt.doctor import cpu, devices, privileges
from rt.doctor.cli import main, run_checks, running_loops
from rt.doctor.host import Host, format_cpu_list, parse_cpu_list
from rt.doctor.report import FAIL, OK, WARN

ROOT = Path(__file__).resolve().parents[2]
LOOP_CPU = 3
RT_VERSION = "Linux version 6.6.58-rt45-amd64 (debian-kernel@lists.debian.org) #1 SMP PREEMPT_RT Debian 6.6.58-1"
LIMITS = """Limit                     Soft Limit           Hard Limit           Units
Max locked memory         {memlock:<20} {memlock:<20} bytes
Max realtime priority     {rtprio:<20} {rtprio:<20}
"""
# names as drivers give them: the serial console, an NIC queue found by its sysfs MSI vector only (an older
# kernel's chip column without the PCI address, a vector name without the interface's), a CAN card's by the
# PCI address in its chip column, a PCIe CAN card named after its driver, USB sharing a line with SMBus, and
# a vector named after another interface (eth10-rx-0 is not eth1's)
INTERRUPTS = """           CPU0       CPU1       CPU2       CPU3
  16:         40          0          0          0  IO-APIC  16-fasteoi   ehci_hcd:usb1, i801_smbus
  26:          0          3          0          0  IO-APIC   4-edge      ttyS0
  38:       1264          0          0          0  IR-PCI-MSI-edge      mlx5_comp0
  45:         12          0          0          0  PCI-MSI-0000:04:00.0   0-edge      peak_pciefd
  47:          3          0          0          0  PCI-MSI-0000:06:00.0   0-edge      kvaser_pciefd
  50:          7          0          0          0  PCI-MSI-0000:05:00.0   0-edge      eth10-rx-0
 LOC:    1663795    2328479    1663795    2328479   Local timer interrupts
"""
CAN0_IP = [{"ifname": "can0", "linkinfo": {"info_kind": "can", "info_data": {
    "state": "ERROR-ACTIVE", "restart_ms": 100, "ctrlmode": ["FD"],
    "bittiming": {"bitrate": 1000000}, "data_bittiming": {"bitrate": 5000000}}}}]


def write(root, name, text):
    path = root / name.lstrip("/")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def tuned_tree(root):
    """A rig PC set up as docs/deployment.md says: RT kernel, core 3 isolated, performance governor, the
    loop's limits, device IRQs on cores 0-2, can0 up as CAN FD, an FTDI adapter at 1 ms, /dev/shm."""
    write(root, "/sys/kernel/realtime", "1\n")
    write(root, "/proc/version", RT_VERSION + "\n")
    write(root, "/proc/cmdline", "BOOT_IMAGE=/vmlinuz root=/dev/sda1 isolcpus=managed_irq,domain,3 nohz_full=3 "
                                 "rcu_nocbs=3 irqaffinity=0-2 quiet\n")
    write(root, "/sys/devices/system/cpu/isolated", "3\n")
    write(root, f"/sys/devices/system/cpu/cpu{LOOP_CPU}/cpufreq/scaling_governor", "performance\n")
    write(root, "/proc/self/status", "Name:\tpython\nCapEff:\t0000000000000000\n")
    write(root, "/proc/self/limits", LIMITS.format(memlock="unlimited", rtprio=95))
    write(root, "/proc/self/timerslack_ns", "50000\n")
    write(root, "/proc/sys/kernel/sched_rt_runtime_us", "-1\n")
    write(root, "/proc/interrupts", INTERRUPTS)
    for irq in (16, 26, 38, 45, 47, 50):
        write(root, f"/proc/irq/{irq}/effective_affinity_list", "0-2\n")
    write(root, "/sys/devices/pci0000:00/0000:03:00.0/msi_irqs/38", "msix\n")
    for iface, kind, device, mtu in (("enp3s0", "1", "0000:03:00.0", "1500"), ("can0", "280", "0000:04:00.0", "72"),
                                     ("eth1", "1", "0000:07:00.0", "1500")):
        write(root, f"/sys/class/net/{iface}/type", kind + "\n")
        write(root, f"/sys/class/net/{iface}/operstate", "up\n")
        write(root, f"/sys/class/net/{iface}/mtu", mtu + "\n")
        os.symlink(f"../../../devices/pci0000:00/{device}", root / f"sys/class/net/{iface}/device")
    write(root, "/sys/class/net/lo/type", "772\n")  # no device: not watched
    write(root, "/dev/ttyUSB0", "")
    (root / "sys/class/tty/ttyUSB0/device").mkdir(parents=True)
    os.symlink("../../../../bus/usb-serial/drivers/ftdi_sio", root / "sys/class/tty/ttyUSB0/device/driver")
    write(root, "/sys/bus/usb-serial/devices/ttyUSB0/latency_timer", "1\n")
    (root / "dev/shm").mkdir(parents=True)
    write(root, "/proc/mounts", "tmpfs /dev/shm tmpfs rw,nosuid,nodev 0 0\n")
    return root


def ip_of(links):
    """``ip -details -json link show dev NAME`` as the tree's machine would print it."""
    def run(argv):
        assert argv[:5] == ["ip", "-details", "-json", "link", "show"]
        return json.dumps([link for link in links if link["ifname"] == argv[-1]])
    return run


@pytest.fixture
def tree(tmp_path):
    return tuned_tree(tmp_path / "machine")


def by_check(findings):
    out = {}
    for f in findings:
        out.setdefault(f.check, []).append(f)
    return out


def only(findings, check):
    [found] = by_check(findings)[check]
    return found


def test_cpu_lists_as_the_kernel_writes_them():
    assert parse_cpu_list("0-3,5") == {0, 1, 2, 3, 5}
    assert parse_cpu_list("managed_irq,domain,2-3") == {2, 3}
    assert parse_cpu_list("0-7:2/4") == {0, 1, 4, 5}  # 2 of every group of 4 (the kernel's cpu-list syntax)
    assert parse_cpu_list("N", last_cpu=7) == {7} and parse_cpu_list("all", last_cpu=3) == {0, 1, 2, 3}
    assert parse_cpu_list("1-N", last_cpu=3) == {1, 2, 3}
    with pytest.raises(ValueError, match="not a CPU list: 'N'"):
        parse_cpu_list("N")  # the last CPU unknown
    assert format_cpu_list({0, 1, 2, 5, 7, 8}) == "0-2,5,7-8"
    with pytest.raises(ValueError, match="not a CPU list: '1-x'"):
        parse_cpu_list("1-x")


def test_a_tuned_rig_pc_reads_ok_on_every_line(tree):
    findings = run_checks(Host(tree, run=ip_of(CAN0_IP)), LOOP_CPU, 10_000.0)
    bad = [(f.check, f.finding) for f in findings if f.status != OK]
    assert bad == []
    checks = by_check(findings)
    assert set(checks) == {"kernel", "isolation", "governor", "irq_affinity", "sched_fifo", "mlockall",
                           "timer_slack", "can", "serial", "shm"}  # cache and stall floor: this machine's only
    assert checks["kernel"][0].finding == "PREEMPT_RT (6.6.58-rt45-amd64)"
    assert "bitrate 1000000, data bitrate 5000000, FD on" in checks["can"][0].finding
    assert checks["irq_affinity"][0].finding == "none of the 5 device interrupts lands on core 3"
    assert checks["irq_affinity"][0].data["watched"] == [  # can0 by its PCI address, not 50: eth10 is not eth1
        {"irq": 16, "device": "serial/USB ehci_hcd:usb1"}, {"irq": 26, "device": "serial/USB ttyS0"},
        {"irq": 38, "device": "NIC enp3s0"}, {"irq": 45, "device": "CAN can0"},
        {"irq": 47, "device": "CAN kvaser_pciefd"}]
    assert checks["sched_fifo"][0].finding == "allowed (RLIMIT_RTPRIO 95)"


def test_a_missing_file_is_a_line_saying_so(tree):
    for name in ("proc/version", "proc/cmdline", "proc/interrupts", "proc/self/limits", "proc/self/timerslack_ns"):
        (tree / name).unlink()
    (tree / "sys/kernel/realtime").unlink()
    (tree / "proc/self/status").unlink()
    findings = by_check(run_checks(Host(tree, run=ip_of(CAN0_IP)), LOOP_CPU, 10_000.0))
    assert findings["kernel"][0].status == WARN
    assert findings["kernel"][0].finding.startswith("cannot read /proc/version (missing)")
    assert findings["isolation"][0].finding == "cannot read /proc/cmdline (missing)"
    assert findings["irq_affinity"][0].finding == "cannot read /proc/interrupts (missing)"
    assert findings["timer_slack"][0].status == WARN
    fifo = findings["sched_fifo"][0]
    assert fifo.status == WARN and fifo.finding == ("unknown: cannot read /proc/self/status (missing); cannot read "
                                                    "/proc/self/limits (missing)")
    assert all(f.fix for fs in findings.values() for f in fs if f.status != OK)  # every problem has its fix


@pytest.mark.parametrize("version, expected", [
    ("Linux version 6.1.0-27-amd64 (debian-kernel@lists.debian.org) #1 SMP PREEMPT_DYNAMIC Debian 6.1.115-1",
     "not PREEMPT_RT: 6.1.0-27-amd64, PREEMPT_DYNAMIC"),
    ("Linux version 5.4.0-generic #1 SMP Mon Jan 1", "not PREEMPT_RT: 5.4.0-generic, no preemption"),
    ("FreeBSD 14.0-RELEASE", "unrecognised kernel string in /proc/version: 'FreeBSD 14.0-RELEASE'"),
    ("\x00\x01garbage", "unrecognised kernel string in /proc/version:"),
])
def test_an_odd_or_non_rt_kernel_string_warns_with_what_it_read(tree, version, expected):
    (tree / "sys/kernel/realtime").unlink()
    write(tree, "/proc/version", version)
    found = cpu.kernel(Host(tree), LOOP_CPU)
    assert found.status == WARN and found.finding.startswith(expected) and found.fix


def test_no_permission_is_a_line_not_a_traceback(tree):
    """Files of mode 000, read by a process that may not override file modes: root reads any file, so a
    root test runs the command without CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH (util-linux's setpriv)."""
    (tree / "proc/version").chmod(0)
    (tree / "proc/interrupts").chmod(0)
    argv = [sys.executable, "-m", "rt.doctor.cli", "--root", str(tree), "--json"]
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("running as root without util-linux's setpriv: no way to be refused a file here")
        drop = "-dac_override,-dac_read_search"
        argv = ["setpriv", f"--bounding-set={drop}", f"--inh-caps={drop}", "--", *argv]
    done = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 0, done.stderr
    report = {c["check"]: c for c in json.loads(done.stdout)["checks"]}
    assert report["kernel"]["finding"] == "PREEMPT_RT (version unread)"  # /sys/kernel/realtime still says so
    assert report["irq_affinity"]["status"] == WARN
    assert report["irq_affinity"]["finding"] == "cannot read /proc/interrupts (no permission)"


def test_a_core_not_isolated_and_a_governor_that_ramps_warn_with_the_fix(tree):
    write(tree, "/proc/cmdline", "root=/dev/sda1 isolcpus=2 quiet")
    found = cpu.isolation(Host(tree), LOOP_CPU)
    assert found.status == WARN
    assert found.finding.startswith("core 3 not isolated: no isolcpus (lists 2), nohz_full, rcu_nocbs for it")
    write(tree, "/proc/cmdline", "root=/dev/sda1 isolcpus=2 nohz_full=2-3 quiet")
    assert cpu.isolation(Host(tree), LOOP_CPU).finding.startswith("core 3 not isolated: no isolcpus (lists 2) for")
    assert "isolcpus=3 nohz_full=3 rcu_nocbs=3" in found.fix
    write(tree, "/proc/cmdline", "isolcpus=3 nohz_full=3")  # nohz_full CPUs are RCU no-callback CPUs too
    assert cpu.isolation(Host(tree), LOOP_CPU).status == OK
    write(tree, "/sys/devices/system/cpu/possible", "0-3\n")
    write(tree, "/proc/cmdline", "isolcpus=N nohz_full=N")
    assert cpu.isolation(Host(tree), LOOP_CPU).status == OK
    write(tree, "/proc/cmdline", "isolcpus=three")
    assert cpu.isolation(Host(tree), LOOP_CPU).finding == "cannot parse isolcpus='three' on the kernel command line"
    write(tree, f"/sys/devices/system/cpu/cpu{LOOP_CPU}/cpufreq/scaling_governor", "powersave\n")
    found = cpu.governor(Host(tree), LOOP_CPU)
    assert found.status == WARN and found.finding.startswith("core 3: powersave") and "performance" in found.fix


def test_device_interrupts_on_the_loop_core_are_named(tree):
    write(tree, "/proc/irq/38/effective_affinity_list", "0-3\n")  # the NIC may take core 3
    write(tree, "/proc/irq/26/effective_affinity_list", "3\n")
    found = cpu.irq_affinity(Host(tree), LOOP_CPU)
    assert found.status == WARN
    assert found.finding == ("2 of 5 device interrupts may land on core 3: IRQ 26 (serial/USB ttyS0), "
                             "38 (NIC enp3s0)")
    assert "for N in 26 38;" in found.fix
    (tree / "proc/irq/47/effective_affinity_list").unlink()  # no effective list: the requested one is read
    write(tree, "/proc/irq/47/smp_affinity_list", "3\n")
    assert "47 (CAN kvaser_pciefd)" in cpu.irq_affinity(Host(tree), LOOP_CPU).finding


def test_no_rt_priority_fails_and_the_exit_status_says_so(tree, capsys):
    write(tree, "/proc/self/limits", LIMITS.format(memlock=65536, rtprio=0))
    findings = by_check(run_checks(Host(tree), LOOP_CPU, 10_000.0))
    fifo, lock = findings["sched_fifo"][0], findings["mlockall"][0]
    assert fifo.status == FAIL and fifo.finding.startswith("not allowed: RLIMIT_RTPRIO 0 < 80 and no CAP_SYS_NICE")
    assert "LimitRTPRIO=80" in fifo.fix
    assert lock.status == WARN and lock.finding.startswith("refused: RLIMIT_MEMLOCK 0.0625 MiB")
    assert "LimitMEMLOCK=infinity" in lock.fix
    write(tree, "/proc/self/status", "CapEff:\t0000000000804000\n")  # CAP_SYS_NICE and CAP_IPC_LOCK
    assert privileges.sched_fifo(Host(tree), LOOP_CPU).finding == "allowed (CAP_SYS_NICE)"
    assert privileges.mlockall(Host(tree), LOOP_CPU).finding == "allowed (CAP_IPC_LOCK)"
    write(tree, "/proc/self/status", "CapEff:\t0\n")
    write(tree, "/proc/self/limits", LIMITS.format(memlock=8 * 2**30, rtprio=0))
    assert privileges.mlockall(Host(tree), LOOP_CPU).finding.startswith("allowed (RLIMIT_MEMLOCK 8 GiB")
    write(tree, "/proc/self/limits", "Max realtime priority     lots\n")
    assert privileges.sched_fifo(Host(tree), LOOP_CPU).status == FAIL  # unparsable limit, no capability
    write(tree, "/proc/self/limits", LIMITS.format(memlock=65536, rtprio=0))
    assert main(["--root", str(tree), "--cpu", str(min(os.sched_getaffinity(0)))]) == 1
    out = capsys.readouterr().out
    assert "FAIL  sched_fifo      not allowed" in out and out.rstrip().endswith(
        "FAIL: not ready: fix the FAIL lines first (docs/deployment.md explains each check)")


def test_can_interfaces_down_classic_bus_off_or_virtual(tree):
    write(tree, "/sys/class/net/can0/mtu", "16\n")
    write(tree, "/sys/class/net/can0/operstate", "down\n")
    bus_off = [{"ifname": "can0", "linkinfo": {"info_kind": "can", "info_data": {
        "state": "BUS-OFF", "restart_ms": 0, "ctrlmode": [], "bittiming": {"bitrate": 500000}}}}]
    [found] = devices.can(Host(tree, run=ip_of(bus_off)), LOOP_CPU)
    assert found.status == WARN
    for part in ("the controller is bus-off", "restart-ms 0", "it is down", "MTU 16, not 72: CAN FD is off"):
        assert part in found.finding
    assert found.fix.startswith("ip link set can0 up type can bitrate 1000000 dbitrate 5000000 fd on")
    [found] = devices.can(Host(tree), LOOP_CPU)  # a copied tree: ip is not run there
    assert "(bit rates not read: not run on a copied tree)" in found.finding
    write(tree, "/sys/class/net/vcan0/type", "280\n")
    write(tree, "/sys/class/net/vcan0/operstate", "unknown\n")
    write(tree, "/sys/class/net/vcan0/mtu", "72\n")
    virtual = by_check(devices.can(Host(tree), LOOP_CPU))["can"][1]
    assert virtual.status == OK and virtual.finding.startswith("vcan0: virtual (vcan)")


def test_the_ftdi_latency_timer_and_a_missing_dev_shm(tree):
    write(tree, "/sys/bus/usb-serial/devices/ttyUSB0/latency_timer", "16\n")
    [found] = devices.serial(Host(tree), LOOP_CPU)
    assert found.status == WARN and found.finding == ("/dev/ttyUSB0 (ftdi_sio): latency timer 16 ms (a block waits "
                                                      "in the adapter that long)")
    assert "echo 1 > /sys/bus/usb-serial/devices/ttyUSB0/latency_timer" in found.fix
    (tree / "dev/shm").rmdir()
    found = devices.shared_memory(Host(tree), LOOP_CPU, 2_560_512)
    assert found.status == FAIL and found.finding == "no /dev/shm: --driver shm cannot make its segment"
    (tree / "dev/shm").mkdir()
    assert devices.shared_memory(Host(tree), LOOP_CPU, 2**62).status == FAIL  # more than any disk holds
    os.mkfifo(tree / "dev/shm/a-fifo")  # opened, it would wait for a writer forever
    assert devices.shared_memory(Host(tree), LOOP_CPU, 2_560_512).status == OK


def test_a_running_rt_loop_is_found_by_its_command_line(tree):
    write(tree, "/proc/4242/cmdline", "/opt/rotorsense/.venv/bin/python\0/opt/rotorsense/.venv/bin/rt-loop\0"
                                      "--driver\0shm\0")
    write(tree, "/proc/4243/cmdline", "/usr/bin/python3\0-m\0rt.cli\0--duration\0005\0")
    write(tree, "/proc/4244/cmdline", "/usr/bin/python3\0-m\0rt.doctor.cli\0")
    assert running_loops(Host(tree)) == [4242, 4243]


def test_json_of_a_tree_and_bad_input(tree, capsys):
    assert main(["--root", str(tree), "--json", "--cpu", str(min(os.sched_getaffinity(0)))]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["worst"] in (OK, WARN) and {c["check"] for c in report["checks"]} >= {"kernel", "shm"}
    assert all(set(c) == {"check", "status", "finding", "fix", "data"} for c in report["checks"])
    for argv, message in ((["--cpu", "999"], "--cpu 999: this process may use cores"),
                          (["--rate", "5"], "--rate must lie in 100..100000 Hz"),
                          (["--root", str(tree / "nowhere")], "no such folder"),
                          (["--root", str(tree), "--warm"], "--warm compiles on this machine")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("rt-doctor: ") and message in err and err.count("\n") == 1


def test_this_machine_reports_every_check_without_a_traceback(capsys):
    status = main(["--stall-s", "0"])
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines()[1:-1] if not line.startswith(" ")]
    assert status in (0, 1) and len(lines) >= 11
    assert all(line.split()[0] in (OK, WARN, FAIL) for line in lines)
    assert any(line.split()[1] == "compiled_cache" for line in lines)


def test_the_cache_check_reads_numbas_index_cold_then_warm(tmp_path):
    """A kernel of a module of its own, run in subprocesses: cold before its first call, warm after."""
    (tmp_path / "probe_kernel.py").write_text(textwrap.dedent("""
        from numba import njit

        @njit(cache=True)
        def double(x):
            return 2.0 * x
    """))
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        import probe_kernel
        from rt.doctor.cache import kernel_state
        print(kernel_state(probe_kernel.double)[1])
        if sys.argv[1] == "call":
            probe_kernel.double(1.0)
    """)
    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}

    def state(action):
        done = subprocess.run([sys.executable, "-c", script, action], capture_output=True, text=True, env=env,
                              cwd=ROOT, timeout=300)
        assert done.returncode == 0, done.stderr
        return done.stdout.strip()

    assert state("call") == "False"  # nothing compiled yet; this run compiles it
    assert state("look") == "True"
