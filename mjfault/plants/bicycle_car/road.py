"""The road: a centre line sampled by arc length, and the vision outputs (psi_L, y_L) of seed 001."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from mjfault.design_models.vehicle import positive_or_none
from mjfault.errors import ConfigError
from mjfault.limits import MAX_ROAD_SAMPLES
from ..kernels import physics_kernel

__all__ = ['Road', 'straight_road', 'double_lane_change', 'ROADS', 'make_road', 'vision_outputs']

# --- road --------------------------------------------------------------------------------------
class Road:
    r"""A centreline (x, y, heading, curvature) along arc length s, tabulated every ``ds``.

    Built from a graph y = f(x) (x increasing) with its first and second
    derivatives: heading :math:`\theta = \arctan f'`, curvature
    :math:`\kappa = f''/(1 + f'^2)^{3/2}` evaluated exactly at the nodes;
    between nodes the position is the cubic Hermite curve through the node
    positions and tangents (error O(ds^4)), heading and curvature are linear.
    Beyond the ends the road continues straight along the end heading.
    ``rho_ref`` of seed 001 is :meth:`curvature`.
    """

    def __init__(self, name: str, f, df, d2f, x0: float, x1: float, ds: float = 0.1):
        where = f"Road {name!r}"
        ds = positive_or_none(ds, "ds", where, allow_none=False)
        if not x1 > x0:
            raise ConfigError(f"{where}: x1 = {x1!r} must be > x0 = {x0!r}")
        # the fine grid is 20 samples per ds: refuse a table that would not fit in memory
        n_est = (x1 - x0) / ds * 20.0
        if not n_est <= MAX_ROAD_SAMPLES:
            raise ConfigError(f"{where}: key 'ds' = {ds!r} over {x1 - x0:g} m needs {n_est:.3g} "
                              f"samples; allowed: at most {MAX_ROAD_SAMPLES:.0e} (ds >= "
                              f"{(x1 - x0) * 20.0 / MAX_ROAD_SAMPLES:.3g} m)")
        self.name = name
        # arc length of the graph on a fine grid (trapezoid of sqrt(1 + f'^2), dx = ds / 20)
        n_fine = int(math.ceil((x1 - x0) / (ds / 20.0))) + 1
        xf = np.linspace(x0, x1, n_fine)
        g = np.sqrt(1.0 + np.array([df(v) for v in xf]) ** 2)
        sf = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(xf))])
        n = int(sf[-1] // ds) + 1
        s = np.arange(n) * ds
        xs = np.interp(s, sf, xf)
        slope = np.array([df(v) for v in xs])
        curv2 = np.array([d2f(v) for v in xs])
        self.ds = ds
        self.s = s
        self.x = xs
        self.y = np.array([f(v) for v in xs])
        self.heading = np.arctan(slope)
        self.curvature = curv2 / (1.0 + slope * slope) ** 1.5
        self.length = float(s[-1])
        self._n = n
        # the tables of the compiled road functions (_at, _project, _vision), one copy of each
        self.table = (self.x, self.y, self.heading, self.curvature, np.cos(self.heading),
                      np.sin(self.heading), float(ds), n, self.length)

    def __repr__(self) -> str:
        return f"Road({self.name!r}, length={self.length:.1f} m, ds={self.ds})"

    def at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, heading, curvature) at arc length s [m] (the compiled ``_at``)."""
        return _at(*self.table, float(s))

    def curvature_at(self, s: float) -> float:
        """rho_ref(s) [1/m] (0 beyond the ends)."""
        return _curvature(self.curvature, self.ds, self._n, self.length, float(s))

    def project(self, px: float, py: float, s_guess: float | None = None) -> tuple[float, float]:
        """(s, e) of the point nearest to (px, py): arc length and signed offset (positive left).

        Newton on the orthogonality condition from ``s_guess`` (default: the
        nearest node).
        """
        s = _nearest(self.x, self.y, float(px), float(py)) * self.ds if s_guess is None else float(s_guess)
        return _project(*self.table, float(px), float(py), s)


def straight_road(length: float = 3000.0, ds: float = 0.5) -> Road:
    """The x axis from x = 0 (heading 0, curvature 0)."""
    return Road("straight", lambda x: 0.0, lambda x: 0.0, lambda x: 0.0, 0.0, length, ds)


