"""The smooth catalogue effects the measurement timing is fitted beside (METHOD.md §1).

A channel delay shifts a response in time; so, in part, does a heavier train,
a stiffer or less damped span or a step at the span's entry: fitted against
the baseline alone, the delays absorb part of such effects (own-model records
of a span 1 % less stiff: 3.4 ms off the chains' delays, 1.1 ms with the
stiffness fitted beside them).  :class:`EffectNuisances` gives the
timing calibration (:func:`.timing.calibrate_timing`) each of these effects
linearised about the model — the prediction's change per unit of its
parameter, one run (or one multi-column run) per passage each — to fit beside
the delays and speeds and then drop.  The effects are still found, fitted and
decided on by the search; here they only keep the timing honest.

Columns per passage are (C, n, E) in the passage's channel order, SI units per
unit of each parameter (kg of payload per car, EI factor, damping ratio, metre
of entry step); signals positive downward.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge_fmu.irregularities import EntryStep

from .calibrate import UNIT_M
from .effects import CATALOGUE
from .model_setup import ModelSetup
from .models import simulate, simulate_columns
from .sensitivity import ProfileInputs

# effect id → (parameter, probe step from the model's own value): small enough to be linear,
# large enough to stand out of the solver's rounding
PROBES = {
    "payload": ("mass_per_car_kg", 2000.0),
    "bridge_stiffness": ("factor", 0.01),
    "damping": ("ratio", None),          # 20 % of the model's own ratio
}
ENTRY_STEP_RAMP_M = 0.3
# the step is fitted as two steps whose ramps' middles lie this far either side of the
# abutment joint [m]: their heights' sum is the step's, their balance moves it (a real
# step is not centred on x = 0, and a step's impact placed wrong is a delay to the timing fit)
ENTRY_STEP_STARTS_M = (-0.15, 0.15)


def entry_step_label(x_m: float) -> str:
    """The column name of the entry step starting at ``x_m`` [m]."""
    return f"entry_step@{x_m:+g}m"


@dataclass(frozen=True)
class EffectNuisances:
    """The effects of :data:`PROBES` and ``entry_step`` that apply to ``setup``, linearised
    about it (:meth:`columns`): the entry step only where a linear wheel–rail contact
    feels the rail (not moving forces, not a Hertz contact: its response is not linear in
    the step), as two columns (:data:`ENTRY_STEP_STARTS_M`).  ``names`` are the columns'
    names: effect ids, and ``entry_step@<x>m`` for the step's."""

    setup: ModelSetup
    names: tuple

    @classmethod
    def for_setup(cls, setup: ModelSetup) -> "EffectNuisances":
        ids = [e for e in (*PROBES, "entry_step")
               if CATALOGUE[e].not_applicable(setup) is None
               and (e != "entry_step" or (setup.contact == "linear" and setup.model != "mf"))]
        names = [n for e in ids for n in ((entry_step_label(x) for x in ENTRY_STEP_STARTS_M)
                                          if e == "entry_step" else (e,))]
        return cls(setup, tuple(names))

    def _probe(self, effect_id: str) -> tuple[dict, float]:
        name, step = PROBES[effect_id]
        if effect_id == "damping":
            own = self.setup.bridge.damping_ratio
            return {name: 1.2 * own}, 0.2 * own
        own = 1.0 if effect_id == "bridge_stiffness" else 0.0
        return {name: own + step}, step

    def columns(self, passage, baseline: np.ndarray) -> np.ndarray:
        """(C, n, E) change of ``passage``'s prediction per unit of each effect's parameter,
        ``baseline`` (C, n) its prediction by ``setup``."""
        step_cols = {}
        if any(n.startswith("entry_step@") for n in self.names):
            cols = simulate_columns(self.setup, passage, ProfileInputs(
                [EntryStep(UNIT_M, x, ENTRY_STEP_RAMP_M) for x in ENTRY_STEP_STARTS_M]))
            step_cols = {entry_step_label(x): cols[:, :, k] / UNIT_M
                         for k, x in enumerate(ENTRY_STEP_STARTS_M)}
        out = []
        for effect_id in self.names:
            if effect_id in step_cols:
                out.append(step_cols[effect_id])
                continue
            params, step = self._probe(effect_id)
            # a finite difference, not a claim about the span: the probe may step past the
            # physical range when the model sits at its edge (a damping ratio found at 0.06)
            probed = simulate(CATALOGUE[effect_id].apply(self.setup, params, check_range=False),
                              passage)
            out.append((np.asarray(probed) - baseline) / step)
        return np.stack(out, axis=2)
