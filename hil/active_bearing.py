"""An active bearing (``[[active_bearings]]``, thesis Fig 3.10) as the composition of general parts.

``[[active_bearings]]`` is shorthand: the model builds it from a rigid cage body and connections, the same
parts a spec can state itself with ``[[bodies]]`` and ``[[connections]]``:

- the cage: a point mass (one plane) or a rigid body (``cage_mass_kg``, ``cage_inertia_kgm2``) whose points
  are the bearing's planes, at their shaft nodes' axial positions, in the order listed;
- per plane: a ball bearing, a spring-damper (rotor node - cage point) of ``ball_bearing_stiffness_n_per_m``
  in y and z; a disc spring (cage point - ground) of ``disc_spring_stiffness_n_per_m``;
- per actuator, after its plane's two springs (y before z): a stack connection (cage point --contact-- stack
  mass --stack-- ground) along the actuator's direction, with the bearing's stack mechanics.

That order is the one the matrices are summed in, which keeps an active bearing's matrices those of the
dedicated assembly of earlier builds to the bit (tests/hil/test_large_models.py's IMS digest).
"""

from dataclasses import dataclass

from hil.spec import ROTOR_BODY, Body, Connection, StackConnection

LINES = {"y": (1.0, 0.0), "z": (0.0, 1.0)}


@dataclass(frozen=True)
class ActiveBearingParts:
    """The parts of one active bearing: its ``cage`` (:class:`hil.spec.Body`) and ``parts``, the
    :class:`hil.spec.Connection` and :class:`hil.spec.StackConnection` in assembly order."""

    cage: Body
    parts: tuple

    @property
    def stacks(self):
        """The stack connections, in assembly order (their DOF follow the bearing's actuator listing)."""
        return tuple(part for part in self.parts if isinstance(part, StackConnection))


def cage_name(bearing_name):
    """The cage body's name: not a channel name (it holds a dot), so no spec body can take it."""
    return f"{bearing_name}.cage"


def compose(bearing, node_positions_m):
    """The :class:`ActiveBearingParts` of a :class:`hil.spec.ActiveBearing`; ``node_positions_m``: the shaft's
    node positions (m), where the cage's points lie."""
    name = cage_name(bearing.name)
    if len(bearing.nodes) == 1:
        cage = Body(name, mass_kg=bearing.cage_mass_kg)
    else:
        cage = Body(name, mass_kg=bearing.cage_mass_kg, transverse_inertia_kgm2=bearing.cage_inertia_kgm2,
                    points_m=tuple(node_positions_m[node] for node in bearing.nodes))
    acting = {(actuator.node, actuator.direction): actuator for actuator in bearing.actuators}
    ball, disc = bearing.ball_bearing_stiffness_n_per_m, bearing.disc_spring_stiffness_n_per_m
    parts = []
    for point, node in enumerate(bearing.nodes):
        cage_point = (name, point)
        parts.append(Connection(f"{bearing.name}.ball_bearing{point}", "spring_damper",
                                ((ROTOR_BODY, node), cage_point), kyy=ball, kzz=ball))
        parts.append(Connection(f"{bearing.name}.disc_spring{point}", "spring_damper", (cage_point, None),
                                kyy=disc, kzz=disc))
        for direction in ("y", "z"):
            actuator = acting.get((node, direction))
            if actuator is not None:
                parts.append(StackConnection((cage_point, None), direction, bearing.stack, actuator,
                                             LINES[direction]))
    return ActiveBearingParts(cage, tuple(parts))
