"""A PPF tuning derived from the rig's model: the first critical speed's peak, the loop closed through the
self-sensing chain (or the stacks' strain gauges, or a sensor per stack), stable with a gain margin of two and a
sensing error of 10 % at every speed checked.

What the loop runs (rt.loop): each actuator's PPF filter (eq. A.1, one per actuator, decentralised) is fed by
its own self-sensed signal, the band-pass FIR of the chain (its amplitude and its delay of order/2 + 1 samples)
applied to either

- ``elongation``: the stack's elongation (the virtual displacement, as the thesis feeds PPF on the IMS bench), or
- ``compression``: the elongation less the free stroke ``n d33 U`` of the measured voltage (the band-passed
  voltage of the same chain), i.e. the stack's elastic deformation, -F/k of the force it carries.

A stack that barely feels the structure (in series with a soft squeeze-film damper: its elongation per volt
is its free stroke, 0.96-1.05 n d33 on the HP rotor) reads mostly its own command as elongation; its
compression is what the structure does to it.

How the tuning is found (:func:`design_ppf`), from the model spec alone:

1. The synchronous response of the spec's test unbalance at the shaft (every node, y and z) over the rig's
   speed range on a 1 % frequency grid: its first peak (prominence at least a third of the largest) is the
   first critical, ``f_peak``.
2. For every candidate of a fixed grid (both inputs; ``freq_hz`` = 0.5-2 x f_peak; damping 0.1-0.7; either
   sign of ``g``; the loop gain ``|g| n d33 / w_f^2`` from 0.01 to 300), the closed-loop synchronous response
   over 0.5-2 x f_peak from the full model's frequency responses, the chain's (its band-pass and delay), the
   discrete filter's, the amplifiers' lag and the hold's half sample, with the chain's one modelled error
   (for the nominal chain: the ellipse fitted at ``fit_frequency_hz``, gain 1 / (n d33 k)): the leak conductance's
   loss, which it fits at ``fit_frequency_hz`` only (:meth:`_Loop.sensing_error`). Kept are those whose
   commands stay within VOLTAGE_BUDGET of the amplifiers' range for the test unbalance, ranked by the larger
   of their two ratios (closed / open peak) of the shaft's displacement and of the stacks' compression.
3. In that order, the first candidate with at least RETURN_DIFFERENCE of |det(I - L)| at its own gain and no
   encirclement of 0 by det(I - L) (the full model's modal FRF, 0.2 % steps with every mode's frequency and
   half-power points; the count anchored at det(0) = 1) at its gain, and at GAIN_MARGIN x it with the
   self-sensed elongation SENSING_ERROR off in gain or in phase (ROBUST_CASES), at each checked speed (the range's ends, 0.5, 1 and 1.5 x the peak's speed), and whose sampled
   closed loop (the full model's state space by zero-order hold, the amplifiers, the FIR's delay line, the
   biquad; without the leak term and the phase errors, which are no state space) has every eigenvalue inside
   the unit circle in those cases.

``sensing="gauge"`` designs for PPF fed by each stack's strain gauge instead (the inputs ``gauge_elongation``
and ``gauge_compression``: the gauge's reading, less n d33 times the measured voltage's deviation from the
offset for the second, through dsp.ppf's first-order high-pass at SENSOR_HIGHPASS_HZ): no chain delay and no
leak error, so the loop is modelled with the gauge as the stack's true elongation, the high-pass in the
chain's place (its zero at DC is what the winding count needs), the same grid, budget and robustness (the
gauge's 10 % off in gain or phase). It needs a strain gauge on every PPF actuator. ``sensing="sensor"``
feeds each actuator's filter a spec sensor of its own instead (``sensors``, the input ``sensor``: a
displacement probe on the bearing housing along the stack's line, say), through the same high-pass, the
sensor's model row as the sensed signal; the shaft's peak alone ranks its candidates (a stack driven from a
sensor elsewhere carries the control force: its compression grows where the shaft's falls).

Not modelled: the stacks' hysteresis beyond the leak (the chain's ellipse is taken as exact; in the HP sim
its amplitude-dependent error is about 5 % of the free stroke, inside SENSING_ERROR) and the plant's modal
reduction (the full model is used). The sim is what shows the result (rt.ppf_runup, docs/rotor-model.md).
"""

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal

