"""Time profiles of fault signals.

A profile is the scalar fault signal f(t) of the papers (fa, fs, fp, ...)
before it is distributed over channels. ``make_profile(spec, where)`` builds
one from a TOML table; the result is a callable ``p(t) -> float`` of the
absolute simulation time, cheap enough to be evaluated at every control step.

Kinds and keys
--------------
step              value
ramp              slope [unit/s], offset = 0 (value at t0), t0 = 0;
                  offset + slope * (t - t0) for t >= t0, offset before t0
piecewise_linear  times (strictly increasing), values; linear in between,
                  held at the end values outside
sine              amplitude, exactly one of frequency_hz / omega [rad/s],
                  phase = 0 [rad], offset = 0, t0 = 0;
                  offset + amplitude * sin(omega * (t - t0) + phase)
exponential       value, tau > 0, t0 = 0;
                  value * (1 - exp(-(t - t0) / tau)) for t >= t0, else 0
pulse_train       amplitude, period > 0, duty in (0, 1], t0 = 0; amplitude
                  while t >= t0 and (t - t0) mod period < duty * period, else 0
expression        expr: a formula in t as the papers write it, "0.5*sin(10*t)"
piecewise         pieces = [{until = T1, expr = "..."}, ..., {expr = "..."}];
                  piece i applies for until_{i-1} <= t < until_i; a last piece
                  without ``until`` lasts forever, otherwise the profile is 0
                  after the last ``until``.

The piecewise kind is how the papers state their faults, e.g. seed 004
section 4 (fa = 0.5 sin(10 t) for t <= 10, -0.25 + 2 sin(t - 10) for
10 < t <= 16.3, 0 after) and seed 000 eq. (88)-(89). The papers' closed
intervals overlap at their end points; here every boundary belongs to the
later piece, which only matters on a measure-zero set of instants.

Expressions allow numbers, ``t``, ``pi``, ``+ - * / **``, unary minus,
parentheses and the functions sin cos tan exp log sqrt abs tanh sign. They are
parsed with :mod:`ast`, checked against that whitelist and compiled once into
a plain Python function over :mod:`math` (no numpy: a scalar numpy call costs
more than the arithmetic). ``**`` is evaluated by ``math.pow`` so that a negative base with a
fractional exponent is an error instead of a complex number.
"""

from __future__ import annotations

import ast
import math
from bisect import bisect_right
from typing import Any, Callable

import numpy as np

from mjfault.errors import ConfigError
from mjfault.spec import as_float, check_keys, get_float, get_float_list, get_str, is_number
from mjfault.limits import MAX_EXPRESSION_DEPTH, MAX_EXPRESSION_LENGTH, MAX_EXPRESSION_OPERATORS

__all__ = ["Profile", "make_profile", "compile_expression", "PROFILE_KINDS"]

# ---------------------------------------------------------------------------
# Expressions
# ---------------------------------------------------------------------------


def _sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x  # 0.0, -0.0 and NaN pass through, as numpy.sign does


_FUNCTIONS: dict[str, Callable[[float], float]] = {
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "exp": math.exp, "log": math.log,
    "sqrt": math.sqrt, "abs": math.fabs, "tanh": math.tanh, "sign": _sign,
}
_CONSTANTS = {"pi": math.pi}
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_UNARYOPS = {ast.USub: "-", ast.UAdd: "+"}
_ALLOWED_TEXT = "numbers, t, pi, + - * / **, unary -, parentheses, " + " ".join(_FUNCTIONS)
# Name of math.pow inside the compiled function; user names never reach it
# because every Name is checked against t / pi / _FUNCTIONS first.
_POW = "_pow"


def _reject(where: str, src: str, node: ast.AST, what: str) -> ConfigError:
    token = ast.get_source_segment(src, node) or type(node).__name__
    return ConfigError(f"{where}: expression {src!r}: {what} {token!r} is not allowed; allowed: {_ALLOWED_TEXT}")


