"""Run a built loop on its own thread, with whatever real-time privileges the machine grants.

The compiled loop releases the GIL for the whole run; this module only
starts it, watches the shared arrays for the status line, and turns the
counters into the summary.
"""

import os
import threading
import time

import numpy as np

from dsp import safety
from dsp import histogram
from rt import loop
from dsp.clock import shrink_timer_slack
from dsp.realtime import acquire_realtime
from hil.plausibility import describe_refusal
from hil.rig import controller_channels, ppf_source, ppf_tuning



def sim_unbalances(setup):
    """What unbalance the simulated rotor carries: {"test": [{plane, gmm, deg}, ...], "residual_gmm",
    "from_spec"}; None when the run is not the sim (a link, a replay). ``from_spec``: the test unbalances are
    the plant spec's stated default (the run named none), said so a run meant as a reference is never
    recorded with them unnoticed."""
    config = setup.config
    if config.driver.name != "sim":
        return None
    return {"test": [dict(u) for u in config.sim.unbalances], "residual_gmm": float(config.sim.residual_gmm),
            "from_spec": bool(setup.unbalances_from_spec)}


def ppf_summary(setup):
    """The PPF the run started with: {"actuators", "freq_hz", "damping", "gain_v_rad2_per_s2_m", "input",
    "from_spec", "source"} and, for a sensor input, "sensors" {actuator: sensor} (``from_spec``: every field the
    model spec's [ppf]; ``source`` in words, :func:`hil.rig.ppf_source`); None when the run's mode has no PPF."""
    config = setup.config
    if "ppf" not in config.controller.mode:
        return None
    tuning = ppf_tuning(config, setup.rotor.spec)
    source = ppf_source(config, setup.rotor.spec)
    return {"actuators": list(controller_channels(config, setup.rotor)[0]), "freq_hz": tuning.freq_hz,
            "damping": tuning.damping, "gain_v_rad2_per_s2_m": tuning.gain_v_rad2_per_s2_m, "input": tuning.input,
            "from_spec": source == "the model spec's [ppf]", "source": source,
            **({"sensors": dict(tuning.sensors)} if tuning.input == "sensor" else {})}