from dsp import ppf, selfsense

RATIOS = tuple(np.round(np.geomspace(0.5, 2.0, 13), 4))  # freq_hz / f_peak
DAMPINGS = (0.1, 0.2, 0.3, 0.5, 0.7)
LOOP_GAINS = tuple(np.round(np.geomspace(0.01, 300.0, 19), 6))  # |g| n d33 / w_f^2
VOLTAGE_BUDGET = 0.2  # of the smaller distance from the offset to the [limits] voltage range
DEFAULT_VOLTAGE_BUDGET_V = 100.0  # where the spec states no voltage limits
GAIN_MARGIN = 2.0
SENSING_ERROR = 0.1  # the self-sensed elongation's error (of either sign, in phase or in quadrature) a tuning
# must stay stable with: the HP sim's chain reads 0.96 x the true elongation with a 5 % residual
# (gain factor, complex self-sensing gain) pairs every checked speed must be stable at: both at once
ROBUST_CASES = ((1.0, 1.0),) + tuple((GAIN_MARGIN, 1.0 + SENSING_ERROR * e) for e in (0, 1, -1, 1j, -1j))
RETURN_DIFFERENCE = 0.3  # the least |det(I - L)| at the nominal gain: how far the loop stays from instability
WINDING_END_TOLERANCE = 0.1  # how far from 1 det(I - L) may end, and a count from a whole number
PEAK_PROMINENCE = 1.0 / 3.0
GRID_STEP = 1.01  # the frequency grids' ratio between neighbours
STABILITY_HIGH_HZ = 2500.0  # the winding count's top: above it the band-pass and the filter leave no loop gain
SENSINGS = ("chain", "gauge", "sensor")  # what PPF is fed through (see the module docstring)
SENSING_INPUTS = {"chain": ("elongation", "compression"), "gauge": ("gauge_elongation", "gauge_compression"),
                  "sensor": ("sensor",)}


class PpfDesignError(ValueError):
    """The model gives no tuning: no actuator, no test unbalance, no peak in the speed range, or no stable
    candidate within the voltage budget (the message says which)."""


@dataclass(frozen=True)
class PpfDesign:
    """A derived tuning and what the model predicts of it.

    ``freq_hz``, ``damping``, ``gain`` (eq. A.1's g, V rad^2/s^2 per m) and ``input``: the [ppf] table's
    fields. ``peak_hz``: the first critical's frequency (the 1X there); ``open_compression_m`` and
    ``closed_compression_m``: the largest compression (0-peak, m; -F/k of the force a stack carries) of any
    stack near it for the test unbalance, without and with PPF; ``open_shaft_m``, ``closed_shaft_m``: the
    same of the shaft's largest displacement at any node;
    ``max_command_v``: the largest command amplitude (V, 0-peak) then; ``budget_v``: what it was allowed;
    ``speeds_checked_rpm``: where the loop was found stable in every one of ROBUST_CASES; ``sensing``: what
    PPF is fed through (SENSINGS).
    """

    freq_hz: float
    damping: float
    gain: float
    input: str
    peak_hz: float
    open_compression_m: float
    closed_compression_m: float
    open_shaft_m: float
    closed_shaft_m: float
    max_command_v: float
    budget_v: float
    speeds_checked_rpm: tuple
    sensing: str = "chain"
    sensors: tuple = ()  # sensing "sensor": ((actuator, sensor name), ...)

    @property
    def reductions(self):
        """(1 - closed / open peak) of the stacks' compression and of the shaft's displacement."""
        return (1.0 - self.closed_compression_m / self.open_compression_m,
                1.0 - self.closed_shaft_m / self.open_shaft_m)

    def toml(self):
        """The spec's [ppf] table stating this tuning."""
        return (f"[ppf]\nfreq_hz = {self.freq_hz:.4g}\ndamping = {self.damping:g}\n"
                f"gain_v_rad2_per_s2_m = {self.gain:.4g}\ninput = \"{self.input}\"\n"
                + ("sensors = {" + ", ".join(f'{a} = "{x}"' for a, x in self.sensors) + "}\n" if self.sensors else ""))