def double_lane_change(offset: float = 3.5, start: float = 50.0, entry: float = 15.0,
                       change: float = 30.0, middle: float = 25.0, back: float = 25.0,
                       tail: float = 300.0, ds: float = 0.1, name: str = "double_lane_change") -> Road:
    r"""A double lane change: straight, lane change left by ``offset``, straight, back, straight.

    Defaults are the section lengths of ISO 3888-1 (section 1 ``entry`` 15 m,
    2 ``change`` 30 m, 3 ``middle`` 25 m, 4 ``back`` 25 m, then sections 5-6
    (30 m) and more straight in ``tail``), the 3.5 m lateral offset put on the
    centreline (the lane widths, which depend on the vehicle width, are not
    modelled), after ``start`` metres of straight run-in. Each transition of
    length L is a cycloid, continuous in curvature:

    .. math::

        y = h\left(\xi - \frac{\sin 2\pi\xi}{2\pi}\right),\quad \xi = \frac{x - x_0}{L},
        \qquad \max|y''| = \frac{2\pi h}{L^2}

    (seed 001 prints no path; at 20 m/s the ISO transition needs up to
    V^2 2 pi h / L^2 = 9.8 m/s^2: stretch ``change``/``back`` for a milder test).
    """
    where = f"double_lane_change({name!r})"
    h = float(offset)
    if not math.isfinite(h):
        raise ConfigError(f"{where}: offset = {offset!r}; allowed: a finite number [m]")
    for key, v in (("entry", entry), ("change", change), ("middle", middle), ("back", back)):
        positive_or_none(v, key, where, allow_none=False)
    if not (float(start) >= 0.0 and float(tail) >= 0.0):
        raise ConfigError(f"{where}: start = {start!r}, tail = {tail!r}; allowed: >= 0 [m]")
    x1 = start + entry
    x2 = x1 + change
    x3 = x2 + middle
    x4 = x3 + back
    tp = 2.0 * math.pi

    def ramp(x, x0, L, sign):  # (y, y', y'') of one transition
        if x <= x0:
            return 0.0, 0.0, 0.0
        if x >= x0 + L:
            return sign * h, 0.0, 0.0
        xi = (x - x0) / L
        return (sign * h * (xi - math.sin(tp * xi) / tp), sign * h / L * (1.0 - math.cos(tp * xi)),
                sign * h / (L * L) * tp * math.sin(tp * xi))

    def f(x):
        return ramp(x, x1, change, 1.0)[0] + ramp(x, x3, back, -1.0)[0]

    def df(x):
        return ramp(x, x1, change, 1.0)[1] + ramp(x, x3, back, -1.0)[1]

    def d2f(x):
        return ramp(x, x1, change, 1.0)[2] + ramp(x, x3, back, -1.0)[2]

    return Road(name, f, df, d2f, 0.0, x4 + tail, ds)


ROADS = {"straight": straight_road, "double_lane_change": double_lane_change}


def make_road(road, where: str) -> Road:
    """A Road, one by name ('straight', 'double_lane_change' with ISO 3888-1 defaults), or a
    table ``{name = ..., <the builder's keyword options>}``, e.g.
    ``{name = "double_lane_change", change = 60.0, back = 60.0}`` (scenario ``plant_options.road``)."""
    import inspect

    if isinstance(road, Road):
        return road
    if isinstance(road, dict):
        options = dict(road)
        name = options.pop("name", None)
        if not isinstance(name, str) or name not in ROADS:
            raise ConfigError(f"{where}: road.name = {name!r}; allowed: {', '.join(map(repr, ROADS))}")
        builder = ROADS[name]
        allowed = [p for p in inspect.signature(builder).parameters if p != "name"]
        unknown = sorted(set(options) - set(allowed))
        if unknown:
            raise ConfigError(f"{where}: road.{unknown[0]} is not an option of road {name!r}; "
                              f"allowed: {', '.join(allowed)}")
        for key, value in options.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{where}: road.{key} = {value!r}; allowed: a number [m]")
        return _built(name, tuple(sorted(options.items())))
    if not isinstance(road, str) or road not in ROADS:
        raise ConfigError(f"{where}: road = {road!r}; allowed: {', '.join(map(repr, ROADS))} or a Road "
                          "(or a table {name = ..., options})")
    return _built(road, ())


