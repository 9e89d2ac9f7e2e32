"""The public Python API: load a scenario, run it, read, write and plot its result.

>>> import mjfault
>>> scenario = mjfault.load("hydraulic-slider-combined", ftc="none", metrics={"band": 0.2})
>>> run = mjfault.run(scenario, plant="nominal", seed=3, tracking=True)
>>> run.metrics["faults"]["smo/fa"]["nrmse"], run.metrics["tracking"]["eta_percent"]
>>> run.t, run.state, run.faults_est["smo/fa"]          # the arrays (SimResult's fields)
>>> run.write("runs/")                                  # .rrd, .npz, .json, as ``mjfault run``
>>> run.figures()["faults"].savefig("faults.png")       # matplotlib Figures

Overrides are the dotted TOML paths of ``--set`` (``faults.0.start``), given as keywords
(``duration=5.0``) or as a mapping, nested (``{"metrics": {"window": [1, 5]}}``, list indices as
integer or digit keys) or dotted (``{"faults.0.start": 3.0}``). A nested mapping is merged into the
table at its path key by key (``mismatch={"mass": 1.2}`` keeps the other knobs);
``mjfault.replace({...})`` replaces the table whole, and a list replaces the list. Every
override goes through the file's own validation, whatever the entry point: a
:class:`Scenario` is read-only, and :meth:`Scenario.override` returns a new, validated one.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

from mjfault.config import load_scenario, scenario_names
from mjfault.errors import ConfigError
from mjfault.kinds import PLANT_KINDS
from mjfault.sim.result import SimResult

__all__ = ["Scenario", "Run", "load", "replace", "run", "scenario_names"]


class replace(dict):  # noqa: N801 - used like a function: mjfault.replace({...})
    """An override value that replaces the table at its path whole (``--set key={...}``),
    where a plain nested mapping is merged into it key by key."""


def _flatten(mapping: Mapping, prefix: str, out: dict, where: str) -> None:
    """Dotted path -> value of a nested override mapping (tables merged key by key)."""
    for key, value in mapping.items():
        if isinstance(key, bool) or not isinstance(key, (str, int)):
            raise ConfigError(f"{where}: override key {key!r}; allowed: a key name, a dotted path "
                              "of keys or a list index")
        path = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping) and value and not isinstance(value, replace):
            _flatten(value, path, out, where)
        else:
            out[path] = _plain(value)


def _plain(value: Any) -> Any:
    """A Python value as TOML would give it (tuples as lists, mappings as dicts), so the
    validation sees what it would see in a file."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _frozen(value: Any) -> Any:
    """A read-only view of a validated scenario value: tables as mapping proxies, arrays as
    tuples, so an edit fails instead of skipping the validation."""
    if isinstance(value, dict):
        return MappingProxyType({k: _frozen(v) for k, v in value.items()})
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    return value


def _check_deeply(resolved: dict) -> None:
    """What a run would refuse, refused when the scenario is loaded: every fault, observer and
    the controller is built on each plant kind (``check_only``: a mismatch knob a kind lacks is
    the other kind's), nothing run."""
    from mjfault.kinds import PLANT_KINDS
    from mjfault.sim.runner import Session

    for kind in PLANT_KINDS:
        Session(resolved, kind, check_only=True)


class Scenario(Mapping):
    """A validated scenario (read-only). Build it with :func:`load`; change it with
    :meth:`override`, which validates again from the file. ``scenario[key]`` reads the resolved
    value (defaults filled in); :meth:`to_dict` gives a plain copy."""

    def __init__(self, source: str, overrides: Mapping[str, Any] | None = None, *, deep: bool = True):
        self.source = str(source)
        self.overrides: dict[str, Any] = dict(overrides or {})
        self._resolved = load_scenario(self.source, values=self.overrides)
        if deep:
            _check_deeply(self._resolved)
        self._view = _frozen({k: v for k, v in self._resolved.items() if not k.startswith("_")})

    @property
    def name(self) -> str:
        return self._resolved["name"]

    @property
    def clipped(self) -> tuple[str, ...]:
        """What a duration shorter than the file's clipped: one line per metrics window or tracking
        period changed or dropped (empty when nothing was)."""
        return tuple(self._resolved.get("_clipped", ()))

    def override(self, overrides: Mapping[str, Any] | None = None, /, **keys: Any) -> "Scenario":
        """A new scenario: this one's overrides, then these (same rules as :func:`load`)."""
        return self._with(_overrides(overrides, keys, self.source), deep=True)

    def variant(self, overrides: Mapping[str, Any]) -> "Scenario":
        """:meth:`override` for a caller that builds the run's Session at once, which checks it
        on its own plant kind: the keys are validated, the sessions of every kind are not built
        (an env's episode would otherwise build three sessions instead of one)."""
        return self._with(_overrides(overrides, {}, self.source), deep=False)

    def _with(self, overrides: dict, deep: bool) -> "Scenario":
        return Scenario(self.source, {**self.overrides, **overrides}, deep=deep)

    def to_dict(self) -> dict:
        """A plain, independent copy of the resolved scenario (editing it changes nothing here)."""
        return copy.deepcopy({k: v for k, v in self._resolved.items() if not k.startswith("_")})

    def resolved(self) -> dict:
        """The validated dict the runner takes (do not edit: use :meth:`override`)."""
        return self._resolved

    def __getitem__(self, key: str) -> Any:
        return self._view[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._view)

    def __len__(self) -> int:
        return len(self._view)

    def __repr__(self) -> str:
        extra = f", overrides={self.overrides!r}" if self.overrides else ""
        return f"Scenario({self.source!r}{extra})"


