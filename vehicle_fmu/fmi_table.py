"""The interface-table record shared with the bridge FMU; its one source is ``bridge_fmu/fmi_table.py``.

In the source tree this module re-exports that one; ``build.py`` bundles the
real file in place of this one (see ``fmi_slave.py``).
"""
from bridge_fmu.fmi_table import FmiVariable, check_units

__all__ = ["FmiVariable", "check_units"]
