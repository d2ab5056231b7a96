"""Span and track model of the vehicle–bridge interaction project.

Vertical displacement, velocity and acceleration are positive downward.
Everything here is plain NumPy/SciPy; the FMU facade (``fmu.py``) only maps
FMI variables onto :class:`~bridge_fmu.model.BridgeModel` calls.
"""
from .parameters import BridgeParameters, BridgePreset, PRESETS, bridge_preset
from .track import RailProfile, FlatProfile
from .model import BridgeModel, BridgeState, NewmarkScheme

__all__ = ["BridgeParameters", "BridgePreset", "PRESETS", "bridge_preset",
           "RailProfile", "FlatProfile", "BridgeModel", "BridgeState", "NewmarkScheme"]
