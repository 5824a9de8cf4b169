"""What the page's plotly.js needs from us: a purge waits for the draw it would cut short.

viser's client draws a plot with ``Plotly.react(div, ...)`` in a React effect and calls
``Plotly.purge(div)`` when the component unmounts, without waiting for the promise the draw
returned. plotly.js ends every full draw in a promise callback (a microtask) that reads
``div._fullLayout._redrawFromAutoMarginCount``; ``purge`` deletes ``div._fullLayout``. A plot
whose component is mounted, drawn and unmounted again within one task of the page therefore
throws ``TypeError: Cannot read properties of undefined (reading
'_redrawFromAutoMarginCount')`` as an unhandled rejection (plotly/plotly.js#5159 is the same
race outside React).

On every page load viser's dock does exactly that: the page renders the control panel floating,
mounts its contents (our Pareto front plot among them), and then, in the same task, docks the
panel on the left, which re-mounts the panel's contents in their new place (docs/reliability.md,
F17, has the measurement). A panel filled before it was docked was moved the same way. The
dashboard docks its own panel before filling it; the main panel cannot be docked before the
page's first render, and a user dragging a panel to another dock re-mounts it too.

:data:`DRAW_GUARD_JS`, run once in the page before any plot draws, makes the purge wait: it
records the promise of each div's latest ``Plotly.react`` / ``Plotly.newPlot`` and, when a
purge comes while that draw is pending, purges once the draw has finished. Nothing is
swallowed: a draw that fails for any other reason still surfaces as an unhandled rejection.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import viser

DRAW_GUARD_JS = r"""
(() => {
  const install = (P) => {
    if (!P || P.__uuvDrawGuard) return;
    P.__uuvDrawGuard = true;
    const pending = new WeakMap();  // plot div -> its latest draw, settled
    for (const name of ["newPlot", "react"]) {
      const draw = P[name];
      if (typeof draw !== "function") continue;
      P[name] = function (gd, ...rest) {
        const result = draw.call(this, gd, ...rest);
        if (gd && result && typeof result.then === "function") {
          // finally: a rejection still reaches the page as unhandled (from `done`).
          const done = result.finally(() => {
            if (pending.get(gd) === done) pending.delete(gd);
          });
          pending.set(gd, done);
        }
        return result;
      };
    }
    const purge = P.purge;
    P.purge = function (gd, ...rest) {
      const done = gd && pending.get(gd);
      if (!done) return purge.call(this, gd, ...rest);
      done.then(() => purge.call(P, gd, ...rest),
                (err) => { purge.call(P, gd, ...rest); throw err; });
      return gd;
    };
  };
  if (window.Plotly) {
    install(window.Plotly);
  } else {  // plotly.js not evaluated yet: patch it as it arrives (keeping any prior setter)
    const prior = Object.getOwnPropertyDescriptor(window, "Plotly");
    let plotly;
    Object.defineProperty(window, "Plotly", {
      configurable: true, enumerable: true,
      get() { return prior && prior.get ? prior.get() : plotly; },
      set(value) {
        if (prior && prior.set) prior.set(value);
        plotly = value;
        install(prior && prior.get ? prior.get() : value);
      },
    });
  }
})();
"""
"""The guard, as a script for the page (idempotent: a second run changes nothing)."""


def install(server: viser.ViserServer) -> None:
    """Run :data:`DRAW_GUARD_JS` in every page of ``server``, now and on each page (re)load.

    Call before the first plot is added. The one other place that relies on viser's internals
    besides :func:`uuv_dash.dashboard.stream.send`: viser runs plotly.js in the page with the
    same message (``RunJavascriptMessage``, kept in the state replayed to every new client, in
    order), and has no public call for a script of our own.
    """
    from viser import _messages

    server.gui._websock_interface.queue_message(
        _messages.RunJavascriptMessage(source=DRAW_GUARD_JS))
