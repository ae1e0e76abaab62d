"""The machine rt-doctor reads: its /proc, /sys and /dev under a root folder, every read safe.

``Host("/")`` is this machine; ``Host(folder)`` a copy of another's tree (or
a test's). A read returns ``(text, None)`` or ``(None, why)`` with ``why`` a
short phrase ("missing", "no permission", "a folder, not a file", ...), so a
check turns every problem into a report line.
"""

import os
import shutil
import subprocess
from pathlib import Path


class Host:
    """``root``: the folder /proc, /sys and /dev are read under; ``run``: how an external command (``ip``)
    is run, ``run(argv) -> stdout`` raising OSError or subprocess.SubprocessError; by default the real one
    on this machine and none on a copied tree (its commands would describe this machine, not the tree)."""

    def __init__(self, root="/", run=None):
        self.root = Path(root)
        self.is_this_machine = self.root.resolve() == Path("/")
        self._run = run if run is not None else (_run_here if self.is_this_machine else None)

    def path(self, name):
        """The path of ``name`` (an absolute path on the machine: ``/proc/version``) under the root."""
        return self.root / str(name).lstrip("/")

    def read(self, name):
        """``(text stripped, None)`` or ``(None, why)``."""
        try:
            return self.path(name).read_text(errors="replace").strip(), None
        except FileNotFoundError:
            return None, "missing"
        except PermissionError:
            return None, "no permission"
        except IsADirectoryError:
            return None, "a folder, not a file"
        except OSError as error:
            return None, error.strerror or str(error)

    def listdir(self, name):
        """The sorted entries of a folder; [] when it is missing or unreadable."""
        try:
            return sorted(os.listdir(self.path(name)))
        except OSError:
            return []

    def exists(self, name):
        return os.path.lexists(self.path(name))

    def link_name(self, name):
        """The last component a symbolic link points to (``/sys/class/net/eth0/device`` -> ``virtio2``);
        None when it is no link."""
        try:
            return os.path.basename(os.readlink(self.path(name)).rstrip("/"))
        except OSError:
            return None

    def command(self, argv):
        """``(stdout, None)`` or ``(None, why)`` of an external command."""
        if self._run is None:
            return None, "not run on a copied tree"
        try:
            return self._run(argv), None
        except FileNotFoundError:
            return None, f"{argv[0]} is not installed"
        except (OSError, subprocess.SubprocessError) as error:
            return None, str(error).strip().splitlines()[-1] if str(error).strip() else type(error).__name__


def _run_here(argv):
    if shutil.which(argv[0]) is None:
        raise FileNotFoundError(argv[0])
    done = subprocess.run(argv, capture_output=True, text=True, timeout=5, check=False)
    if done.returncode != 0:
        raise subprocess.SubprocessError(done.stderr.strip() or f"{argv[0]} exited {done.returncode}")
    return done.stdout


ISOLCPUS_FLAGS = ("domain", "managed_irq", "nohz")


def parse_cpu_list(text, last_cpu=None):
    """The CPUs of a kernel CPU list (``0-3,5``, ``1``, ``all``, ``N`` the last CPU, ``0-7:2/4`` 2 of every
    group of 4: 0, 1, 4, 5); isolcpus flags before the list (``domain,managed_irq,2-3``) are skipped.
    ``last_cpu``: what ``N`` and ``all`` stand for (ValueError without it). ValueError naming the text when
    it is not a CPU list."""
    def number(word):
        if word == "N":
            if last_cpu is None:
                raise ValueError
            return last_cpu
        return int(word)

    cpus = set()
    try:
        for part in text.split(","):
            part = part.strip()
            if not part or part in ISOLCPUS_FLAGS:
                continue
            if part == "all":
                if last_cpu is None:
                    raise ValueError
                cpus.update(range(last_cpu + 1))
            elif "-" in part:
                span, _, groups = part.partition(":")
                first, last = (number(x) for x in span.split("-"))
                if last < first:
                    raise ValueError
                used, size = (int(x) for x in groups.split("/")) if groups else (1, 1)
                if used < 1 or size < used:
                    raise ValueError
                cpus.update(c for c in range(first, last + 1) if (c - first) % size < used)
            else:
                cpus.add(number(part))
    except ValueError:
        raise ValueError(f"not a CPU list: {text!r}") from None
    return cpus


def format_cpu_list(cpus):
    """``{0, 1, 2, 5}`` -> ``0-2,5``."""
    cpus = sorted(cpus)
    runs, start = [], None
    for i, cpu in enumerate(cpus):
        if start is None:
            start = cpu
        if i + 1 == len(cpus) or cpus[i + 1] != cpu + 1:
            runs.append(str(start) if start == cpu else f"{start}-{cpu}")
            start = None
    return ",".join(runs)
