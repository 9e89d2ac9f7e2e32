"""Fuzz test of ``inspect`` and ``plot`` (issue 10): damaged and forged recordings.

Hypothesis flips, truncates and inserts bytes of a real ``.rrd``/``.npz``, and forges their
run description (``/meta``, the ``meta`` member) by deleting keys, changing types and
ranges and nesting. Whatever it makes, the command exits 0 (a change rerun or numpy
cannot tell from data, e.g. a flipped sample value) or 2 with one line that names the
file — never a traceback, never another status. Derandomised, with a fixed budget
(``MJFAULT_FUZZ_SCALE`` multiplies it).
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mjfault.cli import main
from mjfault.config import load_scenario
from mjfault.pipeline import run_and_write

# The budget of `make test`; MJFAULT_FUZZ_SCALE=20 tries twenty times as many (same order).
SCALE = max(1, int(os.environ.get("MJFAULT_FUZZ_SCALE", "1")))
SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.data_too_large])
JSON_VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70),
              st.sampled_from([0.0, -1.0, 1e300, math.nan, math.inf, 0.5, 1e12]),
              st.text(max_size=8), st.sampled_from(["", "a/b", "/", "smo/fa"])),
    lambda inner: st.one_of(st.lists(inner, max_size=3),
                            st.dictionaries(st.text(max_size=5), inner, max_size=3)),
    max_leaves=6)


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("good-run")
    _, _, paths, error = run_and_write(load_scenario("flexible-link-healthy", duration=0.2), "nominal", d, 0)
    assert error is None
    with np.load(paths["npz"]) as z:
        arrays = {k: z[k] for k in z.files}
    return {"rrd": paths["rrd"].read_bytes(), "npz": paths["npz"].read_bytes(), "arrays": arrays,
            "meta": json.loads(str(arrays["meta"][()]))}


@st.composite
def damaged_bytes(draw):
    edits = draw(st.lists(st.tuples(st.sampled_from(["flip", "cut", "insert"]),
                                    st.floats(0.0, 1.0), st.binary(min_size=1, max_size=32)),
                          min_size=1, max_size=4))
    return edits


def _apply(data: bytes, edits) -> bytes:
    out = bytearray(data)
    for op, where, blob in edits:
        at = int(where * max(len(out) - 1, 0))
        if op == "flip":
            out[at:at + len(blob)] = bytes(a ^ b for a, b in zip(out[at:at + len(blob)], blob))
        elif op == "cut":
            del out[at:]
        else:
            out[at:at] = blob
    return bytes(out)


def _paths(node, prefix=()):
    yield prefix
    children = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in children:
        yield from _paths(child, prefix + (key,))


@st.composite
def forged_meta(draw, meta):
    meta = json.loads(json.dumps(meta))
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from([p for p in _paths(meta) if p]))
        parent = meta
        for key in path[:-1]:
            parent = parent[key]
        op = draw(st.sampled_from(["replace", "delete", "nest"]))
        if op == "replace":
            parent[path[-1]] = draw(JSON_VALUES)
        elif op == "delete":
            del parent[path[-1]]
        else:
            parent[path[-1]] = [parent[path[-1]]]
    return meta


def _contract(argv, file, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    assert code in (0, 2), (code, captured.err)
    if code == 2:
        assert captured.err.count("\n") == 1 and captured.err.startswith("mjfault: error:"), captured.err
        assert file.name in captured.err, captured.err
    else:
        assert captured.out and not captured.err
    return code


@settings(max_examples=200 * SCALE, **SETTINGS)
@given(edits=damaged_bytes())
def test_inspect_damaged_rrd(edits, good_run, tmp_path, capsys):
    path = tmp_path / "damaged.rrd"
    path.write_bytes(_apply(good_run["rrd"], edits))
    _contract(["inspect", str(path)], path, capsys)


@settings(max_examples=100 * SCALE, **SETTINGS)
@given(data=st.data())
def test_inspect_forged_meta(data, good_run, tmp_path, capsys):
    import rerun as rr

    meta = data.draw(forged_meta(good_run["meta"]))
    path = tmp_path / "forged.rrd"
    rec = rr.RecordingStream("mjfault", recording_id="forged")
    with rec:
        rec.save(path)
        rec.log("/meta", rr.TextDocument(json.dumps(meta)), static=True)
        rec.log("/plant/state/theta_m", rr.Scalars(1.0))
    rec.disconnect()
    _contract(["inspect", "--json", str(path)], path, capsys)


@settings(max_examples=60 * SCALE, **SETTINGS)
@given(edits=damaged_bytes())
def test_plot_damaged_npz(edits, good_run, tmp_path, capsys):
    path = tmp_path / "damaged.npz"
    path.write_bytes(_apply(good_run["npz"], edits))
    _contract(["plot", str(path), "--out", str(tmp_path / "plots")], path, capsys)


@settings(max_examples=40 * SCALE, **SETTINGS)
@given(data=st.data())
def test_plot_forged_npz(data, good_run, tmp_path, capsys):
    arrays = dict(good_run["arrays"])
    if data.draw(st.booleans()):
        arrays["meta"] = np.array(json.dumps(data.draw(forged_meta(good_run["meta"]))))
    else:  # a member dropped, cut short, or of another shape or type
        # (the 0-d thresholds/* members are a copy of the meta's thresholds for other readers: the
        # reader takes the meta's, so forging them changes nothing)
        key = data.draw(st.sampled_from(sorted(k for k in arrays if k != "meta" and np.ndim(arrays[k]) > 0)))
        how = data.draw(st.sampled_from(["drop", "short", "empty", "text", "3d"]))
        a = arrays.pop(key)
        if how == "short":
            arrays[key] = a[: max(len(a) - 1, 0)]
        elif how == "empty":
            arrays[key] = a[:0]
        elif how == "text":
            arrays[key] = np.full(a.shape, "x")
        elif how == "3d":
            arrays[key] = np.zeros((2, 2, 2))
    path = tmp_path / "forged.npz"
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    _contract(["plot", str(path), "--out", str(tmp_path / "plots")], path, capsys)
