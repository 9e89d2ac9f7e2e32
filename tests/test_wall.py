"""The wall between the true plant and what observers and controllers know (issue 27).

Observers, syntheses, controllers and the design models see the papers' design models and the
measurements, never the true plant: read from their sources (every import, at module level or
inside a function, followed through the package), no path leads from those rooms to
``mjfault.plants`` or to mujoco; and at run time nothing a Session hands an observer or a
controller reaches a plant object, an ``MjModel`` or an ``MjData`` (:mod:`mjfault.sim.wall`).
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest

import mjfault
from mjfault.config import load_scenario, scenario_names
from mjfault.errors import ConfigError
from mjfault.sim.runner import Session
from mjfault.sim.wall import check_wall, reaching

PACKAGE = Path(mjfault.__file__).resolve().parent
ROOMS = ("observers", "synthesis", "control", "design_models")
FORBIDDEN = ("mjfault.plants", "mujoco")


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(root: Path, path: Path) -> set[str]:
    """Every module ``path`` imports, anywhere in it: absolute names, relative ones resolved,
    ``from X import Y`` as X.Y where Y is a module, literal ``importlib.import_module`` calls."""
    name = _module_name(root, path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            found.add(module)
            found |= {f"{module}.{a.name}" for a in node.names}
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            found.add(node.args[0].value)
    return found


def _graph(root: Path) -> dict[str, set[str]]:
    """module -> the modules it imports: the package's own that exist, and outside names by their
    top level; importing a.b.c also runs a and a.b (their __init__)."""
    modules = {_module_name(root, p): p for p in root.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        edges = set()
        for imported in _imports(root, path):
            if imported.split(".")[0] != root.name:
                edges.add(imported.split(".")[0])
                continue
            parts = imported.split(".")
            for i in range(1, len(parts) + 1):
                if ".".join(parts[:i]) in modules:
                    edges.add(".".join(parts[:i]))
        graph[name] = edges - {name}
    return graph


def wall_breaches(root: Path = PACKAGE) -> list[str]:
    """One line per module of the rooms from which an import path reaches a true plant or
    mujoco: the path, arrow by arrow."""
    graph = _graph(root)
    out = []
    for start in sorted(m for m in graph if m.split(".")[1:2] and m.split(".")[1] in ROOMS):
        seen, queue = {start: None}, [start]
        while queue:
            here = queue.pop(0)
            if any(here == f or here.startswith(f + ".") for f in FORBIDDEN):
                path = [here]
                while seen[path[-1]] is not None:
                    path.append(seen[path[-1]])
                out.append(" -> ".join(reversed(path)))
                break
            for nxt in sorted(graph.get(here, ())):
                if nxt not in seen:
                    seen[nxt] = here
                    queue.append(nxt)
    return out


def test_no_import_path_leads_from_the_design_side_to_a_true_plant_or_mujoco():
    graph = _graph(PACKAGE)
    rooms = [m for m in graph if m.split(".")[1:2] and m.split(".")[1] in ROOMS]
    assert len(rooms) >= 30 and "mjfault.design_models.vehicle" in rooms  # (every room was read)
    assert wall_breaches() == []


def test_the_wall_test_fails_when_an_observer_imports_a_plant(tmp_path):
    copy = tmp_path / "mjfault"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__", "*.xml", "*.json", "*.toml"))
    kalman = copy / "observers" / "kalman.py"
    kalman.write_text(kalman.read_text() + "\n\ndef _peek():\n    from mjfault.plants import flexible_link\n")
    breaches = wall_breaches(copy)
    assert "mjfault.observers.kalman -> mjfault.plants" in breaches
    # and every module that imports it (the Kalman filter's own room has none; a module above
    # the rooms is not checked: it may know the plant)
    assert all(b.endswith("mjfault.observers.kalman -> mjfault.plants") for b in breaches), breaches
    # a synthesis module reaching mujoco through a helper is a breach as well
    helper = copy / "synthesis" / "common.py"
    helper.write_text(helper.read_text() + "\nimport mujoco as _mj  # noqa\n")
    assert any(b.startswith("mjfault.synthesis.common -> mujoco") for b in wall_breaches(copy))


@pytest.mark.parametrize("name", scenario_names())
@pytest.mark.parametrize("kind", ["mujoco", "nominal"])
def test_nothing_an_observer_or_controller_holds_reaches_the_true_plant(name, kind):
    """Every shipped scenario's observers and controller (what they hold after the Session built
    them from their context and options) and what they see at the first instant."""
    session = Session(load_scenario(name), kind)
    assert session.wall_checked  # (the Session ran the check at build)
    session.reset()
    seen = session.observe()
    check_wall({"observation": seen, "observers": session.observers, "controller": session.controller},
               "test")


def test_the_runtime_check_names_the_path_to_a_plant():
    session = Session(load_scenario("hydraulic-slider-healthy"), "mujoco")
    observer = session.observers[0]
    observer.leak = {"cache": [session.plant]}
    path = reaching(observer, "observer")
    assert path == "observer.leak['cache'][0]"
    with pytest.raises(ConfigError, match=r"observer\.leak\['cache'\]\[0\] reaches the true plant"):
        check_wall(observer, "observer")
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    assert reaching({"k": (1, model)}, "context") == "context['k'][1]"
    assert reaching(lambda: model, "f") == "f.__closure__[0]"
    assert reaching({"x": np.zeros(3), "s": "plant"}, "spec") is None