class LoopRun:
    """One run of a :class:`rt.build.LoopSetup` on a background thread."""

    def __init__(self, setup, realtime=True, diagnosis=None):
        self.setup = setup
        self.realtime = realtime
        self.diagnosis = diagnosis
        self.privileges = {}
        self.wall_time_s = None
        self.error = None
        self.cleared_faults = []
        self._thread = threading.Thread(target=self._run, name="rt-loop", daemon=True)

    def _run(self):
        try:
            if self.realtime:
                self.privileges = acquire_realtime()
            elif self.setup.is_link:
                shrink_timer_slack()  # its polling sleep waits for the next block
            began = time.perf_counter()
            self.setup.kernel(*self.setup.kernel_args())
            self.wall_time_s = time.perf_counter() - began
        except Exception as error:  # noqa: BLE001 - reported to the caller, not lost on the thread
            self.error = error

    def start(self):
        self._thread.start()
        return self

    @property
    def running(self):
        return self._thread.is_alive()

    def wait(self, timeout=None):
        self._thread.join(timeout)
        if self.error is not None:
            raise self.error
        return not self._thread.is_alive()

    def join(self, timeout=None):
        """Wait for the loop thread to end, without raising its error (see :meth:`wait`)."""
        self._thread.join(timeout)

    def request_stop(self):
        self.setup.control[loop.K_STOP] = 1

    def clear_fault(self):
        """Ask the loop to clear its latched safety fault at its next tick (the commands then ramp back from
        the offset). Returns the fault cleared as the summary lists it, or None if none was latched; the
        summary keeps it, marked ``cleared``."""
        latched, tick, reason = fault_info(self.setup)
        if not latched:
            return None
        fault = {"tick": tick, "time_s": tick / self.setup.config.loop.rate_hz, "reason": reason, "cleared": True}
        if fault not in self.cleared_faults:  # asked twice before the loop acted: one fault
            self.cleared_faults.append(fault)
        self.setup.control[loop.K_RESET_FAULT] = 1
        return fault

    def status(self):
        """A dict for the status line: time, speed, virtual/true displacement, command, stats."""
        s = self.setup
        produced = s.ring.produced
        row = s.ring.data[(produced - 1) % s.ring.capacity] if produced else np.zeros(s.ring.data.shape[1])
        p50, p99 = histogram.percentiles_us(s.histograms[0], (0.5, 0.99), max_us=s.counters[loop.C_MAX_COMPUTE] / 1e3)
        ri = s.layout.ring
        n = ri.actuators
        return {
            "time_s": row[ri.time], "speed_rpm": row[ri.speed], "actuators": s.layout.actuators,
            "sim_unbalances": sim_unbalances(s),
            "virtual_um": row[ri.virtual:ri.virtual + n] * 1e6, "true_um": row[ri.true:ri.true + n] * 1e6,
            "command_v": row[ri.command:ri.command + n],
            "compute_p50_us": p50, "compute_p99_us": p99, "compute_max_us": s.counters[loop.C_MAX_COMPUTE] / 1e3,
            "overruns": int(s.counters[loop.C_OVERRUNS]), "fault": fault_info(s),
            "one_x": self.diagnosis.latest if self.diagnosis is not None else None,
            "diagnosis": self.diagnosis.diagnosis if self.diagnosis is not None else None,
            "link": self.setup.driver.counts() if self.setup.is_link else None,
        }

    def summary(self):
        """The run's summary (docs/loop.md lists the keys)."""
        s = self.setup
        rate = s.config.loop.rate_hz
        ticks = int(s.counters[loop.C_TICKS])
        keys = ("p50", "p99", "p99_9", "p99_99")

        def stats(index, maximum):
            values = dict(zip(keys, histogram.percentiles_us(s.histograms[index], max_us=maximum / 1e3)))
            values["max"] = maximum / 1e3
            return values

        latched, tick, reason = fault_info(s)
        count = max(s.sums[loop.SUM_COUNT], 1.0)
        virtual, true, command = (np.sqrt(s.sums[group] / count) for group in loop.sum_groups(s.layout.n_actuators))
        actuators = {}
        for a, name in enumerate(s.layout.actuators):
            actuators[name] = {
                "displacement_rms_um": {"virtual": _finite(virtual[a] * 1e6), "true": _finite(true[a] * 1e6)},
                "command_rms_v": _finite(command[a]),
            }
        wall = self.wall_time_s or float("nan")
        return {
            "ticks": ticks,
            "sim_time_s": ticks / rate,
            "wall_time_s": wall,
            "realtime_factor": (ticks / rate) / wall if wall and wall > 0 else None,
            "pace": {loop.PACE_FAST: "fast", loop.PACE_REALTIME: "realtime", loop.PACE_VIRTUAL: "virtual",
                     loop.PACE_LINK: "link"}[int(s.timing[loop.T_MODE])],
            "overruns": int(s.counters[loop.C_OVERRUNS]),
            "samples_refused": int(s.counters[loop.C_REFUSED]),
            "max_consecutive_overruns": int(s.counters[loop.C_MAX_CONSECUTIVE]),
            "compute_time_us": stats(0, s.counters[loop.C_MAX_COMPUTE]),
            "lateness_us": None if s.is_link else stats(1, s.counters[loop.C_MAX_LATE]),
            # over a link: from a block's arrival to the loop's command for its last sample
            "arrival_to_command_us": stats(1, s.counters[loop.C_MAX_LATE]) if s.is_link else None,
            # every fault of the run: those cleared during it, then the one latched at its end
            # (a clear asked for but never acted on, the loop having ended first, lists its fault as latched)
            "faults": [f for f in self.cleared_faults if not (latched and f["tick"] == tick)]
            + ([{"tick": tick, "time_s": tick / rate, "reason": reason, "cleared": False}] if latched else []),
            "rt_privileges": self.privileges,
            "ring": {"produced": s.ring.produced, "capacity": s.ring.capacity},
            "actuators": actuators,
            "one_x": _one_x_summary(self.diagnosis.latest, s.layout.actuators) if self.diagnosis is not None else None,
            "diagnosis_thread": (dict(self.diagnosis.confinement, rows_lost=self.diagnosis.rows_lost,
                                      error=self.diagnosis.error) if self.diagnosis is not None else None),
            "diagnosis": self.diagnosis.diagnosis if self.diagnosis is not None else None,
            "link": s.driver.summary() if s.is_link else None,
            "sim_unbalances": sim_unbalances(s),
            "ppf": ppf_summary(s),
        }


