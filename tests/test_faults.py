"""Fault profiles, fault kinds and the injector (mjfault.faults).

Formulas are checked bit for bit: the expected value is computed with the
same floating-point operations in the same order as the documented formula,
so any deviation (an extra rounding, a wrong channel) fails.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mjfault.errors import ConfigError
from mjfault.faults import (
    ACTUATOR_KINDS, SENSOR_KINDS, FaultInjector, compile_expression, make_fault, make_profile,
)

INPUTS = ("u_front", "u_rear", "u_pump")
OUTPUTS = ("pos", "vel", "yaw", "lat")
BY_PORT = {"actuator": INPUTS, "sensor": OUTPUTS}
WHERE = "test.toml: faults[0]"
U = np.array([0.7, -1.3, 2.25])
Y = np.array([0.125, -3.5, 10.0, -0.0])


def build(**spec):
    fault = make_fault(spec, WHERE, BY_PORT)
    fault.reset(np.random.default_rng(1234))
    return fault


def applied(fault, signal, t):
    out = signal.copy()
    fault.apply(out, t)
    return out


def same_bits(a, b) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


# ---------------------------------------------------------------- profiles

SEED004_FA = {  # seed 004 section 4, the actuator fault of the flexible link
    "kind": "piecewise",
    "pieces": [
        {"until": 10.0, "expr": "0.5*sin(10*t)"},
        {"until": 16.3, "expr": "-0.25 + 2*sin(t - 10)"},
        {"expr": "0"},
    ],
}
SEED000_EQ88 = {  # seed 000 eq. (88), as printed
    "kind": "piecewise",
    "pieces": [
        {"until": 2.5, "expr": 0},
        {"until": 3.0, "expr": "0.05*t - 11/80"},
        {"until": 3.5, "expr": "-0.05*t + 7/40"},
    ],
}

PROFILE_CASES = [
    ({"kind": "step", "value": 0.4}, [(0.0, 0.4), (123.0, 0.4)]),
    ({"kind": "ramp", "slope": 2.0, "offset": 0.5, "t0": 1.0},
     [(0.0, 0.5), (1.0, 0.5), (1.25, 0.5 + 2.0 * 0.25), (4.0, 0.5 + 2.0 * 3.0)]),
    ({"kind": "ramp", "slope": -0.1}, [(3.0, 0.0 + -0.1 * 3.0)]),
    ({"kind": "piecewise_linear", "times": [1.0, 2.0, 4.0], "values": [0.0, 1.0, -1.0]},
     [(0.0, 0.0), (1.0, 0.0), (1.5, 0.5), (2.0, 1.0), (3.0, 0.0), (3.5, -0.5), (9.0, -1.0)]),
    ({"kind": "sine", "amplitude": 0.3, "frequency_hz": 2.0, "phase": 0.1, "offset": 1.0, "t0": 0.5},
     [(0.7, 1.0 + 0.3 * math.sin(2.0 * math.pi * 2.0 * (0.7 - 0.5) + 0.1))]),
    ({"kind": "sine", "amplitude": 2.0, "omega": 10.0}, [(0.3, 0.0 + 2.0 * math.sin(10.0 * (0.3 - 0.0) + 0.0))]),
    ({"kind": "exponential", "value": 2.0, "tau": 0.5, "t0": 1.0},
     [(0.9, 0.0), (1.0, 0.0), (1.5, 2.0 * (1.0 - math.exp(-(1.5 - 1.0) / 0.5)))]),
    ({"kind": "pulse_train", "amplitude": 3.0, "period": 2.0, "duty": 0.25, "t0": 1.0},
     [(0.5, 0.0), (1.0, 3.0), (1.49, 3.0), (1.5, 0.0), (2.9, 0.0), (3.1, 3.0)]),
    ({"kind": "pulse_train", "amplitude": 3.0, "period": 2.0, "duty": 1.0}, [(0.0, 3.0), (1.99, 3.0), (7.3, 3.0)]),
    ({"kind": "expression", "expr": "0.5*sin(10*t)"}, [(0.2, 0.5 * math.sin(10 * 0.2))]),
    ({"kind": "expression", "expr": "-t**2 + abs(-3) * sign(t - 1) + exp(log(2)) + sqrt(4) + tanh(0) + pi"},
     [(0.5, -(0.5 ** 2) + 3.0 * -1.0 + math.exp(math.log(2.0)) + 2.0 + 0.0 + math.pi)]),
    (SEED004_FA, [(1.0, 0.5 * math.sin(10.0)), (9.99, 0.5 * math.sin(99.9)),
                  (10.0, -0.25 + 2 * math.sin(0.0)), (12.0, -0.25 + 2 * math.sin(2.0)),
                  (16.2, -0.25 + 2 * math.sin(16.2 - 10)), (16.3, 0.0), (40.0, 0.0)]),
    (SEED000_EQ88, [(1.0, 0.0), (2.75, 0.05 * 2.75 - 11 / 80), (3.25, -0.05 * 3.25 + 7 / 40), (3.5, 0.0), (9.0, 0.0)]),
]


@pytest.mark.parametrize("spec, samples", PROFILE_CASES, ids=[c[0]["kind"] + str(i) for i, c in enumerate(PROFILE_CASES)])
def test_profile_values(spec, samples):
    profile = make_profile(spec, "p")
    for t, expected in samples:
        assert profile(t) == pytest.approx(expected, rel=1e-15, abs=1e-15), (spec, t)


def test_seed004_fault_shape_is_exact():
    fa = make_profile(SEED004_FA, "p")
    for t in np.linspace(0.0, 20.0, 401):
        t = float(t)
        if t < 10.0:
            ref = 0.5 * math.sin(10.0 * t)
        elif t < 16.3:
            ref = -0.25 + 2.0 * math.sin(t - 10.0)
        else:
            ref = 0.0
        assert fa(t) == ref


@pytest.mark.parametrize("spec, key, value", [
    ({"kind": "step", "value": 1.0, "slope": 2.0}, "slope", "2.0"),
    ({"kind": "step"}, "value", None),
    ({"kind": "step", "value": "big"}, "value", "'big'"),
    ({"kind": "step", "value": True}, "value", "True"),
    ({"kind": "step", "value": math.nan}, "value", "nan"),
    ({"kind": "ramp", "slope": math.inf}, "slope", "inf"),
    ({"kind": "wave", "value": 1.0}, "kind", "'wave'"),
    ({"kind": "sine", "amplitude": 1.0, "omega": 1.0, "frequency_hz": 1.0}, "frequency_hz", "1.0"),
    ({"kind": "sine", "amplitude": 1.0}, "omega", "None"),
    ({"kind": "exponential", "value": 1.0, "tau": 0.0}, "tau", "0.0"),
    ({"kind": "pulse_train", "amplitude": 1.0, "period": 1.0, "duty": 1.5}, "duty", "1.5"),
    ({"kind": "piecewise_linear", "times": [0.0, 2.0, 2.0], "values": [0, 1, 2]}, "times", "[0.0, 2.0, 2.0]"),
    ({"kind": "piecewise_linear", "times": [0.0, 2.0], "values": [0.0]}, "values", "[0.0]"),
    ({"kind": "piecewise", "pieces": [{"until": 2.0, "expr": "t"}, {"until": 1.0, "expr": "t"}]}, "until", "1.0"),
    ({"kind": "piecewise", "pieces": [{"expr": "t"}, {"expr": "0"}]}, "until", None),
    ({"kind": "piecewise", "pieces": [{"until": 1.0, "expr": "t", "when": 3}]}, "when", "3"),
])
def test_profile_errors_name_key_and_value(spec, key, value):
    with pytest.raises(ConfigError) as err:
        make_profile(spec, "s.toml: faults[1].profile")
    msg = str(err.value)
    assert "s.toml: faults[1].profile" in msg
    assert key in msg
    if value is not None:
        assert value in msg


@pytest.mark.parametrize("expr, token", [
    ("__import__('os')", "__import__"),
    ("__import__('os').system('true')", "system"),
    ("t.real", "t.real"),
    ("().__class__", "__class__"),
    ("x + 1", "'x'"),
    ("sin", "'sin'"),
    ("open(1)", "open"),
    ("t % 2", "t % 2"),
    ("t if t else 1", "IfExp"),
    ("[t][0]", "Subscript"),
    ("sin(t, 1)", "sin(t, 1)"),
    ("'text'", "'text'"),
    ("1e999", "1e999"),
    ("0.05t", "0.05*t"),  # the hint for the papers' implicit products
])
def test_expression_rejects(expr, token):
    with pytest.raises(ConfigError) as err:
        compile_expression(expr, "p")
    assert token in str(err.value)


def test_expression_runtime_domain_error_is_config_error():
    f = compile_expression("log(t)", "s.toml: faults[0].profile")
    assert f(math.e) == pytest.approx(1.0, rel=1e-15)
    with pytest.raises(ConfigError, match=r"log\(t\).*t = 0"):
        f(0.0)
    with pytest.raises(ConfigError, match="cannot be evaluated"):
        compile_expression("(t - 2)**0.5", "p")(1.0)  # no complex results


# ---------------------------------------------------------------- actuator kinds


def check_window(fault, signal, start, end):
    """Identity (bit for bit) before start and at/after end, true_value 0, inactive."""
    for t in (start - 1.0, start - 1e-12, end, end + 5.0):
        if math.isinf(t):
            continue
        out = applied(fault, signal, t)
        assert same_bits(out, signal), t
        assert fault.true_value == 0.0 and fault.active is False


def test_actuator_bias():
    f = build(name="fa", port="actuator", kind="bias", channels=["u_front", "u_pump"],
              weights=[2.0, -0.5], start=1.0, end=3.0, profile={"kind": "step", "value": 0.3})
    check_window(f, U, 1.0, 3.0)
    out = applied(f, U, 1.0)
    expected = U.copy()
    expected[0] = U[0] + 2.0 * 0.3
    expected[2] = U[2] + -0.5 * 0.3
    assert same_bits(out, expected)
    assert f.true_value == 0.3 and f.active is True


def test_actuator_loss_of_effectiveness_and_gain():
    prof = {"kind": "ramp", "slope": 0.1}
    f = build(name="fa", port="actuator", kind="loss_of_effectiveness", channels=["u_rear"], start=2.0,
              profile=prof)
    check_window(f, U, 2.0, math.inf)
    out = applied(f, U, 4.0)
    expected = U.copy()
    expected[1] = U[1] * (1.0 - 1.0 * (0.1 * 4.0))
    assert same_bits(out, expected) and f.true_value == 0.1 * 4.0

    g = build(name="fg", port="actuator", kind="gain", channels=["u_front", "u_rear"], weights=[1.0, 0.5],
              start=0.5, end=1.0, profile={"kind": "step", "value": 0.8})
    check_window(g, U, 0.5, 1.0)
    out = applied(g, U, 0.75)
    expected = U.copy()
    expected[0] = U[0] * (1.0 * 0.8)
    expected[1] = U[1] * (0.5 * 0.8)
    assert same_bits(out, expected) and g.true_value == 0.8


def test_actuator_lock_holds_first_active_value():
    f = build(name="fl", port="actuator", kind="lock", channels=["u_front", "u_pump"], start=1.0, end=2.0)
    check_window(f, U, 1.0, 2.0)
    f.reset(np.random.default_rng(0))
    first = applied(f, U, 1.0)
    assert same_bits(first, U) and f.true_value == 0.0
    later = np.array([5.0, 6.0, 7.0])
    out = applied(f, later, 1.5)
    assert same_bits(out, np.array([U[0], 6.0, U[2]]))
    assert f.true_value == U[0] - 5.0
    assert same_bits(applied(f, later, 2.0), later)


def test_actuator_float():
    f = build(name="ff", port="actuator", kind="float", channels=["u_rear"], start=1.0, end=2.0)
    check_window(f, U, 1.0, 2.0)
    out = applied(f, U, 1.0)
    assert same_bits(out, np.array([U[0], 0.0, U[2]])) and f.true_value == 0.0 - U[1]


def test_actuator_hard_over():
    f = build(name="fh", port="actuator", kind="hard_over", channels=["u_front", "u_pump"],
              limit=1.0, rate=0.25, start=1.0, end=10.0)
    u = np.array([0.2, 0.0, 2.0])
    check_window(f, u, 1.0, 10.0)
    f.reset(np.random.default_rng(0))
    assert same_bits(applied(f, u, 1.0), u)  # starts from the onset value
    other = np.array([-9.0, 3.0, -9.0])  # the commanded value no longer matters
    out = applied(f, other, 3.0)
    assert same_bits(out, np.array([min(0.2 + 0.25 * 2.0, 1.0), 3.0, max(2.0 - 0.25 * 2.0, 1.0)]))
    assert f.true_value == min(0.2 + 0.25 * 2.0, 1.0) - -9.0
    out = applied(f, other, 9.0)
    assert same_bits(out, np.array([1.0, 3.0, 1.0]))


def test_drift_both_ports():
    for port, channel, signal, k in (("actuator", "u_pump", U, 2), ("sensor", "yaw", Y, 2)):
        f = build(name="fd", port=port, kind="drift", channels=[channel], weights=[-2.0], rate=0.1,
                  start=2.0, end=6.0)
        check_window(f, signal, 2.0, 6.0)
        out = applied(f, signal, 5.0)
        expected = signal.copy()
        expected[k] = signal[k] + -2.0 * (0.1 * (5.0 - 2.0))
        assert same_bits(out, expected)
        assert f.true_value == 0.1 * (5.0 - 2.0)


def test_actuator_intermittent_periodic_and_windows():
    f = build(name="fi", port="actuator", kind="intermittent", channels=["u_front"], weights=[2.0],
              magnitude=0.5, period=1.0, duty=0.25, start=2.0, end=5.0)
    check_window(f, U, 2.0, 5.0)
    on = U.copy()
    on[0] = U[0] + 2.0 * 0.5
    for t, is_on in ((2.0, True), (2.2, True), (2.25, False), (2.9, False), (3.1, True), (4.3, False)):
        out = applied(f, U, t)
        assert same_bits(out, on if is_on else U), t
        assert f.active is True and f.true_value == (0.5 if is_on else 0.0)

    w = build(name="fw", port="actuator", kind="intermittent", channels=["u_rear"], magnitude=-1.0,
              windows=[[1.0, 1.5], [3.0, 4.0]])
    for t, is_on in ((0.5, False), (1.0, True), (1.5, False), (2.0, False), (3.99, True), (4.0, False)):
        assert w.is_on(t) is is_on, t
        out = applied(w, U, t)
        assert out[1] == (U[1] + 1.0 * -1.0 if is_on else U[1])


# ---------------------------------------------------------------- sensor kinds


def test_sensor_bias_and_gain():
    f = build(name="fs", port="sensor", kind="bias", channels=["vel", "lat"], weights=[0.1, 0.2],
              start=1.0, end=2.0, profile={"kind": "expression", "expr": "0.5*sin(10*t)"})
    check_window(f, Y, 1.0, 2.0)
    out = applied(f, Y, 1.3)
    fs = 0.5 * math.sin(10 * 1.3)
    expected = Y.copy()
    expected[1] = Y[1] + 0.1 * fs
    expected[3] = Y[3] + 0.2 * fs
    assert same_bits(out, expected) and f.true_value == fs

    g = build(name="fg", port="sensor", kind="gain", channels=["pos"], profile={"kind": "step", "value": 1.5})
    assert same_bits(applied(g, Y, 0.0), np.array([Y[0] * (1.0 * 1.5), *Y[1:]]))


def test_sensor_noise_uses_own_generator():
    f = make_fault({"name": "n", "port": "sensor", "kind": "noise", "channels": ["pos", "yaw"],
                    "weights": [1.0, 3.0], "std": 0.01, "start": 1.0}, WHERE, BY_PORT)
    f.reset(np.random.default_rng(77))
    check_window(f, Y, 1.0, math.inf)  # inactive calls draw nothing
    ref = np.random.default_rng(77)
    for t in (1.0, 1.1, 1.2):
        n = ref.standard_normal(2)
        out = applied(f, Y, t)
        expected = Y.copy()
        expected[0] = Y[0] + (1.0 * 0.01) * n[0]
        expected[2] = Y[2] + (3.0 * 0.01) * n[1]
        assert same_bits(out, expected)
        assert f.true_value == out[0] - Y[0]


def test_sensor_stuck():
    f = build(name="st", port="sensor", kind="stuck", channels=["vel"], start=1.0, end=3.0)
    check_window(f, Y, 1.0, 3.0)
    f.reset(np.random.default_rng(0))
    applied(f, Y, 1.0)
    moved = Y + 1.0
    out = applied(f, moved, 2.0)
    assert out[1] == Y[1] and same_bits(np.delete(out, 1), np.delete(moved, 1))
    assert f.true_value == Y[1] - moved[1]


def test_sensor_dropout_nan_hold_and_random():
    f = build(name="dn", port="sensor", kind="dropout", channels=["pos", "lat"], mode="nan", start=1.0, end=2.0)
    check_window(f, Y, 1.0, 2.0)
    out = applied(f, Y, 1.5)
    assert np.isnan(out[0]) and np.isnan(out[3]) and same_bits(out[1:3], Y[1:3])
    assert math.isnan(f.true_value)

    h = build(name="dh", port="sensor", kind="dropout", channels=["vel"], mode="hold", start=1.0, end=2.0)
    applied(h, Y, 0.9)  # last delivered value before the dropout
    out = applied(h, Y + 4.0, 1.0)
    assert out[1] == Y[1] and h.true_value == Y[1] - (Y[1] + 4.0)
    out = applied(h, Y + 8.0, 2.0)
    assert same_bits(out, Y + 8.0)

    r = make_fault({"name": "dr", "port": "sensor", "kind": "dropout", "channels": ["pos", "vel", "yaw"],
                    "mode": "hold", "probability": 0.5}, WHERE, BY_PORT)
    r.reset(np.random.default_rng(9))
    ref = np.random.default_rng(9)
    last = Y[:3].copy()
    for k in range(50):
        y = Y + k
        u = ref.random(3)
        out = applied(r, y, 0.01 * k)
        for c in range(3):
            if u[c] < 0.5:
                assert out[c] == last[c], (k, c)
            else:
                assert out[c] == y[c]
                last[c] = y[c]
        assert out[3] == y[3]


def test_sensor_delay():
    f = build(name="d", port="sensor", kind="delay", channels=["yaw"], samples=2, start=3.0, end=6.0)
    outs = []
    for k in range(8):
        y = Y + 10.0 * k
        out = applied(f, y, float(k))
        outs.append(out[2])
        if not 3.0 <= k < 6.0:
            assert same_bits(out, y) and f.true_value == 0.0
        else:
            assert same_bits(np.delete(out, 2), np.delete(y, 2))
    assert outs[3:6] == [Y[2] + 10.0, Y[2] + 20.0, Y[2] + 30.0]  # two samples earlier
    assert f.true_value == 0.0

    g = build(name="d0", port="sensor", kind="delay", channels=["pos"], samples=3)
    got = [applied(g, Y + k, float(k))[0] for k in range(6)]
    # before three earlier samples exist: the earliest one
    assert got == [Y[0], Y[0], Y[0], Y[0] + 0, Y[0] + 1, Y[0] + 2]


def test_sensor_quantization():
    f = build(name="q", port="sensor", kind="quantization", channels=["pos", "vel", "lat"], step=0.25, start=1.0)
    check_window(f, Y, 1.0, math.inf)
    y = np.array([0.3, -0.125, 7.0, math.nan])
    out = applied(f, y, 1.0)
    assert out[0] == 0.25 * round(0.3 / 0.25) and out[1] == 0.25 * round(-0.5) == -0.0  # half to even
    assert out[2] == 7.0 and np.isnan(out[3])
    assert f.true_value == 0.25 * round(0.3 / 0.25) - 0.3


def test_sensor_spikes():
    f = make_fault({"name": "sp", "port": "sensor", "kind": "spikes", "channels": ["vel", "yaw"],
                    "weights": [1.0, 0.5], "probability": 0.3, "amplitude": 2.0}, WHERE, BY_PORT)
    f.reset(np.random.default_rng(3))
    ref = np.random.default_rng(3)
    n_spikes = 0
    for k in range(200):
        d = ref.random(4)
        out = applied(f, Y, 0.01 * k)
        for c, (i, a) in enumerate(((1, 2.0), (2, 1.0))):
            if d[c] < 0.3:
                n_spikes += 1
                assert out[i] == Y[i] + (a if d[2 + c] < 0.5 else -a)
            else:
                assert out[i] == Y[i]
    assert 80 <= n_spikes <= 160  # 400 trials at p = 0.3: mean 120, sd 9.2


# ---------------------------------------------------------------- bad specs


BASE_BIAS = {"name": "fa", "port": "actuator", "kind": "bias", "channels": ["u_front"],
             "profile": {"kind": "step", "value": 1.0}}


@pytest.mark.parametrize("change, must_contain", [
    ({"gain": 2.0}, ["gain", "2.0", "allowed"]),
    ({"channels": ["u_side"]}, ["channels", "u_side", "u_front, u_rear, u_pump"]),
    ({"channels": []}, ["channels", "[]"]),
    ({"channels": ["u_front", "u_front"]}, ["channels", "u_front"]),
    ({"kind": "noise"}, ["kind", "'noise'", "actuator", "bias, loss_of_effectiveness"]),
    ({"port": "sensor", "kind": "lock", "channels": ["pos"]}, ["kind", "'lock'", "sensor", "stuck"]),
    ({"port": "wing"}, ["port", "'wing'", "actuator, sensor, parameter"]),
    ({"weights": [1.0, 2.0]}, ["weights", "[1.0, 2.0]"]),
    ({"weights": ["x"]}, ["weights", "'x'"]),
    ({"start": 3.0, "end": 1.0}, ["end", "1.0", "> 3"]),
    ({"start": math.nan}, ["start", "nan"]),
    ({"plants": ["mujoco", "sim"]}, ["plants", "'sim'", "mujoco, nominal"]),
    ({"name": 7}, ["name", "7"]),
    ({"profile": {"kind": "step", "value": "1"}}, ["faults[0].profile", "value", "'1'"]),
])
def test_bad_fault_specs(change, must_contain):
    spec = {**BASE_BIAS, **change}
    with pytest.raises(ConfigError) as err:
        make_fault(spec, WHERE, BY_PORT)
    msg = str(err.value)
    assert msg.startswith(WHERE)
    for text in must_contain:
        assert text in msg, (text, msg)


@pytest.mark.parametrize("spec, must_contain", [
    ({"kind": "drift", "rate": -0.1}, ["rate", "-0.1", "negative weight"]),
    ({"kind": "drift", "rate": 0.0}, ["rate", "0.0"]),
    ({"kind": "hard_over", "rate": -2.0, "limit": 1.0}, ["rate", "-2.0"]),
    ({"kind": "hard_over", "rate": 1.0, "limit": [1.0, 2.0]}, ["limit", "[1.0, 2.0]"]),
    ({"kind": "lock", "weights": [2.0]}, ["weights", "[2.0]", "lock"]),
    ({"kind": "bias"}, ["missing key 'profile'"]),
    ({"kind": "intermittent", "magnitude": 1.0}, ["period", "windows"]),
    ({"kind": "intermittent", "magnitude": 1.0, "windows": [[2.0, 1.0]]}, ["windows", "1.0"]),
    ({"kind": "intermittent", "magnitude": 1.0, "period": 1.0, "duty": 0.0}, ["duty", "0.0"]),
])
def test_bad_actuator_kind_keys(spec, must_contain):
    spec = {"name": "fa", "port": "actuator", "channels": ["u_front"], **spec}
    with pytest.raises(ConfigError) as err:
        make_fault(spec, WHERE, BY_PORT)
    for text in must_contain:
        assert text in str(err.value), (text, str(err.value))


@pytest.mark.parametrize("spec, must_contain", [
    ({"kind": "noise", "std": -1.0}, ["std", "-1.0"]),
    ({"kind": "dropout", "mode": "zero"}, ["mode", "'zero'", "nan, hold"]),
    ({"kind": "dropout", "mode": "nan", "probability": 1.5}, ["probability", "1.5"]),
    ({"kind": "delay", "samples": 0}, ["samples", "0"]),
    ({"kind": "delay", "samples": 2.5}, ["samples", "2.5", "integer"]),
    ({"kind": "quantization", "step": 0}, ["step", "0"]),
    ({"kind": "spikes", "probability": 0.1}, ["missing key 'amplitude'"]),
    ({"kind": "hard_over", "rate": 1.0, "limit": 1.0}, ["'hard_over'", "sensor", "allowed: bias"]),
])
def test_bad_sensor_kind_keys(spec, must_contain):
    spec = {"name": "fs", "port": "sensor", "channels": ["pos"], **spec}
    with pytest.raises(ConfigError) as err:
        make_fault(spec, WHERE, BY_PORT)
    for text in must_contain:
        assert text in str(err.value), (text, str(err.value))


def test_every_registered_kind_is_tested_here():
    # A new kind must come with its formula test (names as they appear above).
    assert set(ACTUATOR_KINDS) == {"bias", "loss_of_effectiveness", "gain", "lock", "float", "hard_over",
                                   "drift", "intermittent"}
    assert set(SENSOR_KINDS) == {"bias", "drift", "gain", "noise", "stuck", "dropout", "delay",
                                 "quantization", "spikes"}


# ---------------------------------------------------------------- injector

NOISY = [
    {"name": "fs_bias", "port": "sensor", "kind": "bias", "channels": ["pos"], "start": 0.5,
     "profile": {"kind": "sine", "amplitude": 0.2, "omega": 3.0}},
    {"name": "noise", "port": "sensor", "kind": "noise", "channels": ["pos", "vel", "yaw", "lat"],
     "std": 0.01},
    {"name": "late", "port": "sensor", "kind": "delay", "channels": ["yaw"], "samples": 3, "start": 1.0},
]


def make_injector(specs, plant_kind="mujoco", plant=None):
    return FaultInjector(specs, "test.toml", input_names=INPUTS, output_names=OUTPUTS, plant=plant,
                         plant_kind=plant_kind)


def run_sensors(inj, seed, n=500, dt=0.01):
    inj.reset(np.random.default_rng(seed))
    out = np.empty(len(OUTPUTS))
    ys, tvs = np.empty((n, len(OUTPUTS))), np.empty((n, len(inj)))
    for k in range(n):
        y = Y + np.sin(0.1 * k)
        inj.apply_sensors(k * dt, y, out)
        ys[k], tvs[k] = out, inj.true_values
    return ys, tvs


def test_injector_reproducible_and_seed_dependent():
    inj = make_injector(NOISY)
    assert inj.names == ("fs_bias", "noise", "late")
    a = run_sensors(inj, seed=5)
    b = run_sensors(make_injector(NOISY), seed=5)
    again = run_sensors(inj, seed=5)  # reset really restarts every fault
    other = run_sensors(inj, seed=6)
    for x, y in zip(a, b):
        assert same_bits(x, y)
    for x, y in zip(a, again):
        assert same_bits(x, y)
    assert not np.array_equal(a[0], other[0])
    assert np.array_equal(a[1][:, 0], other[1][:, 0])  # the deterministic bias does not depend on the seed


def test_random_streams_stable_when_faults_are_appended_or_filtered():
    base = run_sensors(make_injector(NOISY[:2]), seed=11)
    appended = NOISY[:2] + [{"name": "extra", "port": "sensor", "kind": "noise", "channels": ["lat"], "std": 1.0}]
    more = run_sensors(make_injector(appended), seed=11)
    assert same_bits(base[1][:, 1], more[1][:, 1])  # 'noise' keeps its stream

    # A mujoco-only fault declared first is filtered out on the nominal plant
    # but still owns child 0, so 'noise' draws the same numbers on both plants.
    first = [{"name": "mj_only", "port": "sensor", "kind": "noise", "channels": ["pos"], "std": 5.0,
              "plants": ["mujoco"]}] + NOISY[1:2]
    nominal = make_injector(first, plant_kind="nominal")
    mujoco = make_injector(first, plant_kind="mujoco")
    assert nominal.names == ("noise",) and mujoco.names == ("mj_only", "noise")
    y_nominal = run_sensors(nominal, seed=11)[0]
    y_mujoco = run_sensors(mujoco, seed=11)[0]
    # channels 1..3 carry only 'noise' (channel 0 also gets mj_only's noise on mujoco)
    assert same_bits(y_nominal[:, 1:], y_mujoco[:, 1:])
    assert not np.array_equal(y_nominal[:, 0], y_mujoco[:, 0])


def test_several_faults_on_one_channel_compose_in_declaration_order():
    bias = {"name": "b", "port": "actuator", "kind": "bias", "channels": ["u_rear"],
            "profile": {"kind": "step", "value": 0.5}}
    gain = {"name": "g", "port": "actuator", "kind": "gain", "channels": ["u_rear"], "start": 1.0,
            "profile": {"kind": "step", "value": 3.0}}
    out = np.empty(3)
    inj = make_injector([bias, gain])
    inj.reset(np.random.default_rng(0))
    inj.apply_actuators(0.0, U, out)  # only the bias is active
    assert same_bits(out, np.array([U[0], U[1] + 0.5, U[2]]))
    assert inj.active.tolist() == [True, False] and inj.true_values.tolist() == [0.5, 0.0]
    inj.apply_actuators(1.0, U, out)
    assert out[1] == (U[1] + 1.0 * 0.5) * (1.0 * 3.0)
    inj = make_injector([gain, bias])
    inj.reset(np.random.default_rng(0))
    inj.apply_actuators(1.0, U, out)
    assert out[1] == U[1] * (1.0 * 3.0) + 1.0 * 0.5
    assert inj.true_values.tolist() == [3.0, 0.5]


def test_injector_identity_without_active_faults_and_input_untouched():
    inj = make_injector(NOISY[:1] + [{**BASE_BIAS, "name": "fa", "start": 5.0}])
    inj.reset(np.random.default_rng(0))
    u, y = U.copy(), Y.copy()
    ou, oy = np.full(3, np.nan), np.full(4, np.nan)
    inj.apply_actuators(0.1, u, ou)
    inj.apply_sensors(0.1, y, oy)
    assert same_bits(ou, U) and same_bits(oy, Y)
    assert same_bits(u, U) and same_bits(y, Y)  # clean signals are never written
    assert not inj.active.any() and not inj.true_values.any()


def test_injector_rejects_duplicate_names_and_bad_plant_kind():
    with pytest.raises(ConfigError, match=r"faults\[1\].*'noise'.*faults\[0\]"):
        make_injector([NOISY[1], NOISY[1]])
    with pytest.raises(ConfigError, match="'real'.*mujoco, nominal"):
        make_injector(NOISY, plant_kind="real")
    # a fault for the other plant kind may use that plant's channels and share a
    # name with this plant's version of the fault; its `plants` key is still checked
    other = {**BASE_BIAS, "channels": ["u_side"], "plants": ["mujoco"]}
    inj = make_injector([other, {**BASE_BIAS, "plants": ["nominal"]}], plant_kind="nominal")
    assert inj.names == (BASE_BIAS["name"],)
    with pytest.raises(ConfigError, match="'plants\\[0\\]' = 'real'"):
        make_injector([{**BASE_BIAS, "plants": ["real"]}], plant_kind="nominal")


# ---------------------------------------------------------------- parameter faults


class FakePlant:
    """The accessor protocol of a plant, over a dict of arrays."""

    def __init__(self):
        self.fields = {
            ("joint", "hinge", "damping"): np.array([0.02]),
            ("actuator", "motor", "gear"): np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            ("option", None, "timestep"): np.array([1e-4]),
        }
        self.calls = []

    def get_parameter(self, element, target, field):
        key = (element, target, field)
        if key not in self.fields:
            raise ConfigError(f"no {element} {target!r} with field {field!r}")
        return self.fields[key]  # a live view, like MjModel fields

    def set_parameter(self, element, target, field, value):
        self.calls.append((element, target, field, np.array(value)))
        self.fields[(element, target, field)][...] = value


def test_parameter_set_and_restore():
    plant = FakePlant()
    spec = {"name": "damp", "port": "parameter", "kind": "set", "element": "joint", "target": "hinge",
            "field": "damping", "value": 0.5, "start": 1.0, "end": 2.0}
    inj = make_injector([spec], plant=plant)
    inj.reset(np.random.default_rng(0))
    for t, expected, active in ((0.0, 0.02, False), (1.0, 0.5, True), (1.5, 0.5, True),
                                (2.0, 0.02, False), (3.0, 0.02, False)):
        inj.apply_parameters(t)
        assert plant.fields[("joint", "hinge", "damping")][0] == expected, t
        assert bool(inj.active[0]) is active
        assert inj.true_values[0] == ((0.5 - 0.02) if active else 0.0)
    assert len(plant.calls) == 2  # applied once, restored once


def test_parameter_scale_list_and_reset_restores():
    plant = FakePlant()
    spec = {"name": "gear", "port": "parameter", "kind": "scale", "element": "actuator", "target": "motor",
            "field": "gear", "factor": 0.4, "start": 0.5}
    inj = make_injector([spec], plant=plant)
    inj.reset(np.random.default_rng(0))
    inj.apply_parameters(0.5)
    assert plant.fields[("actuator", "motor", "gear")].tolist() == [1.0 * 0.4, 0.0, 0.0, 0.0, 0.0, 0.0]
    inj.apply_parameters(100.0)  # end = inf: never restored by time
    assert plant.fields[("actuator", "motor", "gear")][0] == 0.4
    inj.reset(np.random.default_rng(0))  # a new run must start from the unfaulted model
    assert plant.fields[("actuator", "motor", "gear")][0] == 1.0

    opt = {"name": "dt", "port": "parameter", "kind": "set", "element": "option", "field": "timestep",
           "value": [2e-4]}
    inj = make_injector([opt], plant=plant)
    inj.reset(np.random.default_rng(0))
    inj.apply_parameters(0.0)
    assert plant.fields[("option", None, "timestep")][0] == 2e-4


@pytest.mark.parametrize("change, must_contain", [
    ({"field": "armature"}, ["field = 'armature'", "hinge"]),
    ({"target": "elbow"}, ["elbow"]),
    ({"element": "muscle"}, ["element", "'muscle'"]),  # the plant says what exists (test_plants)
    ({"value": [1.0, 2.0]}, ["value", "[1.0, 2.0]", "1"]),
    ({"value": "high"}, ["value", "'high'"]),
    ({"element": "option", "target": "hinge", "field": "timestep"}, ["target", "'hinge'", "option"]),
    ({"channels": ["u_front"]}, ["channels"]),
])
def test_bad_parameter_specs(change, must_contain):
    spec = {"name": "damp", "port": "parameter", "kind": "set", "element": "joint", "target": "hinge",
            "field": "damping", "value": 0.5, **change}
    with pytest.raises(ConfigError) as err:
        make_injector([spec], plant=FakePlant())
    msg = str(err.value)
    assert "test.toml: faults[0]" in msg
    for text in must_contain:
        assert text in msg, (text, msg)


def test_parameter_fault_needs_plant_only_where_it_runs():
    spec = {"name": "damp", "port": "parameter", "kind": "set", "element": "joint", "target": "hinge",
            "field": "damping", "value": 0.5, "plants": ["mujoco"]}
    with pytest.raises(ConfigError, match="needs a plant"):
        make_injector([spec], plant_kind="mujoco")
    assert make_injector([spec], plant_kind="nominal").names == ()


# ---------------------------------------------------------------- cost


def test_apply_sensors_cost_with_three_faults():
    inj = make_injector(NOISY)
    inj.reset(np.random.default_rng(0))
    y, out = Y.copy(), np.empty(4)
    n = 20000
    for k in range(200):  # warm-up
        inj.apply_sensors(k * 1e-3, y, out)
    t0 = time.perf_counter()
    for k in range(n):
        inj.apply_sensors(2.0 + k * 1e-3, y, out)  # all three active
    per_call = (time.perf_counter() - t0) / n
    print(f"\napply_sensors, 3 active faults (sine bias, 4-channel noise, delay): {per_call * 1e6:.2f} us/call")
    assert inj.active.all()
