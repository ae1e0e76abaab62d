"""``rt-layout``: the layouts a rig description gives, for review before the rig is wired.

    rt-layout                                    # the IMS preset at the defaults (10 kHz)
    rt-layout my_rig.toml --rate 5000            # a rotor spec of your own
    rt-layout --config rig.toml --json           # the model of a rig config, as JSON
    rt-layout my_rig.toml --dbc my_rig.dbc       # also write the CAN DBC generated for it

It prints every actuator (bearing, plane node, direction, nominal
electrics) and sensor, then every layout derived from them (hil.layout):
the simulator's frame, the link frame a DAQ delivers, the ring row that is
also a recording's row, the command; then the wire frames (CAN FD
DAQ_BLOCK / COMMAND_BLOCK, MAVLink 2 TUNNEL) and whether each link carries
them at the rate (the bus budget rt-loop checks before it touches a bus);
last the shared-memory link's slots and its contract text with the SHA-256 a
DAQ written against drivers/rotorsense_shm.h puts in the segment's header.

Exit status: 0 printed (a link that cannot carry the rate is reported, not
an error), 2 bad input (one line, nothing written).
"""

import argparse
import json
import sys

from drivers.budget import BudgetError, check
from drivers.canbus import COMMAND_FRAME, INPUT_FRAME, can_link_budget, formats
from drivers.dbc import (block_format, check_against_layout, default_references, generate_dbc, load_dbc_text,
                         rig_formats)
from drivers.mavlink_serial import serial_formats, serial_link_budget
from drivers.shm_layout import contract_hash, contract_text, geometry_for
from drivers.wire import WireError
from hil.layout import RigLayout
from hil.rig import load_rotor
from hil.config import DEFAULT_SPEC, ConfigError, RigConfig, load_config
from dsp.pipes import quiet_on_closed_pipe


def parser():
    p = argparse.ArgumentParser(prog="rt-layout", description="Print the channels, columns, units and wire frames a "
                                "rig description gives, and the bus budget of each link.",
                                epilog="Exit status: 0 printed (links that cannot carry the rate are reported), "
                                       "2 bad input.")
    p.add_argument("spec", nargs="?", help="rotor spec (TOML path or preset name; default: the --config's model, "
                                           f"else {DEFAULT_SPEC})")
    p.add_argument("--config", help="rig config whose [model].spec, [loop].rate_hz and [driver] link settings "
                                    "(bitrate, data_bitrate, baud, samples_per_block, dbc) to use")
    p.add_argument("--rate", type=float, metavar="HZ", help="sample rate for the budgets (default the config's, 10000)")
    p.add_argument("--references", metavar="NAME,NAME",
                   help="spec sensor names the DAQ block carries, e.g. eddy_a_y,eddy_a_z (on the wire as NAME_m, a "
                        "force sensor NAME_n), instead of the default: the first actuator's strain gauge, if any; "
                        "'' for none")
    p.add_argument("--samples", type=int, help="CAN: samples per block (default: as many as fit 64 bytes)")
    p.add_argument("--dbc", metavar="OUT.dbc", help="write the generated DBC to this file")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    return p


def describe(config, spec, references=None, samples=None):
    """(A JSON-ready dict: the rig's actuators, sensors, layouts and wire frames with their budgets; the DBC
    text, or None when the rig's frames do not fit CAN FD). ``references`` or ``samples`` asked for and
    impossible: WireError (the user's input), not a report."""
    layout = RigLayout.from_spec(spec)
    rate = config.loop.rate_hz
    d = config.driver
    out = layout.describe()
    out["spec"] = spec.name
    out["rate_hz"] = rate
    out["actuators"] = [{"name": a.name, "bearing": spec.bearing_of(a.name) and spec.bearing_of(a.name).name,
                         "connection": _connection_of(spec, a.name), "node": a.node, "body": a.body,
                         "direction": a.direction, "offset_v": spec.stack_of(a.name).offset_v,
                         "capacitance_f": a.electrics.capacitance_f,
                         "amplifier_bandwidth_hz": a.electrics.amplifier_bandwidth_hz,
                         "fit_frequency_hz": a.electrics.fit_frequency_hz} for a in spec.actuators]
    asked = references
    references = default_references(spec) if references is None else tuple(references)
    links = {}
    text = None
    try:
        if d.dbc:  # the rig config's own DBC: its frames, checked against the rig's channels
            daq, command, _ = formats(d.dbc)
            check_against_layout(daq, command, layout)
        else:
            text = generate_dbc(spec, samples=samples, references=references)
            database = load_dbc_text(text)
            daq = block_format(database.get_message_by_name(INPUT_FRAME))
            command = block_format(database.get_message_by_name(COMMAND_FRAME))
        links["can"] = _link(daq, command, lambda: can_link_budget(daq, command, rate, d.bitrate, d.data_bitrate))
    except WireError as error:
        if samples is not None or asked is not None or d.dbc:
            raise
        links["can"] = {"error": str(error)}
    daq_s, command_s = serial_formats(d.samples_per_block, d.dbc, spec) if d.dbc else \
        rig_formats(spec, d.samples_per_block, references, crc=False)
    links["serial"] = _link(daq_s, command_s, lambda: serial_link_budget(daq_s, command_s, rate, d.baud))
    links["shm"] = _shm_link(layout, rate, config.loop.ring_seconds)
    out["links"] = links
    return out, text


