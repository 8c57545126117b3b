"""Receding-horizon control (MPC): the loop closed around a plant that may differ from the model.

:mod:`.options` holds the settings (no solver loaded); :mod:`.controller` the steppable controller
(``controller.step(measurement, t) -> controls``, the plant the user's own); :mod:`.loop` runs it on a
:class:`models.Plant`.  Names are imported
from their modules the first time they are used.
"""

from importlib import import_module

_EXPORTS = {
    **dict.fromkeys(("MPCOptions", "MPCError", "HORIZONS", "DEFAULT_GUIDANCE_STEP", "STEP_IPOPT", "RECEDING_WINDOW_FRACTION",
                     "ROWS_PER_STEP", "default_options", "receding_window"), "options"),
    **dict.fromkeys(("Controller", "StepControls", "Plan"), "controller"),
    **dict.fromkeys(("MPCResult", "run_mpc", "run_open_loop", "closed_loop_cost", "time_to_target", "bench_mpc", "summarise"), "loop"),
}

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
