"""The residual report of :func:`~addon.core.register.register_stations`: per station, per
constraint, per target; as text and as JSON."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from .poses import pose_difference


# --------------------------------------------------------------------------------------------
# 7. Stations


@dataclass
class StationReport:
    """What registration did to one station (poses map the station's local frame to common)."""

    name: str
    pose_before: np.ndarray
    pose_after: np.ndarray
    start: str                 # "reference", "markers", "two targets + level", "coarse search", "file pose"
    n_markers: int = 0
    marker_sigmas_mm: list = field(default_factory=list)
    rejected_groups: list = field(default_factory=list)

    @property
    def change(self) -> tuple[float, float]:
        """(metres, degrees) the station moved: translation of its scanner origin, turn."""
        return pose_difference(self.pose_before, self.pose_after)


@dataclass
class PairReport:
    """One constraint between stations ``a`` and ``b`` (indices into the scan set's stations).

    ``kind`` is ``"markers"`` (matched targets) or ``"icp"`` (cloud to cloud). For markers,
    ``matches`` lists (target in a, target in b) and ``marker_errors_mm`` each target's final
    disagreement (dx, dy, dz, |e|) in the common frame; for ICP, the RMS values are point
    distances of the correspondences within ``max_distance`` (metres) before and after, and
    ``overlap`` the fraction of b's sampled points that found a partner.
    """

    a: int
    b: int
    kind: str
    matches: list = field(default_factory=list)
    marker_errors_mm: list = field(default_factory=list)
    rms_before: float = float("nan")
    rms_after: float = float("nan")
    plane_rms_before: float = float("nan")
    plane_rms_after: float = float("nan")
    overlap: float = float("nan")
    max_distance: float = float("nan")
    iterations: int = 0
    converged: bool = False
    graph_error: tuple = (0.0, 0.0)   # (mm, degrees) left after the global adjustment


@dataclass
class RegistrationReport:
    """The residual report of :func:`register_stations` (printable, and JSON for a file)."""

    method: str
    reference: str
    stations: list
    pairs: list
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """Plain JSON-ready dict (poses as nested lists, lengths in metres unless named _mm)."""
        def clean(value):
            if isinstance(value, np.ndarray):
                return value.tolist()
            if isinstance(value, float) and not math.isfinite(value):
                return None
            if isinstance(value, (list, tuple)):
                return [clean(v) for v in value]
            if isinstance(value, (np.floating, np.integer)):
                return clean(value.item())
            return value

        names = [s.name for s in self.stations]
        stations = []
        for s in self.stations:
            moved, turned = s.change
            stations.append({"name": s.name, "start": s.start, "pose_before": clean(s.pose_before),
                             "pose_after": clean(s.pose_after), "moved_m": moved, "turned_deg": turned,
                             "n_markers": s.n_markers, "marker_sigmas_mm": clean(s.marker_sigmas_mm),
                             "rejected_groups": list(s.rejected_groups)})
        pairs = []
        for p in self.pairs:
            pairs.append({"a": names[p.a], "b": names[p.b], "kind": p.kind, "matches": clean(p.matches),
                          "marker_errors_mm": clean(p.marker_errors_mm), "rms_before_m": clean(p.rms_before),
                          "rms_after_m": clean(p.rms_after), "plane_rms_before_m": clean(p.plane_rms_before),
                          "plane_rms_after_m": clean(p.plane_rms_after), "overlap": clean(p.overlap),
                          "max_distance_m": clean(p.max_distance), "iterations": p.iterations,
                          "converged": p.converged, "graph_error_mm_deg": clean(p.graph_error)})
        return {"format": "scanreel registration report", "version": 1, "method": self.method,
                "reference": self.reference, "stations": stations, "constraints": pairs,
                "notes": list(self.notes)}

    def to_json(self) -> str:
        """:meth:`to_dict` as indented JSON text (the Blender layer and render/movie.py write it
        beside the scan, :func:`report_path`, through ``addon.formats.atomic``)."""
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def format(self) -> str:
        """The report as text: one line per station, per constraint and per target."""
        names = [s.name for s in self.stations]
        lines = [f"Registration ({self.method}), reference station {self.reference!r}"]
        for s in self.stations:
            moved, turned = s.change
            sig = ""
            if s.marker_sigmas_mm:
                sig = f", {s.n_markers} targets (sigma {min(s.marker_sigmas_mm):.1f}-" \
                      f"{max(s.marker_sigmas_mm):.1f} mm)"
            lines.append(f"  station {s.name}: start {s.start}, moved {moved:.4f} m, "
                         f"turned {turned:.4f} deg{sig}")
        for p in self.pairs:
            head = f"  {p.kind} {names[p.a]} <- {names[p.b]}:"
            if p.kind == "markers":
                errors = [e[3] for e in p.marker_errors_mm]
                rms = math.sqrt(sum(e * e for e in errors) / len(errors)) if errors else float("nan")
                lines.append(f"{head} {len(p.matches)} targets, RMS {rms:.2f} mm, "
                             f"max {max(errors) if errors else float('nan'):.2f} mm")
                for (ia, ib), e in zip(p.matches, p.marker_errors_mm):
                    lines.append(f"      target {ia}<->{ib}: error ({e[0]:+.2f}, {e[1]:+.2f}, "
                                 f"{e[2]:+.2f}) mm, |e| {e[3]:.2f} mm")
            else:
                lines.append(f"{head} overlap {p.overlap:.0%}, point-to-plane RMS "
                             f"{p.plane_rms_before * 1000:.2f} -> {p.plane_rms_after * 1000:.2f} mm, "
                             f"point RMS {p.rms_before * 1000:.2f} -> {p.rms_after * 1000:.2f} mm "
                             f"within {p.max_distance * 1000:.1f} mm, "
                             f"{p.iterations} iterations{'' if p.converged else ' (not converged)'}, "
                             f"graph error {p.graph_error[0]:.2f} mm {p.graph_error[1]:.4f} deg")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def report_path(source: str) -> str:
    """Where the JSON report of a scan file goes: ``<file>.registration.json`` beside it."""
    return f"{source}.registration.json"
