"""The small network the network-run tests share (imported by the test modules)."""

from pneugym.fluid import BladderActuator
from pneugym.network import (
    Actuator,
    FlowSensor,
    Network,
    Node,
    Orifice,
    PressureSensor,
    PressureSource,
    Tube,
)

#: The source's gauge pressure (Pa).
P_SRC = 1e5


def small_network(length=0.2, cells=8, C=2e-9):
    """source (1 bar) -> orifice (C m^3/(s Pa), b 0.3) -> manifold (2 uL) -> tube (``length``
    m, ``cells`` cells) -> fitting -> 3-bladder actuator, with a bladder and a flow sensor."""
    net = Network()
    net.add(PressureSource("src", P_SRC), Node("supply"), Orifice("orifice", C=C, b=0.3),
            Node("manifold", 2e-6), Tube("line", length, 1e-3, 3e-4, 5e7, cells=cells), Node("fitting", 1e-7),
            Actuator("act", BladderActuator(n_bladders=3)), PressureSensor("p_tip", "act", bladder=2),
            FlowSensor("q_orifice", "orifice"))
    net.connect("src.out", "supply").connect("orifice.in", "supply").connect("orifice.out", "manifold")
    net.connect("line.inlet", "manifold").connect("line.far", "fitting").connect("act.inlet", "fitting")
    return net
