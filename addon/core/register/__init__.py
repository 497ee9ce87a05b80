"""Station registration: marker spheres first, then point-to-plane ICP, then one pose graph.

Works on a :class:`~addon.core.scanset.ScanSet` whose stations arrive in the wrong places (two
PTS files, PTX/E57 stations exported unregistered with identity poses, or poses that are only
roughly right). All arrays are flat: points ``(n, 3) float64``, poses ``(4, 4) float64`` mapping
column vectors (``p_common = pose[:3, :3] @ p_local + pose[:3, 3]``), as in ``scanset``.

The chain, as a surveyor runs it in Cyclone or CloudCompare:

1. **Targets.** :func:`find_markers` finds sphere targets of a known radius in each station from
   their bright returns, groups them, fits each centre by Gauss-Newton on ``|p - c| - r`` with
   the centre on the far side of the cap from the scanner, rejects groups that are not sphere
   shaped, and gives each centre a covariance ``s^2 (J^T J)^-1``.
2. **Correspondence without labels.** :func:`match_markers` pairs two stations' centres by their
   mutual distances (distances survive any rigid motion): candidate pairs are nodes, two are
   compatible when their inter-marker distances agree, and the largest compatible set (a maximum
   clique, Bron & Kerbosch 1973) wins, so a missing or a spurious target only drops out.
3. **Rigid fit.** :func:`fit_rigid` solves weighted least squares in closed form (Horn 1987,
   Kabsch 1976, Umeyama 1991 without scale), with per-target residuals.
4. **Refinement.** :func:`icp_point_to_plane` (Chen & Medioni 1992) on the overlap, with
   trimming of the worst correspondences (Chetverikov et al. 2002) and Tukey biweights on the
   plane residuals, reporting RMS before and after and the pose change.
5. **More than two stations.** Every overlapping pair is registered, then one Gauss-Newton
   adjustment of all poses over the pairwise constraints (a pose graph, Lu & Milios 1997), so
   errors do not pile up along a chain.
6. **No targets.** With fewer than three matched targets, :func:`coarse_align` searches yaw and
   plan translation (terrestrial scanners are levelled by their compensator) by FFT correlation
   of plan occupancy images, then ICP takes over; the report says the start was a search.

Nearest neighbours and normals come from :mod:`addon.core.spatial_grid`; rotations from
:mod:`addon.core.rotation`.

The package, one concern a module (every public name is importable from
``addon.core.register``, as before the split):

* :mod:`.targets`: :class:`Markers`, :func:`find_markers`, :func:`fit_sphere`;
* :mod:`.matching`: :func:`match_markers`;
* :mod:`.rigid`: :func:`fit_rigid`, :func:`fit_level`, :func:`line_spread`;
* :mod:`.icp`: :class:`IcpResult`, :func:`icp_point_to_plane`;
* :mod:`.graph`: :func:`adjust_pose_graph`, :func:`coarse_align`;
* :mod:`.report`: :class:`StationReport`, :class:`PairReport`, :class:`RegistrationReport`,
  :func:`report_path`;
* :mod:`.driver`: :func:`register_stations`, ``METHODS``;
* :mod:`.poses`: :func:`make_pose`, :func:`invert_pose`, :func:`pose_difference`.
"""

from .driver import METHODS, register_stations
from .graph import adjust_pose_graph, coarse_align
from .icp import IcpResult, icp_point_to_plane
from .matching import match_markers
from .poses import invert_pose, make_pose, pose_difference
from .report import PairReport, RegistrationReport, StationReport, report_path
from .rigid import fit_level, fit_rigid, line_spread
from .targets import Markers, find_markers, fit_sphere

__all__ = ["METHODS", "IcpResult", "Markers", "PairReport", "RegistrationReport", "StationReport",
           "adjust_pose_graph", "coarse_align", "find_markers", "fit_level", "fit_rigid", "fit_sphere",
           "icp_point_to_plane", "invert_pose", "line_spread", "make_pose", "match_markers",
           "pose_difference", "register_stations", "report_path"]
