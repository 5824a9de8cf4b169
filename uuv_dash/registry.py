"""The one registry of controllers: name -> :class:`ControllerSpec`, and the plugins.

The config's ``controller`` choices, the simulator, the CLI's ``--controller``, reproduce, the
dashboard and the benchmarks all read :data:`CONTROLLERS` (or its live view of the names,
:data:`CONTROLLER_NAMES`). ``uuv_dash.controllers`` re-exports everything here beside the
``OuterController`` protocol a controller satisfies.

Controllers outside the package (a test's, a user's) are registered by importing their
module, named in the environment variable ``UUV_DASH_PLUGINS`` (comma-separated module names,
importable from ``sys.path``) or in the ``uuv_dash.plugins`` entry-point group of an installed
distribution. The plugins load on the first read of the registry, so a subprocess such as
``UUV_DASH_PLUGINS=my_ctl python -m uuv_dash run spiral --controller my-ctl`` sees them.

This module imports nothing of the package, not even for type hints, so that it sits at the
bottom of the module graph and ``config`` can read its names: the built-in controllers are
named by ``"module:attribute"`` factories, imported on first use.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Literal, overload

PLUGINS_ENV = "UUV_DASH_PLUGINS"
ENTRY_POINT_GROUP = "uuv_dash.plugins"


class PluginError(ImportError):
    """A plugin module named by ``UUV_DASH_PLUGINS`` or an entry point cannot be imported."""


Factory = Callable[[Any], Any]
"""Builds an outer controller (``controllers.OuterController``) from a whole ``RunConfig``."""


@dataclass(frozen=True)
class ControllerSpec:
    """One registry entry."""

    name: str
    factory: Factory | str | None
    """Builds the outer controller from a whole config, or ``"module:attribute"`` naming such
    a callable (imported on first use); None for a force-level controller (``inner="pid"``)."""
    inner: Literal["smc", "pid"] = "smc"
    """The loop at the inner step: the adaptive SMC tracking the outer command, or the
    force-level PID of the period kernel (which then has no outer controller)."""
    sections: tuple[str, ...] = ()
    """The config sections the controller reads (documentation, the dashboard's panels)."""
    help: str = ""

    @property
    def has_velocity_command(self) -> bool:
        """True if the controller issues a velocity command (which the limits apply to)."""
        return self.inner == "smc"

    def make(self, cfg: Any) -> Any:
        """A new outer controller for ``cfg`` (None for a force-level controller)."""
        factory = self.factory
        if factory is None:
            return None
        if isinstance(factory, str):
            module, _, attr = factory.partition(":")
            obj: Any = importlib.import_module(module)
            for part in attr.split("."):
                obj = getattr(obj, part)
            factory = obj
        return factory(cfg)  # type: ignore[operator]


class Registry(Mapping[str, ControllerSpec]):
    """Controller name -> :class:`ControllerSpec`, in registration order. Reading it loads the
    plugins once (module docstring)."""

    def __init__(self) -> None:
        self._specs: dict[str, ControllerSpec] = {}
        self._plugins_loaded = False

    def _entries(self) -> dict[str, ControllerSpec]:
        if not self._plugins_loaded:
            self._plugins_loaded = True  # first: a plugin's own reads must not recurse
            load_plugins()
        return self._specs

    def __getitem__(self, name: str) -> ControllerSpec:
        return self._entries()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._entries()))

    def __len__(self) -> int:
        return len(self._entries())

    def __contains__(self, name: object) -> bool:
        return name in self._entries()

    def add(self, spec: ControllerSpec) -> None:
        self._specs[spec.name] = spec

    def remove(self, name: str) -> None:
        self._specs.pop(name, None)


class Names(Sequence[str]):
    """A live, read-only view of the registered names, usable wherever a tuple of choices is
    (``in``, iteration, ``len``, indexing): the config's choices, argparse's, a dropdown's."""

    def __init__(self, registry: Registry) -> None:
        self._registry = registry

    @overload
    def __getitem__(self, i: int) -> str: ...

    @overload
    def __getitem__(self, i: slice) -> Sequence[str]: ...

    def __getitem__(self, i: int | slice) -> str | Sequence[str]:
        return tuple(self._registry)[i]

    def __len__(self) -> int:
        return len(self._registry)

    def __contains__(self, name: object) -> bool:
        return name in self._registry

    def __iter__(self) -> Iterator[str]:
        return iter(self._registry)

    def __repr__(self) -> str:
        return repr(tuple(self))


CONTROLLERS = Registry()
"""Every selectable controller, name -> :class:`ControllerSpec`."""
CONTROLLER_NAMES = Names(CONTROLLERS)
"""The registered names, live: the config's ``controller`` choices, argparse's, a dropdown's."""


def register(name: str, factory: Factory | str | None, *, inner: Literal["smc", "pid"] = "smc",
             sections: Sequence[str] = (), help: str = "") -> ControllerSpec:
    """Add (or replace) controller ``name``; returns its entry. ``factory(cfg)`` builds the
    outer controller from a whole :class:`~uuv_dash.config.RunConfig`."""
    if not name or not isinstance(name, str) or not name.isprintable():
        raise ValueError(f"controller name must be a printable, non-empty string: {name!r}")
    if factory is None and inner != "pid":
        raise ValueError(f"controller {name!r}: only a force-level (inner='pid') controller "
                         "has no outer factory")
    spec = ControllerSpec(name, factory, inner, tuple(sections), help)
    CONTROLLERS.add(spec)
    return spec


def unregister(name: str) -> None:
    """Remove controller ``name`` (tests that register one clean up with this)."""
    CONTROLLERS.remove(name)


def make_controller(name: str, cfg: Any) -> Any:
    """The outer controller ``name`` for ``cfg`` (None for a force-level one)."""
    try:
        spec = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})"
                         ) from None
    return spec.make(cfg)


def load_plugins() -> list[str]:
    """Import the plugin modules of ``UUV_DASH_PLUGINS`` and of the ``uuv_dash.plugins`` entry
    points (each registers its controllers on import); returns the names imported. Called by
    the first read of :data:`CONTROLLERS`; calling it again is harmless."""
    names = [m.strip() for m in os.environ.get(PLUGINS_ENV, "").split(",") if m.strip()]
    for module in names:
        try:
            importlib.import_module(module)
        except ImportError as err:
            raise PluginError(f"{PLUGINS_ENV}: cannot import plugin module {module!r}: {err}"
                              ) from err
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except ImportError as err:
            raise PluginError(f"entry point {ep.value!r} ({ENTRY_POINT_GROUP}): {err}") from err
        names.append(ep.value)
    return names


register("mpc-smc", "uuv_dash.mpc:KinematicMpc.from_config", sections=("mpc", "limits", "smc"),
         help="kinematic MPC on velocity increments (eqs. 8-19) + adaptive SMC")
register("backstepping", "uuv_dash.baselines:Backstepping.from_config",
         sections=("backstepping", "smc"), help="kinematic backstepping + adaptive SMC")
register("pid", None, inner="pid", sections=("pid",), help="force-level PID on the pose error")