def _shm_link(layout, rate_hz, ring_seconds):
    """The shared-memory link: one sample per slot, no bus budget; the contract a DAQ's header must carry;
    rings of ``ring_seconds`` (rt-fake-daq's default, [loop].ring_seconds)."""
    g = geometry_for(layout, rate_hz, ring_seconds)
    return {"samples_per_block": 1, "input_channels": list(layout.link_channels),
            "input_slot_bytes": g.in_slot_words * 8, "command_channels": list(layout.command_channels),
            "command_slot_bytes": g.out_slot_words * 8, "default_ring_slots": g.in_slots,
            "segment_bytes": g.total_bytes, "contract_text": contract_text(layout, rate_hz),
            "contract_sha256": contract_hash(layout, rate_hz).hex()}


def _link(daq, command, budget):
    entry = {"samples_per_block": daq.samples, "input_channels": list(daq.names), "input_bytes": daq.size_bytes,
             "command_channels": list(command.names), "command_bytes": command.size_bytes}
    try:
        found = budget()
        entry["budget"] = found.describe()
        entry["utilisation"] = round(found.utilisation, 4)
        check(found)
        entry["fits"] = True
    except BudgetError as error:
        entry["fits"] = False
        entry["budget"] = str(error)
    return entry


def _connection_of(spec, name):
    """A stack connection's ends and line ({from, to, line_yz}), or None for an active bearing's actuator."""
    connection = spec.stack_connection_of(name)
    if connection is None:
        return None
    (body, node), to = connection.ends
    return {"from": f"{body}:{node}", "to": "ground" if to is None else f"{to[0]}:{to[1]}",
            "line_yz": [round(v, 12) for v in connection.line]}


def print_text(info, out):
    out.write(f"rig {info['spec']!r} at {info['rate_hz']:g} Hz: {len(info['actuators'])} actuators, "
              f"{len(info['sensors'])} sensors\n")
    for a in info["actuators"]:
        where = (f"{a['bearing']!r} node {a['node']} {a['direction']}" if a["connection"] is None else
                 f"stack from {a['connection']['from']} to {a['connection']['to']} along "
                 + (a["direction"] if a["direction"] in ("y", "z") else
                    "({:.3f}, {:.3f}) in y-z".format(*a["connection"]["line_yz"])))
        out.write(f"  actuator {a['name']}: {where}, offset "
                  f"{a['offset_v']:g} V, nominal {a['capacitance_f'] * 1e6:.3g} uF, amplifier "
                  f"{a['amplifier_bandwidth_hz']:g} Hz, ellipse fitted at {a['fit_frequency_hz']:g} Hz\n")
    for s in info["sensors"]:
        where = (f"on {s['actuator']}" if "actuator" in s else
                 f"{'' if s['body'] == 'rotor' else s['body'] + ' '}node {s['node']} "
                 + (s["direction"] if "line_yz" not in s else "along ({:.3f}, {:.3f}) in y-z".format(*s["line_yz"])))
        out.write(f"  sensor {s['name']}: {s['kind']} {where}\n")
    for key, title in (("sim_frame", "sim frame (the plant, per tick)"), ("link_frame", "link frame (a DAQ, per "
                       "sample)"), ("ring_and_recording", "ring row = recording row"), ("command", "command")):
        rows = info[key]
        out.write(f"{title}: {len(rows)} columns\n")
        out.write("".join(f"  {r['column']:3d}  {r['name']:<28s} {r['unit']}\n" for r in rows))
    for name, link in info["links"].items():
        if name == "shm":
            out.write(f"shm: 1 sample per slot, input slot {link['input_slot_bytes']} bytes, command slot "
                      f"{link['command_slot_bytes']} bytes, rings of {link['default_ring_slots']} slots "
                      f"({link['segment_bytes']} bytes); contract sha256 {link['contract_sha256']} of:\n")
            out.write("".join(f"    {line}\n" for line in link["contract_text"].splitlines()))
            continue
        if "error" in link:
            out.write(f"{name}: cannot carry this rig: {link['error']}\n")
            continue
        verdict = "fits" if link["fits"] else "DOES NOT FIT"
        plural = "s" if link["samples_per_block"] != 1 else ""
        out.write(f"{name}: {link['samples_per_block']} sample{plural} per block, input {link['input_bytes']} bytes "
                  f"({', '.join(link['input_channels'])}), command {link['command_bytes']} bytes; {verdict}: "
                  f"{link['budget']}\n")


@quiet_on_closed_pipe
def main(argv=None):
    args = parser().parse_args(argv)
    try:
        config = load_config(args.config) if args.config else RigConfig()
        if args.rate is not None:
            config = config.replace("loop", rate_hz=args.rate)
        spec = load_rotor(args.spec or config.model_spec, "spec").spec
        RigLayout.from_spec(spec)
        references = None
        if args.references is not None:
            references = tuple(x.strip() for x in args.references.split(",") if x.strip())
        info, text = describe(config, spec, references, args.samples)
        if args.dbc:
            if text is None:
                reason = info["links"]["can"].get("error") or f"[driver].dbc names the rig's DBC, {config.driver.dbc}"
                raise ConfigError(f"--dbc: no DBC generated: {reason}")
            with open(args.dbc, "w") as handle:
                handle.write(text)
    except (ConfigError, ValueError) as error:
        print(f"rt-layout: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"rt-layout: cannot write {args.dbc}: {error.strerror}", file=sys.stderr)
        return 2
    if args.json:
        json.dump(info, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print_text(info, sys.stdout)
        if args.dbc:
            print(f"wrote {args.dbc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