class _Rewrite(ast.NodeTransformer):
    """Check every node against the whitelist and make it float-only."""

    def __init__(self, src: str, where: str):
        self.src, self.where = src, where

    def generic_visit(self, node):  # anything not handled below
        raise _reject(self.where, self.src, node, f"syntax {type(node).__name__}")

    def visit_Expression(self, node):
        node.body = self.visit(node.body)
        return node

    def visit_Constant(self, node):
        if not is_number(node.value):
            raise _reject(self.where, self.src, node, "literal")
        try:
            value = float(node.value)
        except OverflowError:  # an integer literal beyond a double's range
            value = math.inf
        if not math.isfinite(value):
            raise _reject(self.where, self.src, node, "non-finite literal")
        # Float literals keep every intermediate a float (2*3 would be int).
        return ast.copy_location(ast.Constant(value), node)

    def visit_Name(self, node):
        if node.id == "t":
            return node
        if node.id in _CONSTANTS:
            return ast.copy_location(ast.Constant(_CONSTANTS[node.id]), node)
        if node.id in _FUNCTIONS:
            raise _reject(self.where, self.src, node, "function used without a call:")
        raise _reject(self.where, self.src, node, "unknown name")

    def visit_BinOp(self, node):
        if type(node.op) not in _BINOPS:
            raise ConfigError(
                f"{self.where}: expression {self.src!r}: operator "
                f"'{ast.get_source_segment(self.src, node) or type(node.op).__name__}' "
                f"({type(node.op).__name__}) is not allowed; allowed: {_ALLOWED_TEXT}"
            )
        left, right = self.visit(node.left), self.visit(node.right)
        if isinstance(node.op, ast.Pow):
            call = ast.Call(func=ast.Name(_POW, ast.Load()), args=[left, right], keywords=[])
            return ast.copy_location(call, node)
        node.left, node.right = left, right
        return node

    def visit_UnaryOp(self, node):
        if type(node.op) not in _UNARYOPS:
            raise _reject(self.where, self.src, node, "unary operator in")
        node.operand = self.visit(node.operand)
        return node

    def visit_Call(self, node):
        if isinstance(node.func, ast.Attribute):
            raise _reject(self.where, self.src, node.func, "attribute access")
        if not isinstance(node.func, ast.Name):
            raise _reject(self.where, self.src, node.func, "call of")
        if node.func.id not in _FUNCTIONS:
            raise _reject(self.where, self.src, node.func, "unknown function")
        if node.keywords or len(node.args) != 1 or isinstance(node.args[0], ast.Starred):
            raise _reject(self.where, self.src, node, "call (functions take exactly one argument)")
        node.args = [self.visit(node.args[0])]
        return node

    def visit_Attribute(self, node):
        raise _reject(self.where, self.src, node, "attribute access")


def _bracket_depth(src: str) -> int:
    """How deep the brackets of a formula nest: checked before Python's parser sees it
    (deeply nested input makes the parser and the compiler recurse until RecursionError)."""
    depth = best = 0
    for ch in src:
        if ch in "([":
            depth += 1
            best = max(best, depth)
        elif ch in ")]":
            depth -= 1
    return best


