"""The guidance-by-repulsion model: kernels, symbolic dynamics, schedules, simulation and analysis.

Importing the package loads nothing heavy: each name below is imported from its module the first
time it is used (so that checking a problem file, or printing ``gbr --help``, does not load casadi).
"""

from .lazy import lazy_exports

# Each public name and the module that defines it.
_EXPORTS = {
    **dict.fromkeys(("HerdingModel", "StateLayout", "StartConflict", "start_conflict", "MIN_START_DISTANCE"), "herding"),
    **dict.fromkeys(("KernelSet", "KERNEL_SETS", "KO_ZUAZUA_2020", "ESCOBEDO_2016", "kernel_set"), "kernels"),
    **dict.fromkeys(("Schedule", "Segment", "ConstantSchedule", "OffBangOffSchedule", "PiecewiseSchedule", "FeedbackSchedule"), "schedules"),
    **dict.fromkeys(("FeedbackLaw", "HerdingFeedback", "herd_radius", "run_to_arrival"), "feedback"),
    **dict.fromkeys(("simulate", "simulate_intervals", "advance", "Simulator", "SimulationError"), "simulation"),
    **dict.fromkeys(("analyze", "pursuit_radius", "stability_bound", "circumvention_radius", "circumvention_orbit", "CircumventionOrbit",
                     "pursuit_velocity"), "analysis"),
    **dict.fromkeys(("Plant", "PlantRun", "scaled_kernels"), "plant"),
    **dict.fromkeys(("Trajectory", "csv_header", "write_trajectory_csv", "read_trajectory_csv", "miss", "final_error"), "trajectory"),
}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
