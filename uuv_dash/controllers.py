"""The outer-controller interface and the one registry every caller reads.

An outer controller turns the measured pose into a velocity command once per control period
T = ``mpc.sample_time``; the adaptive SMC then tracks that command at every inner step. A
force-level controller (the PID) has no outer loop: it runs inside the period kernel itself.

Adding a controller is one module with a class that satisfies :class:`OuterController` and one
:func:`register` call. The config's ``controller`` choices, the simulator, the CLI's
``--controller``, reproduce, the dashboard and the benchmarks all read :data:`CONTROLLERS`.

Controllers outside the package (a test's, a user's) are registered by importing their
module, named in the environment variable ``UUV_DASH_PLUGINS`` (comma-separated module names,
importable from ``sys.path``) or in the ``uuv_dash.plugins`` entry-point group of an installed
distribution. The plugins load on the first read of the registry, so a subprocess such as
``UUV_DASH_PLUGINS=my_ctl python -m uuv_dash run spiral --controller my-ctl`` sees them.

The registry itself is ``uuv_dash.registry`` (the bottom of the module graph, importing
nothing); this module re-exports its names, so a plugin needs only ``uuv_dash.controllers``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from uuv_dash.registry import (
    CONTROLLER_NAMES,
    CONTROLLERS,
    ENTRY_POINT_GROUP,
    PLUGINS_ENV,
    ControllerSpec,
    PluginError,
    Registry,
    load_plugins,
    make_controller,
    register,
    unregister,
)

if TYPE_CHECKING:
    from uuv_dash.config import RunConfig
    from uuv_dash.reference import Reference

__all__ = ["CONTROLLERS", "CONTROLLER_NAMES", "ENTRY_POINT_GROUP", "PLUGINS_ENV", "Array",
           "ControllerSpec", "OuterController", "OuterResult", "PluginError", "Registry",
           "load_plugins", "make_controller", "register", "unregister"]

Array = np.ndarray


class OuterResult(NamedTuple):
    """One outer-controller step. Velocities in m/s and rad/s, order (u, v, w, r).

    Every outer controller returns this type; the fields a controller has no use for keep
    their defaults (backstepping has no plan, no prediction and no limits). A named tuple
    rather than a frozen dataclass: as immutable, and built in a quarter of the time, a
    measurable share of an MPC step at the solver's own speed.
    """

    nu_cmd: Array
    """(4,) absolute command for this period."""
    dnu: Array | None = None
    """(4,) increment applied (MPC)."""
    plan_dnu: Array | None = None
    """(Nc, 4) planned increments, row 0 = dnu (MPC)."""
    predicted_eta: Array | None = None
    """(Np + 1, 4) predicted earth-frame pose; row 0 is the current pose (MPC)."""
    active_nu: Array | None = None
    """(Nc, 4) bool: the absolute (ramp) bound of horizon step k is active (MPC)."""
    active_dnu: Array | None = None
    """(Nc, 4) bool: the increment bound is active (MPC)."""
    status: str = "ok"
    """"ok" or "solved" on success; the MPC's "fallback-shift" or "fallback-hold"."""
    solver_status: str = ""
    """The solver's own status name (MPC: PIQP's, or "non-finite-data", ...)."""
    iterations: int = 0
    solve_time_s: float = 0.0
    """The solver's own time (PIQP's info.solve_time); the whole law's for a closed form."""
    step_time_s: float = 0.0
    """Wall time of the whole step."""
    activity: Array | None = None
    """(8, Nc) int8 constraint activity of the whole plan (``uuv_dash.activity``): rows the
    velocity limits of u, v, w, r, then their rate limits; -1 at lower, 0 free, +1 at upper
    (MPC)."""


class OuterController(Protocol):
    """A velocity planner. One simulation owns one instance and calls it from one thread."""

    def configure(self, cfg: RunConfig) -> None:
        """Adopt a changed config between two steps, keeping the controller's own state
        (``changes.classify`` says which changes reach a running controller this way)."""

    def reset(self) -> None:
        """Forget the state of the run so far (a new run from t = 0)."""

    def step(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> OuterResult:
        """The command for the period starting at ``t`` (s), from the measured pose ``eta``
        (4,) and the previous period's command ``nu_prev`` (4,)."""
