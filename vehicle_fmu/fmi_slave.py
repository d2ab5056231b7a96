"""The FMI plumbing shared with the bridge FMU; its one source is ``bridge_fmu/fmi_slave.py``.

In the source tree this module re-exports that one.  ``build.py`` bundles the
real file in place of this one, so that a built car FMU imports nothing from
``bridge_fmu`` (two FMUs in one process must not share a module name).
"""
from bridge_fmu.fmi_slave import (TYPES, TableSlave, decode_state, encode_state,
                                  state_envelope_problem)

__all__ = ["TYPES", "TableSlave", "decode_state", "encode_state", "state_envelope_problem"]
