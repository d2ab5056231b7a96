"""Railway load models (EN57 electric unit) of the vehicle–bridge interaction project.

Vertical displacements and forces are positive downward (a contact force
presses the rail down).  Everything here is plain NumPy; the FMU facade
(``fmu.py``) only maps FMI variables onto :class:`VehicleModel` calls.
"""
from .cars import CarParameters, en57_car, EN57_STUDY_TABLE, GRAVITY_M_S2
from .train import Train, parse_composition
from .load_models import LOAD_MODELS, WheelsetSystem, wheelset_system
from .model import VehicleModel, VehicleState

__all__ = ["CarParameters", "en57_car", "EN57_STUDY_TABLE", "GRAVITY_M_S2", "Train",
           "parse_composition", "LOAD_MODELS", "WheelsetSystem", "wheelset_system",
           "VehicleModel", "VehicleState"]