def compile_expression(expr: Any, where: str) -> Callable[[float], float]:
    """Validate ``expr`` (a formula in t) and compile it to ``f(t) -> float``.

    Raises ConfigError naming the offending token for anything outside the
    whitelist, and for formulas longer than ``MAX_EXPRESSION_LENGTH`` characters,
    with brackets nested deeper than ``MAX_EXPRESSION_DEPTH`` or with more than
    ``MAX_EXPRESSION_OPERATORS`` operators. The
    returned function raises ConfigError (naming the formula and t) if it cannot
    be evaluated, e.g. ``log(t)`` at t = 0.
    """
    if not isinstance(expr, str) or not expr.strip():
        raise ConfigError(f"{where}: key 'expr' = {expr!r} must be a non-empty string (a formula in t)")
    src = expr.strip()
    if len(src) > MAX_EXPRESSION_LENGTH:
        raise ConfigError(f"{where}: key 'expr' has {len(src)} characters; allowed: at most "
                          f"{MAX_EXPRESSION_LENGTH}")
    operators, depth = sum(src.count(op) for op in "+-*/"), _bracket_depth(src)
    if depth > MAX_EXPRESSION_DEPTH or operators > MAX_EXPRESSION_OPERATORS:
        raise ConfigError(f"{where}: key 'expr' {src[:30]!r}... nests brackets {depth} deep "
                          f"with {operators} operators; allowed: at most {MAX_EXPRESSION_DEPTH} and "
                          f"{MAX_EXPRESSION_OPERATORS} (split it into a piecewise profile)")
    try:
        tree = ast.parse(src, mode="eval")
    except SyntaxError as e:
        raise ConfigError(
            f"{where}: expression {src!r} is not valid ({e.msg} at column {e.offset}); "
            "write products explicitly, e.g. 0.05*t"
        ) from None
    body = _Rewrite(src, where).visit(tree).body
    args = ast.arguments(posonlyargs=[], args=[ast.arg("t")], kwonlyargs=[], kw_defaults=[], defaults=[])
    lam = ast.Expression(ast.Lambda(args=args, body=body))
    ast.fix_missing_locations(lam)
    namespace = {"__builtins__": {}, _POW: math.pow, **_FUNCTIONS}
    fn = eval(compile(lam, f"<{where}>", "eval"), namespace)  # safe: every node whitelisted above

    def evaluate(t: float) -> float:
        try:
            return fn(t)
        except (ValueError, ZeroDivisionError, OverflowError, TypeError) as e:
            raise ConfigError(f"{where}: expression {src!r} cannot be evaluated at t = {t!r}: {e}") from None

    evaluate.expr = src  # type: ignore[attr-defined]
    return evaluate


# ---------------------------------------------------------------------------
# Profiles
# ---------------------------------------------------------------------------


class Profile:
    """A scalar fault signal f(t) of absolute time t [s]. Subclasses define __call__."""

    __slots__ = ("key",)  # what it was built from (make_profile): equal keys, equal signals
    kind = ""

    def __call__(self, t: float) -> float:  # pragma: no cover - interface
        raise NotImplementedError

    def sample(self, times, start: float = -math.inf, end: float = math.inf) -> np.ndarray:
        """f(t) at each of ``times`` (Python floats) with start <= t < end, 0 elsewhere (f is not
        evaluated there), read-only. The same calls as one per instant; remembered per key and
        grid, since the N runs of a batch (and the runs of a sweep) sample the same profiles."""
        key = getattr(self, "key", None)
        if key is not None:
            key = (key, start, end, len(times), hash(tuple(times)))
            hit = _SAMPLED.get(key)
            if hit is not None:
                return hit
        out = np.array([self(t) if start <= t < end else 0.0 for t in times], dtype=float)
        out.flags.writeable = False
        if key is not None:
            if len(_SAMPLED) >= 256:
                _SAMPLED.clear()
            _SAMPLED[key] = out
        return out


    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={getattr(self, k)!r}" for k in self.__slots__ if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"


_SAMPLED: dict = {}


class ShiftedProfile(Profile):
    """Another profile ``shift`` seconds later: f(t - shift) (a fault's ``shift``, which moves
    its onset without rewriting a shape that its formulas give in absolute time)."""

    __slots__ = ("inner", "shift")
    kind = "shifted"

    def __init__(self, inner: Profile, shift: float):
        self.inner, self.shift = inner, shift
        self.key = f"{getattr(inner, 'key', None)} shifted by {shift!r}"

    def __call__(self, t: float) -> float:
        return self.inner(t - self.shift)


class ScaledProfile(Profile):
    """Another profile times a factor: scale f(t) (a fault's ``scale``: a sampled size and sign on
    a shape a paper prints)."""

    __slots__ = ("inner", "factor")
    kind = "scaled"

    def __init__(self, inner: Profile, factor: float):
        self.inner, self.factor = inner, factor
        self.key = f"{getattr(inner, 'key', None)} scaled by {factor!r}"

    def __call__(self, t: float) -> float:
        return self.factor * self.inner(t)


class StepProfile(Profile):
    __slots__ = ("value",)
    kind = "step"

    def __init__(self, value: float):
        self.value = value

    def __call__(self, t: float) -> float:
        return self.value


