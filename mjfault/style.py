"""The colours of a run's signals everywhere: recordings, run figures, sweep reports.

A leaf (no rerun, no matplotlib): the recorder, the plots and the report all read it.
"""

from __future__ import annotations

# Fixed colours (rerun's default is a hash of the entity path, so a truth and its estimate
# could share one): the truth dark, each observer its own (in the run's observer order),
# commanded and applied, clean and measured, thresholds and alarms distinct.
TRUTH = (25, 25, 25)
OBSERVER_COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75),
                    (227, 119, 194), (23, 190, 207), (188, 189, 34))
MEASURED = (23, 190, 207)
COMMANDED = (31, 119, 180)
APPLIED = (214, 39, 40)
THRESHOLD = (214, 39, 40)
ALARM = (214, 39, 40)
EPISODE = (127, 127, 127)
CONTROLLER = (148, 103, 189)


def observer_order(channels: dict) -> list[str]:
    """The run's observers in the order they first appear in its channels (group -> names, as
    in a recording's meta): the scenario's order, which gives each its colour."""
    keys = [*channels.get("state_est", []),
            *(k.partition("/")[0] for g in ("faults_est", "disturbances_est", "outputs_est", "residuals")
              for k in channels.get(g, []))]
    return list(dict.fromkeys(keys))


def observer_colour(observers: list[str], observer: str) -> tuple[int, int, int]:
    """An observer's colour everywhere (recordings, run figures, sweep reports)."""
    return OBSERVER_COLOURS[observers.index(observer) % len(OBSERVER_COLOURS)]


# the colours' names, for the titles that say which line is which (the viewer's legend would sit
# on the data)
_NAMES = {TRUTH: "black", MEASURED: "cyan", COMMANDED: "blue", APPLIED: "red", EPISODE: "grey",
          **dict(zip(OBSERVER_COLOURS, ("blue", "orange", "green", "purple", "brown", "pink", "cyan", "olive")))}


def colour_name(colour: tuple[int, int, int]) -> str:
    """A fixed colour's name ("blue"), as a title says it."""
    return _NAMES.get(tuple(colour), "rgb({}, {}, {})".format(*colour))


# an overlay's runs: the first in full colour, each next one lighter (mixed towards white);
# beyond four the shades are too close to tell apart
MAX_OVERLAY_RUNS = 4


def run_mix(run: int, runs: int) -> float:
    """How far the ``run``-th of ``runs`` overlaid runs mixes its colours towards white."""
    return 0.7 * run / max(runs - 1, 1)


def run_shade(colour: tuple[int, int, int], run: int, runs: int) -> tuple[int, int, int]:
    """``colour`` as the ``run``-th of ``runs`` overlaid runs draws it (black, the truth, goes
    to grey)."""
    mix = run_mix(run, runs)
    return tuple(int(round(c + (255 - c) * mix)) for c in colour)