def voltage_budget_v(spec, actuators):
    """The command amplitude (V) a tuning may use for the test unbalance: VOLTAGE_BUDGET of the smallest
    distance from an actuator's offset to the [limits] voltage range."""
    limits = spec.limits
    room = []
    for name in actuators:
        offset = spec.stack_of(name).offset_v
        if limits.voltage_min_v is not None:
            room.append(offset - limits.voltage_min_v)
        if limits.voltage_max_v is not None:
            room.append(limits.voltage_max_v - offset)
    return VOLTAGE_BUDGET * min(room) if room else DEFAULT_VOLTAGE_BUDGET_V


class _Loop:
    """The pieces of one rig's PPF loop: the model, its actuators, their chain and amplifiers."""

    def __init__(self, rotor, chain, rate_hz, actuators, sensing="chain", sensors=None):
        if sensing not in SENSINGS:
            raise PpfDesignError(f"sensing must be {', '.join(SENSINGS[:-1])} or {SENSINGS[-1]}, got {sensing!r}")
        if sensing == "sensor" and not sensors:
            raise PpfDesignError("sensing sensor needs sensors, {actuator: spec sensor name}")
        self.rotor, self.chain, self.rate_hz, self.sensing = rotor, chain, float(rate_hz), sensing
        self.actuators = tuple(actuators)
        spec = rotor.spec
        self.free_stroke = np.array([spec.stack_of(a).n_d33_m_per_v for a in self.actuators])
        self.tau_s = np.array([1.0 / (2 * np.pi * spec.actuator(a).electrics.amplifier_bandwidth_hz)
                               for a in self.actuators])
        self.inputs = np.column_stack([rotor.input_vector(f"voltage:{a}").real for a in self.actuators])
        # the chain's loss model is a constant angle fitted at one frequency; a stack's leak conductance G is a
        # loss angle G / (w C): below the fit frequency the chain leaves -j G (1/w - 1/w_fit) U of charge in,
        # which it scales to elongation (1 / (n d33 k) m/C) like any mechanical charge
        stacks = [spec.stack_of(a) for a in self.actuators]
        electrics = [spec.actuator(a).electrics for a in self.actuators]
        self.leak_m_per_v_s = np.array([e.leak_conductance_s / (st.n_d33_m_per_v * st.stack_stiffness_n_per_m)
                                        for e, st in zip(electrics, stacks)])
        self.fit_rad_s = np.array([2 * np.pi * e.fit_frequency_hz for e in electrics])
        self.rows = np.vstack([rotor.output_row(f"stack:{a}") for a in self.actuators])
        # what each filter is fed: the stack's elongation (chain, gauge) or a sensor of its own
        self.outputs = (tuple(sensors[a] for a in self.actuators) if sensing == "sensor" else
                        tuple(f"stack:{a}" for a in self.actuators))
        self.sensed_rows = (np.vstack([rotor.output_row(name) for name in self.outputs]) if sensing == "sensor"
                            else None)
        self.shaft_rows = np.vstack([rotor.output_row(f"node:{node}:{d}") for node in range(spec.node_count)
                                     for d in "yz"])

    def synchronous(self, freqs_hz, unbalance):
        """At speed = 60 f: voltage -> elongation (f, n, n), unbalance -> elongation (f, n), voltage -> the
        shaft's displacements (f, r, n) and unbalance -> them (f, r), r = 2 x its nodes (y and z), the
        chain's :meth:`sensing_error` (f, n), and voltage -> the sensed signals (f, n, n) and unbalance -> them
        (f, n) (the elongation's arrays themselves unless a sensor is fed)."""
        n = len(self.actuators)
        rows = np.vstack([self.rows, self.shaft_rows] + ([] if self.sensed_rows is None else [self.sensed_rows]))
        plant = np.empty((freqs_hz.size, rows.shape[0], n), dtype=complex)
        disturbance = np.empty((freqs_hz.size, rows.shape[0]), dtype=complex)
        for k, f in enumerate(freqs_hz):
            rpm = 60.0 * f
            force = sum(self.rotor.unbalance_force(u["plane"], u["gmm"], u["deg"], rpm) for u in unbalance)
            out = rows @ self.rotor.solve_dynamic(rpm, f, np.column_stack([self.inputs, force]))
            plant[k], disturbance[k] = out[:, :n], out[:, n]
        error = self.sensing_error(freqs_hz)
        if self.sensed_rows is None:
            return plant[:, :n], disturbance[:, :n], plant[:, n:], disturbance[:, n:], error, plant[:, :n], \
                disturbance[:, :n]
        return (plant[:, :n], disturbance[:, :n], plant[:, n:-n], disturbance[:, n:-n], error, plant[:, -n:],
                disturbance[:, -n:])

    def controller(self, bank, freqs_hz):
        """The command per unit of the sensed signal: the chain's band-pass (and delay), or a gauge's
        high-pass, and the filter, (f,)."""
        if self.sensing == "chain":
            pre = selfsense.chain_response(self.chain, freqs_hz)
        else:
            (b0, b1), (_, a1) = self.prefilter_ba()
            z1 = np.exp(-2j * np.pi * np.asarray(freqs_hz, dtype=np.float64) / self.rate_hz)
            pre = (b0 + b1 * z1) / (1.0 + a1 * z1)
        return ppf.response(bank, freqs_hz, self.rate_hz) * pre

    def prefilter_ba(self):
        """The discrete filter between the sensed signal and PPF, as (b, a) in powers of z^-1: the chain's
        band-pass FIR (its voltage taps, which the charge path's match), or a gauge's high-pass."""
        if self.sensing == "chain":
            return np.asarray(self.chain.voltage_taps, dtype=np.float64), np.array([1.0])
        b0, a1 = ppf.design_dc_block(ppf.SENSOR_HIGHPASS_HZ, self.rate_hz)
        return np.array([b0, -b0]), np.array([1.0, a1])

    def sensing_error(self, freqs_hz):
        """The self-sensed elongation's error per volt of stack voltage from the unmodelled leak, (f, n)
        complex m/V (``freqs_hz`` > 0); zero for a gauge or a sensor (neither reads through the chain)."""
        w = 2 * np.pi * np.asarray(freqs_hz)[:, None]
        if self.sensing != "chain":
            return np.zeros((w.shape[0], len(self.actuators)), dtype=complex)
        return -1j * self.leak_m_per_v_s * (1.0 / w - 1.0 / self.fit_rad_s)

    def amplifier(self, freqs_hz):
        """Stack voltage per command, (f, n): the amplifiers' lag and the zero-order hold's half sample."""
        hold = np.exp(-1j * np.pi * np.asarray(freqs_hz) / self.rate_hz)[:, None]
        return hold / (1.0 + 2j * np.pi * np.outer(freqs_hz, self.tau_s))

    def closed(self, responses, control, amplifier, compression):
        """Closed-loop (stack compressions (f, n), shaft displacements (f, r), commands (f, n)) of
        decentralised PPF: commands c s, with s the chain's input (the elongation, less n d33 times the stack
        voltage for ``compression``); ``responses``: :meth:`synchronous`'s."""
        plant, disturbance, shaft_plant, shaft_disturbance, error, sensed_plant, sensed_disturbance = responses
        n = len(self.actuators)
        sensed = (sensed_plant - (np.diag(self.free_stroke)[None] if compression else 0.0)
                  + error[:, None, :] * np.eye(n))
        # stack voltage v = amp u, u = c (sensed v + d) -> (I - c sensed amp) u = c d
        matrix = np.eye(n)[None] - control[:, None, None] * sensed * amplifier[:, None, :]
        commands = np.linalg.solve(matrix, (control[:, None] * sensed_disturbance)[..., None])[..., 0]
        voltages = amplifier * commands
        compressions = disturbance + np.einsum("fij,fj->fi", plant, voltages) - self.free_stroke * voltages
        shaft = shaft_disturbance + np.einsum("fij,fj->fi", shaft_plant, voltages)
        return compressions, shaft, commands

    @property
    def grid_low_hz(self):
        """Where the winding count's grid starts: 0.2 Hz, where the chain's band-pass leaves no loop gain; for
        a gauge 1e-4 Hz, where its 1 Hz high-pass leaves 1e-4 of the static loop gain (the grid's
        largest, 300, at twice its gain and 10 % off, then 0.066: det(I - L) starts within WINDING_END_TOLERANCE
        of 1)."""
        return 0.2 if self.sensing == "chain" else 1e-4 * ppf.SENSOR_HIGHPASS_HZ

    def open_loop_grid(self, speed_rpm, high_hz):
        """(frequencies (f,), voltage -> elongation (f, n, n)) at ``speed_rpm`` on a grid fine enough for a
        winding count: 0.2 % steps from :attr:`grid_low_hz` to ``high_hz`` with every damped mode's frequency and its
        half-power points added; from the full model's modes (its state space's eigenvalues)."""
        names = tuple(f"voltage:{a}" for a in self.actuators)
        a, b, c = self.rotor.state_space(speed_rpm, names, self.outputs)
        poles, vectors = np.linalg.eig(a)
        modal_b = np.linalg.solve(vectors, b)
        modal_c = c @ vectors
        marks = [abs(p.imag) / (2 * np.pi) + k * abs(p.real) / (2 * np.pi) for p in poles for k in (-1, 0, 1)]
        low = self.grid_low_hz
        grid = np.concatenate([low * 1.002 ** np.arange(int(np.log(high_hz / low) / np.log(1.002)) + 1),
                               [m for m in marks if low < m < high_hz]])
        grid = np.unique(grid)
        s = 2j * np.pi * grid
        frf = np.einsum("ik,fk,kj->fij", modal_c, 1.0 / (s[:, None] - poles[None, :]), modal_b)
        return grid, frf

    def winding(self, grid, frf, bank, compression, sensing_gain=1.0):
        """(encirclements of 0 by det(I - L) over -f..f, its smallest magnitude) of the loop ``bank`` closes
        on the open-loop ``frf`` (:meth:`open_loop_grid`), the self-sensed elongation read ``sensing_gain`` x
        the true one (complex: a phase error, its conjugate at negative frequencies): 0 encirclements is a
        stable closed loop (the open loop is); NaN where the grid cannot settle the count (a non-finite
        value, an end away from 1, a count not near a whole number), which no check takes as stable."""
        n = len(self.actuators)
        control = self.controller(bank, grid)
        sensed = (sensing_gain * frf - (np.diag(self.free_stroke)[None] if compression else 0.0)
                  + self.sensing_error(grid)[:, None, :] * np.eye(n))
        det = np.linalg.det(np.eye(n)[None] - control[:, None, None] * sensed * self.amplifier(grid)[:, None, :])
        # L(0) = 0 (the band-pass's double zero at DC, a gauge's high-pass's single one) and L vanishes at the
        # top (the filter's and the band-pass's roll-off), so det(I - L) runs from 1 to 1: the phase from 0 Hz on, doubled for the
        # negative frequencies. A count the grid cannot settle (not near a whole number, or an end away from
        # 1) is NaN: no stable verdict.
        if not np.all(np.isfinite(det)):
            return float("nan"), float("nan")
        turns = np.unwrap(np.concatenate([[0.0], np.angle(det)]))
        count = 2.0 * (turns[-1] - turns[0]) / (2 * np.pi)
        if (abs(det[0] - 1.0) > WINDING_END_TOLERANCE or abs(det[-1] - 1.0) > WINDING_END_TOLERANCE
                or abs(count - round(count)) > WINDING_END_TOLERANCE):
            count = float("nan")
        return count, float(np.abs(det).min())

    def discrete_stable(self, bank, compression, speed_rpm, sensing_gain=1.0):
        """Whether the sampled closed loop at ``speed_rpm`` has every eigenvalue inside the unit circle (the
        self-sensed elongation ``sensing_gain`` x the true one)."""
        names = tuple(f"voltage:{a}" for a in self.actuators)
        a, b, c = self.rotor.state_space(speed_rpm, names, self.outputs)
        c = sensing_gain * c
        n, m = a.shape[0], len(self.actuators)
        period = 1.0 / self.rate_hz
        # plant with its amplifiers, driven by the command through a zero-order hold: [x, v]' = ...
        lag = np.diag(1.0 / self.tau_s)
        cont = np.zeros((n + 2 * m, n + 2 * m))
        cont[:n, :n], cont[:n, n:n + m] = a, b
        cont[n:n + m, n:n + m], cont[n:n + m, n + m:] = -lag, lag
        held = scipy.linalg.expm(cont * period)
        ad, bd = held[:n + m, :n + m], held[:n + m, n + m:]
        sensed = np.hstack([c, -np.diag(self.free_stroke) if compression else np.zeros((m, m))])
        pre_a, pre_b, pre_c, pre_d = self._prefilter_state_space()
        q = pre_a.shape[0]
        # per actuator: the prefilter's q states (the FIR's delay line of past sensed values, or the high-pass's
        # one) and the biquad's two states
        size_p = n + m
        size = size_p + m * q + 2 * m
        big = np.zeros((size, size))
        b0, b1, b2, _, a1, a2 = bank[0]
        line = size_p
        filt = size_p + m * q
        # the prefilter's output s[k] = D z[k] + C w[k], z[k] = sensed x[k]; w[k+1] = A w[k] + B z[k]
        # the biquad (DF2T): y = b0 s + w1; w1' = b1 s - a1 y + w2; w2' = b2 s - a2 y; command u[k] = y[k]
        s_row = np.zeros((m, size))
        for i in range(m):
            s_row[i, :size_p] = pre_d * sensed[i]
            s_row[i, line + i * q:line + (i + 1) * q] = pre_c
        y_row = b0 * s_row.copy()
        for i in range(m):
            y_row[i, filt + 2 * i] += 1.0
        big[:size_p] = ad @ np.eye(size_p, size) + bd @ y_row
        for i in range(m):
            block = slice(line + i * q, line + (i + 1) * q)
            big[block, :size_p] = np.outer(pre_b, sensed[i])
            big[block, block] = pre_a
            big[filt + 2 * i] = b1 * s_row[i] - a1 * y_row[i]
            big[filt + 2 * i, filt + 2 * i + 1] += 1.0
            big[filt + 2 * i + 1] = b2 * s_row[i] - a2 * y_row[i]
        radius = np.abs(np.linalg.eigvals(big)).max()
        return radius < 1.0


    def _prefilter_state_space(self):
        """(A (q, q), B (q,), C (q,), D) of :meth:`prefilter_ba` for one actuator: the FIR as its delay line of
        the q = taps - 1 past inputs, the high-pass as its one state."""
        b, a = self.prefilter_ba()
        if a.size == 1:
            q = b.size - 1
            return np.eye(q, k=-1), np.eye(q)[0] if q else np.zeros(0), b[1:].copy(), float(b[0])
        # y = b0 x + w; w' = b1 x - a1 y = (b1 - a1 b0) x - a1 w
        return np.array([[-a[1]]]), np.array([b[1] - a[1] * b[0]]), np.array([1.0]), float(b[0])