@lru_cache(maxsize=32)
def _built(name: str, options: tuple) -> Road:
    """A road is read-only once built, so the plants of a batch (and the runs of one process)
    share one: the tables take ~0.1 s to build."""
    return ROADS[name](**dict(options))


@physics_kernel
def _at(x, y, th, k, c, sn, ds, n, length, s):
    """Road.at, compiled (the same operations in the same order)."""
    if s <= 0.0 or s >= length:
        i = 0 if s <= 0.0 else n - 1
        d = s - i * ds
        return (x[i] + d * c[i], y[i] + d * sn[i], th[i], 0.0 if d != 0.0 else k[i])
    i = int(s / ds)
    if i >= n - 1:
        i = n - 2
    t = s / ds - i
    t2, t3 = t * t, t * t * t
    h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2
    j = i + 1
    px = h00 * x[i] + h10 * ds * c[i] + h01 * x[j] + h11 * ds * c[j]
    py = h00 * y[i] + h10 * ds * sn[i] + h01 * y[j] + h11 * ds * sn[j]
    return px, py, th[i] + t * (th[j] - th[i]), k[i] + t * (k[j] - k[i])


@physics_kernel
def _project(x, y, th, k, c, sn, ds, n, length, px, py, s):
    """Road.project from the guess s, compiled."""
    e = 0.0
    for _ in range(8):
        qx, qy, qth, kap = _at(x, y, th, k, c, sn, ds, n, length, s)
        cq, sq = math.cos(qth), math.sin(qth)
        dx, dy = px - qx, py - qy
        along, e = dx * cq + dy * sq, -dx * sq + dy * cq
        den = 1.0 - kap * e
        step = along / (den if den > 0.1 else 0.1)
        s += step
        if abs(step) < 1e-10:
            break
    return s, e


@physics_kernel
def _curvature(k, ds, n, length, s):
    """Road.curvature_at, compiled."""
    if s <= 0.0 or s >= length:
        return 0.0
    i = int(s / ds)
    if i >= n - 1:
        i = n - 2
    t = s / ds - i
    return k[i] + t * (k[i + 1] - k[i])


@physics_kernel
def _nearest(x, y, px, py):
    """The index of the node nearest to (px, py), the first of equals (numpy's argmin of the
    same squared distances)."""
    best, at = math.inf, 0
    for i in range(x.shape[0]):
        dx, dy = x[i] - px, y[i] - py
        d = dx * dx + dy * dy
        if d < best:
            best, at = d, i
    return at


@physics_kernel
def _vision(x, y, th, k, c, sn, ds, n, length, px, py, psi, look_ahead, s_guess):
    s, e = _project(x, y, th, k, c, sn, ds, n, length, px, py, s_guess)
    psi_l = (psi - _at(x, y, th, k, c, sn, ds, n, length, s)[2] + math.pi) % (2.0 * math.pi) - math.pi
    _, y_l = _project(x, y, th, k, c, sn, ds, n, length, px + look_ahead * math.cos(psi),
                      py + look_ahead * math.sin(psi), s + look_ahead)
    return y_l, psi_l, s, e


def vision_outputs(road: Road, x: float, y: float, psi: float, look_ahead: float,
                   s_guess: float | None = None) -> tuple[float, float, float, float]:
    r"""(y_L, psi_L, s, e): seed 001's vision outputs (eqs. 2-3) for a CG at (x, y) heading psi.

    ``psi_L = psi - theta(s)`` with s the arc length of the CG's projection;
    ``y_L`` the signed distance (positive left) of the look-ahead point
    :math:`(x, y) + l_s(\cos\psi, \sin\psi)` from the centreline; ``e`` the
    CG's own offset. To first order :math:`y_L = e + l_s\psi_L`, and
    :math:`\dot\psi_L = r - V\rho_{ref}`, :math:`\dot y_L = V\beta + l_s r +
    V\psi_L - l_s V \rho_{ref}` (eqs. 2-3).
    """
    if s_guess is None:  # the nearest node, as Road.project starts
        s_guess = int(np.argmin((road.x - x) ** 2 + (road.y - y) ** 2)) * road.ds
    return _vision(*road.table, float(x), float(y), float(psi), float(look_ahead), float(s_guess))


