"""Receding-horizon control (MPC): the loop closed around a plant that may differ from the model.

:mod:`.options` holds the settings (no solver loaded); :mod:`.controller` the steppable controller
(``controller.step(measurement, t) -> controls``, the plant the user's own); :mod:`.loop` runs it on a
:class:`models.Plant`.  Names are imported
from their modules the first time they are used.
"""

from models.lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("MPCOptions", "MPCError", "HORIZONS", "DEFAULT_GUIDANCE_STEP", "STEP_IPOPT", "RECEDING_WINDOW_FRACTION",
                     "ROWS_PER_STEP", "REDUCED_STEP_TOL", "REDUCED_STEP_MEMORY", "default_options", "receding_window"), "options"),
    **dict.fromkeys(("Controller", "StepControls", "Plan"), "controller"),
    **dict.fromkeys(("MPCResult", "run_mpc", "run_open_loop", "closed_loop_cost", "time_to_target", "bench_mpc", "summarise"), "loop"),
}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
