"""Pneumatic networks: tubes and actuators joined at nodes, with sources, valves, sensors.

The parts of a network that come before stepping (docs/network.md):

* :mod:`~pneugym.network.iso6358` -- the ISO 6358 flow law (C¹, with analytic derivatives);
* :mod:`~pneugym.network.components` -- validated, frozen component dataclasses;
* :mod:`~pneugym.network.description` -- :class:`Network` (builder, validation, files).

``import pneugym`` does not import this package. ``BatchedNetworkStepper`` (the compiled
kernel, :mod:`~pneugym.network.batched`) is imported on first use.
"""

from pneugym.network.components import (
    Actuator,
    Atmosphere,
    CheckValve,
    FlowSensor,
    LinearValve,
    Node,
    Orifice,
    PressureSensor,
    PressureSource,
    Regulator,
    Tank,
    Tube,
    Valve22,
    Valve32,
)
from pneugym.network.description import (
    Network,
    load_network,
    network_from_dict,
    network_to_dict,
    save_network,
    stepper_boundary,
)


def __getattr__(name):
    if name == "BatchedNetworkStepper":  # the compiled kernel, imported on first use
        from pneugym.network.batched import BatchedNetworkStepper

        return BatchedNetworkStepper
    raise AttributeError(f"module 'pneugym.network' has no attribute {name!r}")


__all__ = ["Actuator", "Atmosphere", "BatchedNetworkStepper", "CheckValve", "FlowSensor", "LinearValve", "Network",
           "Node", "Orifice", "PressureSensor", "PressureSource", "Regulator", "Tank", "Tube", "Valve22", "Valve32",
           "load_network", "network_from_dict", "network_to_dict", "save_network", "stepper_boundary"]
