r"""Route scan: RCF damage per 40 m segment and rail for every vehicle of the train.

The product's first decision tool (decision-support layer: it imports :mod:`physics` and the
surrogate core, never the CLI or the app). :func:`scan_route` is a pure function, no file I/O:

1. **LTS.** The whole train runs over the route with its driver
   (:class:`physics.longitudinal.LongitudinalSimulator`; by default the speed-limit driver:
   a route scan has no scenario). The route is padded with level tangent track where it ends
   (:func:`pad_route`): the head starts ``run_in_m`` (default one train length and 50 m) before
   the first scanned chainage and the run stops when the rear vehicle has left the last one,
   so every vehicle passes every segment at running speed. Each vehicle's position, speed,
   coupler forces and the notch are recorded every ``record_interval_s`` from the simulator's
   state.
2. **Conditions on the segment grid.** Segments of ``segment_m`` aligned to multiples of it
   (the first and last may be shorter); ``samples_per_segment`` sample points per segment
   (midpoints of equal parts) plus a few beyond each end. For each vehicle and sample point:
   the vehicle's speed, notch and FLong = Fc_rear − Fc_front (the paper's Eq. 3) when its
   centre passes the point (linear in the recorded positions; the notch of the recording
   interval), and the track's curvature, cant and friction there (DESIGN.md condition
   columns).
3. **Vehicle-damage models**, one per vehicle type (:class:`VehicleDamageModel`, chosen by
   ``ScanSettings.vehicle_models``): :class:`SurrogateDamageModel` gives each locomotive Tγ per
   wheel from the surrogate at its own conditions (a trailing locomotive has its own coupler
   force), the index d_vw = rcf_damage(Tγ) per wheel pass, and each wheel's distance-weighted
   mean along the segment at its own chainage (:func:`physics.damage.segment_means_by_wheel`,
   the definition of :func:`physics.damage.rcf_per_segment`); :class:`LocomotiveFractionDamageModel`
   gives a wagon wheel 0.9 × the reference locomotive's mean index on that rail (the paper's
   section 6), until a wagon model exists.
4. **Accounting** per segment and rail (:func:`physics.damage.rail_damage_accounting`, the
   conventions in :mod:`physics.damage`): damage per train pass Σ_v Σ_w d_vw, per MGT, RCF per
   100 MGT, severity, MGT (and dates, with a traffic) to light, medium and heavy from an
   initial Miner damage; then a grinding plan (:func:`grinding_plan`).

Chainage and rails of the outputs are those of the route file (``left`` = left rail facing
increasing chainage), also for ``direction = "reverse"`` (the train runs from the far end on
:func:`physics.track.reverse_route`; its results are mapped back), so scans of both directions
and the data store line up segment by segment.

:func:`scan_to_dir` and :func:`scan_network` add the file edges (model loading, outputs written
to a temporary folder next to the target and renamed at the end).

References
----------
Ahmad et al. (2023), VSD, doi:10.1080/00423114.2023.2237620, sections 2, 3 and 6.
"""

from surrogate.scan.calibration import DamageCalibration, apply_calibration
from surrogate.scan.engine import (
    ScanResult,
    initial_damage_on_grid,
    pad_route,
    scan_route,
    segment_edges,
)
from surrogate.scan.plan import grinding_plan, merge_stretches
from surrogate.scan.report import load_initial_damage, plot_rcf_along_route, write_outputs
from surrogate.scan.run import scan_file, scan_network, scan_to_dir
from surrogate.scan.settings import (
    PLAN_COLUMNS,
    RAILS,
    SCAN_FORMAT,
    SEGMENT_COLUMN_DOCS,
    SEGMENT_COLUMNS,
    GrindingSettings,
    ScanSettings,
)
from surrogate.scan.vehicles import (
    LocomotiveFractionDamageModel,
    SurrogateDamageModel,
    VehicleBatch,
    VehicleDamageModel,
    WheelDamage,
)

__all__ = ["SCAN_FORMAT", "RAILS", "SEGMENT_COLUMNS", "SEGMENT_COLUMN_DOCS", "PLAN_COLUMNS",
           "GrindingSettings", "ScanSettings", "VehicleBatch", "WheelDamage",
           "VehicleDamageModel", "SurrogateDamageModel", "LocomotiveFractionDamageModel",
           "ScanResult", "scan_route", "segment_edges", "pad_route", "initial_damage_on_grid",
           "grinding_plan", "merge_stretches", "load_initial_damage", "plot_rcf_along_route",
           "write_outputs", "scan_file", "scan_to_dir", "scan_network", "DamageCalibration",
           "apply_calibration"]
