"""``rt-doctor``: is this machine ready to hold a 10 kHz loop, and if not, what to change.

Each check reads the kernel's own files (/proc, /sys, /dev) through a
:class:`~rt.doctor.host.Host` rooted at ``/`` or at a copy of another
machine's tree, and returns :class:`~rt.doctor.report.Finding` lines:
OK / WARN / FAIL with what was found and the fix. A file that is missing,
unreadable or odd is a line saying so, never a traceback.

- :mod:`rt.doctor.cpu`: the kernel (PREEMPT_RT), isolated cores, the
  frequency governor, where interrupts land;
- :mod:`rt.doctor.privileges`: SCHED_FIFO, mlockall, timer slack;
- :mod:`rt.doctor.devices`: CAN interfaces, serial adapters, /dev/shm;
- :mod:`rt.doctor.cache`: the compiled kernels' cache, and warming it;
- :mod:`rt.doctor.cli`: the command, the stall floor, text and JSON.
"""