def fault_info(setup):
    """(latched, tick, reason) of a setup's safety state, the reason with the fault's details (dsp.safety.
    fault_detail): the input sample that latched it (channel, value, its plausible range), how long the stale input
    or the link's silence lasted against its watchdog, and whether this host stalled the loop meanwhile."""
    latched, tick, reason = safety.fault_info(setup.sf.state)
    detail = safety.fault_detail(setup.sf.state)
    if detail is not None:
        reason += ": " + describe_detail(setup, *detail)
    return latched, tick, reason


# a loop thread kept from running for more than this share of the link watchdog: the host stalled it
HOST_STALL_SHARE = 0.5


def describe_detail(setup, code, a, b):
    """The words for a fault's details (dsp.safety.fault_detail: ``code`` and its two values)."""
    if code in (safety.FAULT_NON_FINITE_INPUT, safety.FAULT_IMPLAUSIBLE_INPUT):
        return describe_refusal(setup.rotor.spec, setup.driver.channels[int(a)], b, setup.sensors_read)
    rate = setup.config.loop.rate_hz
    if code == safety.FAULT_STALE_INPUT:  # latched on the sample that reaches the limit
        return (f"{a:.0f} samples in a row lost ({a / rate * 1e3:.3g} ms at {rate:g} Hz), the stale-input "
                f"watchdog's limit of {b:.0f} ([safety].watchdog_ticks) reached")
    if code == safety.FAULT_LINK_TIMEOUT:
        watchdog_ns = float(setup.timing[loop.T_LINK_WATCHDOG_NS])
        text = (f"{a / 1e6:.1f} ms without a sample, the link watchdog's {watchdog_ns / 1e6:.1f} ms "
                f"([driver].watchdog_ms) exceeded by {(a - watchdog_ns) / 1e6:.1f} ms when the loop saw it")
        if b > HOST_STALL_SHARE * watchdog_ns:
            return text + (f"; this host kept the loop's own thread from running for {b / 1e6:.1f} ms meanwhile: a "
                           "host stall, not only the link (docs/deployment.md: real-time priority, isolated cores)")
        return text + (f"; the loop's own thread ran meanwhile (its longest pause {b / 1e6:.2f} ms), so nothing "
                       "reached it: the link, the DAQ, or this host's scheduling of the link's receive thread")
    return f"{a:g}, {b:g}"


def run_against_daq(setup, daq):
    """Run ``setup`` (rt.build.LoopSetup of a link or shm driver) unpaced against ``daq``, a fake DAQ in this
    process (``start``, ``stop``, ``close``, ``error``), until the loop ends; closes both and returns the
    LoopRun. A DAQ that failed raises its error."""
    try:
        run = LoopRun(setup, realtime=False).start()
        daq.start()
        run.wait()
    finally:
        daq.stop()
        setup.driver.close()
        daq.close()
    if daq.error is not None:
        raise daq.error
    return run


def _finite(value):
    """A float for JSON, None where the rig measures nothing (a link without that reference sensor)."""
    value = float(value)
    return value if np.isfinite(value) else None


def _one_x_summary(latest, actuators):
    """Phasors as amplitude (um, 0-peak) and phase (deg, from the encoder zero mark) per actuator (names)."""
    if latest is None:
        return None
    out = {"speed_rpm": latest["speed_rpm"], "revolutions": latest["revolutions"]}
    for kind in ("virtual", "true"):
        out[kind] = {name: {"amplitude_um": abs(z) * 1e6, "phase_deg": float(np.degrees(np.angle(z)))}
                     for name, z in zip(actuators, latest[kind])}
    return out
