"""The guidance-by-repulsion model: kernels, symbolic dynamics, schedules, simulation and analysis."""

from .herding import MIN_START_DISTANCE, HerdingModel, StartConflict, StateLayout, start_conflict
from .kernels import ESCOBEDO_2016, KERNEL_SETS, KO_ZUAZUA_2020, KernelSet, kernel_set
from .schedules import ConstantSchedule, FeedbackSchedule, OffBangOffSchedule, PiecewiseSchedule, Schedule, Segment
from .feedback import FeedbackLaw, HerdingFeedback, herd_radius
from .simulation import SimulationError, Simulator, advance, simulate, simulate_intervals
from .analysis import CircumventionOrbit, analyze, circumvention_orbit, circumvention_radius, pursuit_radius, pursuit_velocity, stability_bound
from .plant import Plant, PlantRun, scaled_kernels
from .trajectory import Trajectory, csv_header, final_error, miss, read_trajectory_csv, write_trajectory_csv

__all__ = [
    "HerdingModel", "StateLayout", "StartConflict", "start_conflict", "MIN_START_DISTANCE", "KernelSet", "KERNEL_SETS", "KO_ZUAZUA_2020", "ESCOBEDO_2016", "kernel_set",
    "Schedule", "Segment", "ConstantSchedule", "OffBangOffSchedule", "PiecewiseSchedule", "FeedbackSchedule",
    "FeedbackLaw", "HerdingFeedback", "herd_radius",
    "simulate", "simulate_intervals", "advance", "Simulator", "SimulationError",
    "analyze", "pursuit_radius", "stability_bound", "circumvention_radius", "circumvention_orbit", "CircumventionOrbit", "pursuit_velocity",
    "Plant", "PlantRun", "scaled_kernels",
    "Trajectory", "csv_header", "write_trajectory_csv", "read_trajectory_csv", "miss", "final_error",
]