def _overrides(mapping: Mapping | None, keys: Mapping, where: str) -> dict:
    if mapping is not None and not isinstance(mapping, Mapping):
        raise ConfigError(f"{where}: overrides = {mapping!r}; allowed: a mapping of keys (or dotted "
                          "paths) to values")
    out: dict[str, Any] = {}
    _flatten(mapping or {}, "", out, where)
    _flatten(keys, "", out, where)
    return out


def load(scenario: str | os.PathLike, overrides: Mapping[str, Any] | None = None, /,
         **keys: Any) -> Scenario:
    """A shipped scenario by name (``mjfault.scenario_names()``) or a TOML file by path, with
    overrides (module docstring), validated like the file."""
    if isinstance(scenario, Scenario):
        return scenario.override(overrides, **keys)
    source = os.fspath(scenario)
    return Scenario(source, _overrides(overrides, keys, Path(source).name))


def _source(scenario) -> str | os.PathLike:
    if isinstance(scenario, (str, os.PathLike)):
        return scenario
    raise ConfigError(f"scenario = {type(scenario).__name__}; allowed: a Scenario (mjfault.load), "
                      "a scenario name or a TOML path")


def run(scenario: Scenario | str | os.PathLike, plant: str = "mujoco", seed: int | None = None, *,
        tracking: bool = False, progress=None) -> "Run":
    """Run a scenario on one plant kind (``"mujoco"`` or ``"nominal"``) with a seed (default
    the scenario's). ``tracking``: also rerun the other FTC modes of ``metrics.tracking`` and
    put their table in ``metrics["tracking"]``, as ``mjfault run`` does. A run that diverges
    returns what it simulated, with ``run.error`` and ``run.status`` saying why (no exception).
    ``progress(label, k, n)`` follows the run (and the tracking reruns)."""
    from mjfault.pipeline import run_and_write

    if not isinstance(scenario, Scenario):
        scenario = load(_source(scenario))
    resolved = scenario.resolved()
    if plant not in PLANT_KINDS:
        raise ConfigError(f"plant = {plant!r}; allowed: {', '.join(PLANT_KINDS)}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ConfigError(f"seed = {seed!r}; allowed: an integer 0..2**63-1")
    result, doc, _, error = run_and_write(resolved, plant, Path("."), seed, record=False,
                                          progress=progress, tracking=tracking)
    return Run(scenario, result, doc, error)


class Run:
    """A finished (or diverged) run: ``result`` (:class:`~mjfault.sim.result.SimResult`, whose
    fields are also this object's: ``run.t``, ``run.state``, ``run.faults_est``, ...),
    ``metrics`` (the document ``mjfault run`` writes as JSON: identification, versions, designs,
    every metric, and ``tracking`` when asked), ``error`` (the SimulationDiverged that stopped
    it, or None)."""

    def __init__(self, scenario: Scenario | None, result: SimResult, metrics: dict,
                 error: Exception | None = None):
        self.scenario, self.result, self.metrics, self.error = scenario, result, metrics, error

    def __getattr__(self, name: str):
        if name.startswith("__") or name in ("scenario", "result", "metrics", "error"):
            raise AttributeError(name)
        return getattr(self.result, name)

    def __repr__(self) -> str:
        r = self.result
        return f"Run({r.scenario!r}, plant={r.plant!r}, seed={r.seed}, n={r.n}, status={r.status!r})"

    @property
    def ok(self) -> bool:
        return self.error is None

    # -- tables --------------------------------------------------------------------------------
    def to_arrow(self):
        """Every signal as one tidy pyarrow Table (:func:`mjfault.tidy.tidy_table`)."""
        from mjfault.tidy import tidy_table

        return tidy_table(self.result)

    def to_pandas(self):
        """:meth:`to_arrow` as a pandas DataFrame (needs pandas: ``pip install 'mjfault[pandas]'``)."""
        try:
            import pandas  # noqa: F401
        except ImportError:
            raise ImportError("Run.to_pandas needs pandas: pip install 'mjfault[pandas]' "
                              "(Run.to_arrow gives the same table without it)") from None
        return self.to_arrow().to_pandas()

    # -- files ---------------------------------------------------------------------------------
    def write(self, out_dir: str | os.PathLike, stem: str | None = None) -> dict[str, Path]:
        """``<stem>.rrd``, ``.npz`` and ``.json`` into ``out_dir`` as one set, as ``mjfault run``
        writes them (default stem ``<scenario>.<plant>``, ``.seed<N>`` for another seed than the
        scenario's). Returns ``{"rrd": path, "npz": path, "json": path}``."""
        from mjfault.pipeline import output_stem
        from mjfault.record import write_run

        if stem is None:
            own = None if self.scenario is None else self.scenario["seed"]
            stem = output_stem(self.result.scenario, self.result.plant,
                               None if self.result.seed == own else self.result.seed)
        return write_run(self.result, self.metrics, out_dir, stem)

    def write_rrd(self, path: str | os.PathLike) -> Path:
        from mjfault.record import write_rrd

        return write_rrd(self.result, path)

    def write_npz(self, path: str | os.PathLike) -> Path:
        from mjfault.record import write_npz

        return write_npz(self.result, path)

    def write_json(self, path: str | os.PathLike) -> Path:
        from mjfault.record import write_json

        return write_json(self.metrics, path)

    # -- figures -------------------------------------------------------------------------------
    def figures(self) -> dict:
        """The run's matplotlib Figures by name (``faults``, ``states``, ``residuals``,
        ``control``, ``path``: those the run has), as ``mjfault plot`` draws them."""
        from mjfault.plotting import figures

        return figures(self.result)