class RampProfile(Profile):
    __slots__ = ("slope", "offset", "t0")
    kind = "ramp"

    def __init__(self, slope: float, offset: float, t0: float):
        self.slope, self.offset, self.t0 = slope, offset, t0

    def __call__(self, t: float) -> float:
        if t <= self.t0:
            return self.offset
        return self.offset + self.slope * (t - self.t0)


class PiecewiseLinearProfile(Profile):
    __slots__ = ("times", "values")
    kind = "piecewise_linear"

    def __init__(self, times: list[float], values: list[float]):
        self.times, self.values = times, values

    def __call__(self, t: float) -> float:
        times, values = self.times, self.values
        if t <= times[0]:
            return values[0]
        if t >= times[-1]:
            return values[-1]
        i = bisect_right(times, t)  # times[i-1] <= t < times[i]
        t0, t1 = times[i - 1], times[i]
        v0 = values[i - 1]
        return v0 + (values[i] - v0) * ((t - t0) / (t1 - t0))


class SineProfile(Profile):
    __slots__ = ("amplitude", "omega", "phase", "offset", "t0")
    kind = "sine"

    def __init__(self, amplitude, omega, phase, offset, t0):
        self.amplitude, self.omega, self.phase, self.offset, self.t0 = amplitude, omega, phase, offset, t0

    def __call__(self, t: float) -> float:
        return self.offset + self.amplitude * math.sin(self.omega * (t - self.t0) + self.phase)


class ExponentialProfile(Profile):
    __slots__ = ("value", "tau", "t0")
    kind = "exponential"

    def __init__(self, value, tau, t0):
        self.value, self.tau, self.t0 = value, tau, t0

    def __call__(self, t: float) -> float:
        if t < self.t0:
            return 0.0
        return self.value * (1.0 - math.exp(-(t - self.t0) / self.tau))


class PulseTrainProfile(Profile):
    __slots__ = ("amplitude", "period", "duty", "t0", "_on")
    kind = "pulse_train"

    def __init__(self, amplitude, period, duty, t0):
        self.amplitude, self.period, self.duty, self.t0 = amplitude, period, duty, t0
        self._on = duty * period

    def __call__(self, t: float) -> float:
        if t < self.t0 or (t - self.t0) % self.period >= self._on:
            return 0.0
        return self.amplitude


class ExpressionProfile(Profile):
    __slots__ = ("expr", "_fn")
    kind = "expression"

    def __init__(self, expr: str, where: str):
        self._fn = compile_expression(expr, where)
        self.expr = self._fn.expr

    def __call__(self, t: float) -> float:
        return self._fn(t)


def _constant(value: float) -> Callable[[float], float]:
    return lambda t: value


class PiecewiseProfile(Profile):
    __slots__ = ("untils", "exprs", "_fns")
    kind = "piecewise"

    def __init__(self, untils: list[float], exprs: list, fns: list):
        # len(fns) == len(untils) + 1: the last one applies after the last until.
        self.untils, self.exprs, self._fns = untils, exprs, fns

    def __call__(self, t: float) -> float:
        return self._fns[bisect_right(self.untils, t)](t)


def _make_piecewise(spec: dict, where: str) -> PiecewiseProfile:
    pieces = spec["pieces"]
    if not isinstance(pieces, list) or not pieces:
        raise ConfigError(f"{where}: key 'pieces' = {pieces!r} must be a non-empty list of "
                          "{until = <s>, expr = \"...\"} tables")
    untils: list[float] = []
    exprs: list = []
    fns: list = []
    for i, piece in enumerate(pieces):
        pwhere = f"{where}.pieces[{i}]"
        check_keys(piece, pwhere, {"until", "expr"}, required=("expr",))
        last = i == len(pieces) - 1
        if "until" in piece:
            until = as_float(piece["until"], "until", pwhere)
            if untils and until <= untils[-1]:
                raise ConfigError(f"{pwhere}: key 'until' = {piece['until']!r} must be greater than "
                                  f"the previous piece's until = {untils[-1]!r}")
            untils.append(until)
        elif not last:
            raise ConfigError(f"{pwhere}: missing key 'until' (only the last piece may omit it)")
        expr = piece["expr"]
        # A constant piece may be written as a number: expr = 0.53.
        if is_number(expr):
            fns.append(_constant(as_float(expr, "expr", pwhere)))
        else:
            fns.append(compile_expression(expr, pwhere))
        exprs.append(expr)
    if len(fns) == len(untils):  # the last piece is bounded: no fault afterwards
        fns.append(_constant(0.0))
    return PiecewiseProfile(untils, exprs, fns)