def first_peak_hz(frequencies, amplitude):
    """The lowest peak of ``amplitude`` over ``frequencies`` with a prominence of at least PEAK_PROMINENCE
    of its largest value (None where there is none)."""
    found, _ = scipy.signal.find_peaks(amplitude, prominence=PEAK_PROMINENCE * amplitude.max())
    return float(frequencies[found[0]]) if found.size else None


def _grid(low_hz, high_hz):
    return low_hz * GRID_STEP ** np.arange(int(np.log(high_hz / low_hz) / np.log(GRID_STEP)) + 1)


def design_ppf(rotor, chain, rate_hz, actuators, unbalance, progress=None, sensing="chain", sensors=None):
    """The PPF tuning of the module docstring for ``rotor`` (hil.rotor.RotorModel): ``chain`` one actuator's
    dsp.selfsense.SelfSensingParams, the nominal one (the ellipse fitted to the stacks' nominal model at their
    fit_frequency_hz, the gain 1 / (n d33 k): the chain whose error is modelled; every actuator's alike),
    ``actuators`` the PPF actuators' names, ``unbalance`` the test unbalance ([sim].unbalances entries).
    ``progress(text)``: a line per stage; ``sensing``: one of SENSINGS (its inputs: SENSING_INPUTS; "gauge"
    needs a strain gauge on every PPF actuator, "sensor" ``sensors``, {actuator: spec sensor name}, naming one
    for each). Returns a :class:`PpfDesign`; PpfDesignError where the model gives
    none."""
    say = progress or (lambda text: None)
    if not actuators:
        raise PpfDesignError("the rig has no actuator to tune PPF for")
    if not unbalance or not any(u["gmm"] > 0 for u in unbalance):
        raise PpfDesignError("no test unbalance to find the first critical with: the spec states no "
                             "[[test_unbalances]] (or the config's [sim].unbalances are all 0 g mm)")
    spec = rotor.spec
    if sensing == "sensor":
        sensors = sensors or {}
        strangers = [a for a in sensors if a not in spec.actuator_names]
        if strangers:
            raise PpfDesignError(f"sensing sensor: {', '.join(strangers)}: no such actuator (actuators: "
                                 f"{', '.join(spec.actuator_names)})")
        unnamed = [a for a in actuators if a not in sensors]
        if unnamed:
            raise PpfDesignError(f"sensing sensor: no sensor named for {', '.join(unnamed)} (ACTUATOR=SENSOR each)")
        known = {x.name for x in spec.sensors}
        unknown = [f"{a}'s {sensors[a]}" for a in actuators if sensors[a] not in known]
        if unknown:
            raise PpfDesignError(f"sensing sensor: {', '.join(unknown)}: no such sensor in the spec "
                                 f"({', '.join(sorted(known)) or 'none'})")
    loop = _Loop(rotor, chain, rate_hz, actuators, sensing, sensors)
    gauged = {s.actuator for s in spec.sensors if s.kind == "strain"}
    if sensing == "gauge" and not set(actuators) <= gauged:
        raise PpfDesignError(f"sensing gauge: {', '.join(a for a in actuators if a not in gauged)} "
                             f"{'has' if len(set(actuators) - gauged) == 1 else 'have'} no strain gauge in the spec "
                             "(declare [[sensors]] kind = \"strain\", actuator = NAME)")
    low_rpm, high_rpm = spec.limits.speed_range_rpm(spec.adc)
    low_hz = max(1.0, abs(low_rpm) / 60.0) if low_rpm >= 0 else 1.0
    high_hz = min(max(abs(low_rpm), abs(high_rpm)) / 60.0, 0.4 * rate_hz)
    if not high_hz > 1.5 * low_hz:
        raise PpfDesignError(f"the speed range {low_rpm:g}..{high_rpm:g} rpm is too narrow to find a peak in")
    say(f"the test unbalance's synchronous response, {low_hz:.3g}-{high_hz:.4g} Hz")
    freqs = _grid(low_hz, high_hz)
    shaft_open = np.abs(loop.synchronous(freqs, unbalance)[3]).max(axis=1)
    peak_hz = first_peak_hz(freqs, shaft_open)
    if peak_hz is None:
        raise PpfDesignError(f"the shaft's response to the test unbalance has no peak in {low_rpm:g}.."
                             f"{high_rpm:g} rpm: there is no critical speed for PPF to damp")
    near = _grid(max(low_hz, 0.5 * peak_hz), min(high_hz, 2.0 * peak_hz))
    responses = loop.synchronous(near, unbalance)
    open_compression = np.abs(responses[1]).max()
    open_shaft = np.abs(responses[3]).max()
    amplifier = loop.amplifier(near)
    budget = voltage_budget_v(spec, actuators)
    say(f"first peak at {peak_hz:.2f} Hz ({60 * peak_hz:.0f} rpm): "
        f"{len(SENSING_INPUTS[sensing]) * len(RATIOS) * len(DAMPINGS) * 2 * len(LOOP_GAINS)} candidates")
    candidates = []
    for input_name in SENSING_INPUTS[sensing]:
        compression = input_name.endswith("compression")
        for ratio in RATIOS:
            freq_hz = float(ratio * peak_hz)
            if freq_hz >= 0.45 * rate_hz:
                continue
            w2 = (2 * np.pi * freq_hz) ** 2
            for damping in DAMPINGS:
                shape = loop.controller(ppf.design_ppf(freq_hz, damping, 1.0, rate_hz), near)
                for sign in (-1.0, 1.0):
                    for loop_gain in LOOP_GAINS:
                        gain = float(sign * loop_gain * w2 / loop.free_stroke.max())
                        compressions, shaft, commands = loop.closed(responses, gain * shape, amplifier, compression)
                        volts = float(np.abs(commands).max())
                        if not (np.isfinite(volts) and volts <= budget):
                            continue
                        peaks = (float(np.abs(compressions).max()), float(np.abs(shaft).max()))
                        worse = (peaks[1] / open_shaft if sensing == "sensor" else
                                 max(peaks[0] / open_compression, peaks[1] / open_shaft))
                        candidates.append((worse, volts, freq_hz, damping, gain, input_name, peaks))
    candidates.sort(key=lambda c: c[:2])
    speeds = sorted({max(low_rpm, 0.0), 30.0 * peak_hz, 60.0 * peak_hz, 90.0 * peak_hz, high_rpm})
    speeds = tuple(float(s) for s in speeds if max(low_rpm, 0.0) <= s <= high_rpm)
    say(f"the open loop at {', '.join(f'{s:.0f}' for s in speeds)} rpm")
    grids = [loop.open_loop_grid(rpm, min(0.45 * rate_hz, STABILITY_HIGH_HZ)) for rpm in speeds]
    for worse, volts, freq_hz, damping, gain, input_name, peaks in candidates:
        if worse >= 1.0:
            break
        compression = input_name.endswith("compression")
        cases = [(ppf.design_ppf(freq_hz, damping, factor * gain, rate_hz), sensing)
                 for factor, sensing in ROBUST_CASES]
        nominal = ppf.design_ppf(freq_hz, damping, gain, rate_hz)
        if all(loop.winding(grid, frf, nominal, compression)[1] >= RETURN_DIFFERENCE for grid, frf in grids) and all(
                abs(loop.winding(grid, frf, bank, compression, sensing)[0]) < 0.5
                for bank, sensing in cases for grid, frf in grids):
            say(f"{input_name} {freq_hz:.4g} Hz, damping {damping:g}, g {gain:.4g}: {100 * (1 - worse):.0f} % "
                "predicted; its discrete closed loop")
            # a phase error is no real system: its cases are the winding count's alone
            if all(loop.discrete_stable(bank, compression, rpm, sensing.real) for bank, sensing in cases
                   if np.imag(sensing) == 0 for rpm in speeds):
                return PpfDesign(float(freq_hz), float(damping), float(gain), input_name, float(peak_hz),
                                 float(open_compression), peaks[0], float(open_shaft), peaks[1], volts,
                                 float(budget), speeds, sensing,
                                 tuple((a, sensors[a]) for a in actuators) if sensing == "sensor" else ())
    raise PpfDesignError(f"no PPF candidate lowers the first peak ({peak_hz:.2f} Hz) within {budget:.0f} V and "
                         f"stays stable at its gain and at {GAIN_MARGIN:g} x it with "
                         f"{ {'chain': 'the self-sensing', 'gauge': 'the gauges'}.get(sensing, 'the sensors')} "
                         f"{100 * SENSING_ERROR:g} % off, {RETURN_DIFFERENCE:g} from instability, on a grid "
                         "that settles its winding count")
