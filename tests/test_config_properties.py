"""Property test of the scenario loader (issue 10): random mutations of every shipped scenario
either validate or raise the project's own error, one line, naming the key (or the value
put there) — never another exception.

A mutation walks to a random node of the raw TOML (any depth, tables and arrays) and
replaces it with a value of another type or range, deletes it, adds an unknown key beside
it, or wraps it in more nesting. The scenario is then validated the way ``mjfault run``
does before starting: ``validate_scenario`` and a session on each plant kind.
Hypothesis runs derandomised with a fixed example budget (``MJFAULT_FUZZ_SCALE``
multiplies it), so every machine tries the same
mutations and ``make test`` stays bounded.
"""

from __future__ import annotations

import math
import os
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mjfault.config import scenario_names, scenario_path, validate_scenario
from mjfault.errors import MjfaultError
from mjfault.pipeline import check_every_plant_kind

# The fixed budget of `make test`; MJFAULT_FUZZ_SCALE=20 tries twenty times as many.
EXAMPLES = 300 * max(1, int(os.environ.get("MJFAULT_FUZZ_SCALE", "1")))

SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0.0, -1.0, 1e-300, 1e300, -1e300, math.nan, math.inf, -math.inf, 0.5, 1e7]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), st.sampled_from(["", "none", "bogus", "/", "..", "t", "sin(t)", "1e999"]),
)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)


def _paths(node, prefix=()):
    """Every (path, value) of a TOML tree, containers included."""
    yield prefix, node
    children = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in children:
        yield from _paths(child, prefix + (key,))


def _parent(raw, path):
    node = raw
    for key in path[:-1]:
        node = node[key]
    return node


@st.composite
def mutated(draw):
    name = draw(st.sampled_from(scenario_names()))
    raw = tomllib.loads(scenario_path(name).read_text())
    done = []
    for _ in range(draw(st.integers(1, 2))):
        paths = [p for p, _ in _paths(raw) if p]
        path = draw(st.sampled_from(paths))
        parent, key = _parent(raw, path), path[-1]
        op = draw(st.sampled_from(["replace", "delete", "extra", "nest", "list"]))
        if op == "replace":
            parent[key] = draw(VALUES)
        elif op == "delete":
            if isinstance(parent, dict):
                del parent[key]
            else:
                parent.pop(key)
        elif op == "extra" and not isinstance(parent, dict):
            op = "list"
            parent[key] = [parent[key]]
        elif op == "extra":
            path = path[:-1] + ("zz_" + draw(st.text("abcdefgh", min_size=1, max_size=5)),)
            parent[path[-1]] = draw(SCALARS)
        elif op == "nest":
            parent[key] = {"zz": parent[key]}
        else:
            parent[key] = [parent[key]]
        done.append((op, path))
    return name, raw, done


def _keys(node):
    """Every table key of a TOML tree."""
    for path, _ in _paths(node):
        if path and isinstance(path[-1], str):
            yield path[-1]


def _names_the_key(message: str, path: tuple, raw) -> bool:
    """The message names one of the mutated key's names (or its section), or shows the value."""
    names = [str(p) for p in path if isinstance(p, str)]
    if any(n in message for n in names):
        return True
    try:
        value = _parent(raw, path)[path[-1]]
    except (KeyError, IndexError, TypeError):
        return False
    return repr(value)[:40] in message or str(value)[:40] in message


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutated())
def test_mutated_scenarios_validate_or_fail_in_one_line(case):
    name, raw, done = case
    where = f"{name}.toml"
    try:
        scenario = validate_scenario(raw, where)
        check_every_plant_kind(scenario)
    except MjfaultError as exc:
        message = str(exc)
        assert "\n" not in message, message
        assert message.startswith(where), message
        # the mutated key, or the key its change made invalid (deleting plant_options changes
        # the nominal model, so a disturbance's acts_on.nominal no longer fits)
        assert (any(_names_the_key(message, path, raw) for _, path in done)
                or any(f"'{k}'" in message or f".{k}" in message or f"{k}." in message
                       for k in _keys(raw))), (done, message)
    except Exception as exc:  # noqa: BLE001 - the property: no other exception, ever
        pytest.fail(f"{type(exc).__name__} on {name} {done}: {exc}")
