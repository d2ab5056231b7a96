"""Recorded time histories of one passage, and their CSV form.

The CSV's first three columns are always ``time_s,displacement_m,
acceleration_m_s2`` (sensor deflection and acceleration, positive downward);
more columns follow.  A run that stopped early is written to
``<name>.partial.csv`` and never to the requested file name, so a partial
record cannot pass for a complete one.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

LEADING_COLUMNS = ("time_s", "displacement_m", "acceleration_m_s2")


@dataclass
class SimulationResult:
    """Columns of equal length keyed by name (SI units in the names), plus metadata."""

    columns: dict[str, np.ndarray]
    metadata: dict = field(default_factory=dict)
    complete: bool = True

    def __post_init__(self):
        missing = [c for c in LEADING_COLUMNS if c not in self.columns]
        if missing:
            raise ValueError(f"result lacks the leading columns {missing}")
        lengths = {len(v) for v in self.columns.values()}
        if len(lengths) != 1:
            raise ValueError(f"result columns have different lengths {sorted(lengths)}")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def time_s(self) -> np.ndarray:
        return self.columns["time_s"]

    @property
    def displacement_m(self) -> np.ndarray:
        return self.columns["displacement_m"]

    @property
    def acceleration_m_s2(self) -> np.ndarray:
        return self.columns["acceleration_m_s2"]

    def names(self) -> list[str]:
        lead = list(LEADING_COLUMNS)
        return lead + [n for n in self.columns if n not in LEADING_COLUMNS]

    def as_structured_array(self) -> np.ndarray:
        names = self.names()
        out = np.empty(len(self.time_s), dtype=[(n, float) for n in names])
        for n in names:
            out[n] = self.columns[n]
        return out

    def write_csv(self, path: str | Path) -> Path:
        """Write the CSV (and a ``.json`` sidecar with the metadata); returns the path used."""
        path = Path(path)
        if not self.complete:
            path = path.with_name(path.stem + ".partial" + path.suffix)
        path.parent.mkdir(parents=True, exist_ok=True)
        names = self.names()
        data = np.column_stack([self.columns[n] for n in names])
        np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
        meta = dict(self.metadata, complete=self.complete, columns=names)
        path.with_suffix(".json").write_text(json.dumps(meta, indent=2, default=str))
        return path


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a CSV written by :meth:`SimulationResult.write_csv`."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {n: np.asarray(data[n]) for n in data.dtype.names}
