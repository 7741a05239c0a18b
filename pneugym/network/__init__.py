"""Pneumatic networks: tubes and actuators joined at nodes, with sources, valves, sensors.

The parts of issue 16 that come before stepping (docs/network.md):

* :mod:`~pneugym.network.iso6358` -- the ISO 6358 flow law (C¹, with analytic derivatives);
* :mod:`~pneugym.network.components` -- validated, frozen component dataclasses;
* :mod:`~pneugym.network.description` -- :class:`Network` (builder, validation, files).

``import pneugym`` does not import this package.
"""