_KEYS: dict[str, tuple[set[str], tuple[str, ...]]] = {
    "step": ({"value"}, ("value",)),
    "ramp": ({"slope", "offset", "t0"}, ("slope",)),
    "piecewise_linear": ({"times", "values"}, ("times", "values")),
    "sine": ({"amplitude", "frequency_hz", "omega", "phase", "offset", "t0"}, ("amplitude",)),
    "exponential": ({"value", "tau", "t0"}, ("value", "tau")),
    "pulse_train": ({"amplitude", "period", "duty", "t0"}, ("amplitude", "period", "duty")),
    "expression": ({"expr"}, ("expr",)),
    "piecewise": ({"pieces"}, ("pieces",)),
}
PROFILE_KINDS = tuple(_KEYS)


def make_profile(spec: Any, where: str) -> Profile:
    """Build a profile from its TOML table (see the module docstring for the kinds)."""
    profile = _make_profile(spec, where)
    profile.key = repr(spec)  # TOML data: its repr determines the profile
    return profile


def _make_profile(spec: Any, where: str) -> Profile:
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: must be a table with a 'kind' key, got {spec!r}")
    kind = get_str(spec, "kind", where, choices=PROFILE_KINDS)
    allowed, required = _KEYS[kind]
    check_keys(spec, where, allowed | {"kind"}, required)

    if kind == "step":
        return StepProfile(get_float(spec, "value", where))
    if kind == "ramp":
        return RampProfile(get_float(spec, "slope", where), get_float(spec, "offset", where, 0.0),
                           get_float(spec, "t0", where, 0.0))
    if kind == "piecewise_linear":
        times = get_float_list(spec, "times", where)
        values = get_float_list(spec, "values", where)
        if len(values) != len(times):
            raise ConfigError(f"{where}: key 'values' has {len(values)} entries but 'times' has "
                              f"{len(times)}: values = {spec['values']!r}")
        for i in range(1, len(times)):
            if times[i] <= times[i - 1]:
                raise ConfigError(f"{where}: key 'times' = {spec['times']!r} must be strictly "
                                  f"increasing (times[{i}] = {times[i]!r} <= times[{i - 1}] = {times[i - 1]!r})")
        return PiecewiseLinearProfile(times, values)
    if kind == "sine":
        if ("frequency_hz" in spec) == ("omega" in spec):
            raise ConfigError(f"{where}: give exactly one of 'frequency_hz' [Hz] and 'omega' [rad/s] "
                              f"(got frequency_hz = {spec.get('frequency_hz')!r}, omega = {spec.get('omega')!r})")
        if "omega" in spec:
            omega = get_float(spec, "omega", where, lo=0.0, lo_open=True)
        else:
            omega = 2.0 * math.pi * get_float(spec, "frequency_hz", where, lo=0.0, lo_open=True)
        return SineProfile(get_float(spec, "amplitude", where), omega, get_float(spec, "phase", where, 0.0),
                           get_float(spec, "offset", where, 0.0), get_float(spec, "t0", where, 0.0))
    if kind == "exponential":
        return ExponentialProfile(get_float(spec, "value", where),
                                  get_float(spec, "tau", where, lo=0.0, lo_open=True),
                                  get_float(spec, "t0", where, 0.0))
    if kind == "pulse_train":
        return PulseTrainProfile(get_float(spec, "amplitude", where),
                                 get_float(spec, "period", where, lo=0.0, lo_open=True),
                                 get_float(spec, "duty", where, lo=0.0, lo_open=True, hi=1.0),
                                 get_float(spec, "t0", where, 0.0))
    if kind == "expression":
        return ExpressionProfile(spec["expr"], where)
    return _make_piecewise(spec, where)
