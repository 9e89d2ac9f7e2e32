r"""Seed 003's composite observer: fault diagnosis observer (2) + disturbance observer (7)-(8).

Both observers read the measured state x (deviations from the trim, the
paper's units) and the elevator command u (deviation from the trim
deflection):

.. math::

    \hat F &= v - L_1 x, &
    \dot v &= L_1 B_1 \hat F + L_1 (A x + B_1 u + B_2 \hat d) \quad (2) \\
    \hat w &= r - L_2 x, \quad \hat d = V \hat w, &
    \dot r &= (W + L_2 B_2 V)\hat w + L_2 (A x + B_1 u + B_1 \hat F) \quad (7), (8)

(signs reconstructed from the error systems (3) and (9), which they produce
exactly: :math:`\dot e_F = L_1 B_1 e_F - L_1 B_2 e_d - \dot F`,
:math:`\dot e_w = (W + L_2 B_2 V) e_w - L_2 B_1 e_F`). The printed (2) reads
":math:`\dot v = L_1 B_1 v - L_1 x + L_1 A x + B_1 u + B_2 \hat d`": with
:math:`\hat F = v - L_1 x` the first two terms are :math:`L_1 B_1 \hat F`.

Eliminating :math:`\hat F, \hat w`, the auxiliary state z = (v, r) obeys one
linear ODE :math:`\dot z = A_z z + B_x x + B_u u`, where :math:`A_z` is the
coupled error matrix (10) up to the sign change diag(I, -I). It is
discretised exactly at the control period with the measurement x linear
between samples (first-order hold: x is known at both ends of the interval)
and u held (the plant's zero-order hold): one 3x3 matrix-vector product per
step plus the input terms.

Residual ``|F̂|`` (the fault estimate's magnitude) for detection.
"""

from __future__ import annotations

import numpy as np

from mjfault.design_models.uav_longitudinal import (DISTURBANCE_INPUT, STATE_NAMES, design_model, design_variant,
                                                     model_parameters, trim)
from mjfault.errors import ConfigError
from mjfault.linear import discretize
from mjfault.kernels import matvec
from mjfault.observers.base import (Estimate, EstimateRows, RowBacked, design_units, register_observer, row_form_of,
                                    require_input, spec_number)

__all__ = ["CompositeObserver"]


class CompositeObserver(RowBacked):
    """FDO (2) + DO (7)-(8) on a :class:`~mjfault.synthesis.uav_composite.CompositeDesign`.

    Parameters
    ----------
    design : the rechecked design (L1, L2 and the model A, B1, B2, W, V).
    control_dt : the control period [s].
    x_trim, u_trim : the operating point the design model (26) is linearised
        at, subtracted from the measurement and the command.
    output_indices : where the design model's states sit in the measurement y.
    input_index : where the elevator command sits in u.
    fault_name, disturbance_name : the scenario's names of F and d.
    nx_plant : length of the plant's state vector (xhat is NaN: the state
        is measured, not estimated).
    """

    def __init__(self, design, control_dt: float, x_trim, u_trim: float, output_indices,
                 input_index: int, fault_name: str = "F", disturbance_name: str = "d",
                 nx_plant: int = 4):
        self.design = design
        if not control_dt > 0:
            raise ConfigError(f"CompositeObserver: control_dt = {control_dt!r}; must be > 0")
        A, B1, B2, W, V = design.A, design.B1, design.B2, design.W, design.V
        L1, L2 = design.gains["L1"], design.gains["L2"]
        n, m1 = B1.shape
        q = W.shape[0]
        if B1.shape[1] != 1 or V.shape[0] != 1:
            raise ConfigError("CompositeObserver: one fault and one disturbance channel (seed 003, section 5)")
        self.fault_names = (fault_name,)
        self.disturbance_names = (disturbance_name,)
        self.residual_names = (fault_name,)
        self.estimated_states = ()
        Wc = W + L2 @ B2 @ V
        Az = np.block([[L1 @ B1, L1 @ B2 @ V], [L2 @ B1, Wc]])
        Bx = np.vstack([L1 @ A - L1 @ B1 @ L1 - L1 @ B2 @ V @ L2,
                        L2 @ A - Wc @ L2 - L2 @ B1 @ L1])
        Bu = np.vstack([L1 @ B1, L2 @ B1])
        nz = m1 + q
        h = float(control_dt)
        # exact: the measured state x linear between its samples, u held
        Phi, Gu, Gx, Gd = discretize(Az, h, zoh=Bu, foh=Bx)
        self._Phi = Phi
        self._G0 = Gx - Gd  # multiplies x_{k-1}
        self._G1 = Gd  # multiplies x_k
        self._Gu = Gu[:, 0]
        self._L1 = L1[0]
        self._L2 = L2
        self._V = V[0]
        self._x_trim = np.asarray(x_trim, dtype=float)
        self._u_trim = float(u_trim)
        self._out = np.asarray(output_indices, dtype=int)
        self._iu = int(input_index)
        self._nz, self._n, self._q, self._nx = nz, n, q, int(nx_plant)
        self._fault, self._dist = fault_name, disturbance_name
        self._rows = CompositeRows([self])
        self.xhat = self._rows.xhat[0]
        self.est = Estimate(xhat=self.xhat, faults={fault_name: 0.0},
                            disturbances={disturbance_name: 0.0}, residuals={fault_name: 0.0})

    def _fill(self) -> Estimate:
        rows, e = self._rows, self.est
        e.faults[self._fault] = rows.F.item(0)
        e.disturbances[self._dist] = rows.d.item(0)
        e.residuals[self._fault] = rows.res.item(0)
        return e

    def reset(self, t0: float, y0) -> Estimate:
        """F̂ = 0 and ŵ = 0 at t0: v = L1 x0, r = L2 x0."""
        self._rows.reset(t0, np.asarray(y0, dtype=float).reshape(1, -1))
        return self._fill()


@row_form_of(CompositeObserver)
class CompositeRows:
    """The FDO/DO step and estimates over rows of runs: the single observer is its own row
    (N = 1), a batch stacks the runs' (mjfault.kernels)."""

    def __init__(self, observers):
        o0 = observers[0]
        shape = ("_nz", "_n", "_q", "_nx", "_iu", "_fault", "_dist")
        if any(getattr(o, k) != getattr(o0, k) for o in observers for k in shape) or \
                any(not np.array_equal(o._out, o0._out) for o in observers):
            raise ConfigError("CompositeObserver rows: the runs' observers differ in structure")
        N, n, q = len(observers), o0._n, o0._q
        st = lambda k: np.stack([getattr(o, k) for o in observers])  # noqa: E731
        self.Phi, self.G0, self.G1, self.L2, self.x_trim = st("_Phi"), st("_G0"), st("_G1"), st("_L2"), st("_x_trim")
        self.Gu = st("_Gu")
        self.L1, self.V = st("_L1")[:, None, :], st("_V")[:, None, :]  # (N, 1, n), (N, 1, q)
        self.u_trim = np.array([o._u_trim for o in observers])
        self.out, self.iu = o0._out, o0._iu
        self.z, self.a, self.b = np.zeros((N, o0._nz)), np.zeros((N, o0._nz)), np.zeros((N, o0._nz))
        self.x, self.x_prev = np.zeros((N, n)), np.zeros((N, n))
        self.what, self.l2x, self.one = np.zeros((N, q)), np.zeros((N, q)), np.zeros((N, 1))
        self.F, self.d, self.res = np.zeros(N), np.zeros(N), np.zeros(N)
        self.xhat = np.full((N, o0._nx), np.nan)  # the state is measured, not estimated
        self.est = EstimateRows(xhat=self.xhat, faults={o0._fault: self.F}, disturbances={o0._dist: self.d},
                                residuals={o0._fault: self.res})

    def _measure(self, y) -> None:
        np.subtract(y[:, self.out], self.x_trim, out=self.x)

    def _publish(self) -> EstimateRows:
        matvec(self.L1, self.x, self.one)
        np.subtract(self.z[:, 0], self.one[:, 0], out=self.F)
        matvec(self.L2, self.x, self.l2x)
        np.subtract(self.z[:, 1:], self.l2x, out=self.what)
        matvec(self.V, self.what, self.one)
        self.d[:] = self.one[:, 0]
        np.abs(self.F, out=self.res)
        return self.est

    def reset(self, t0: float, y) -> EstimateRows:
        self._measure(y)
        matvec(self.L1, self.x, self.one)
        self.z[:, 0] = self.one[:, 0]
        matvec(self.L2, self.x, self.l2x)
        self.z[:, 1:] = self.l2x
        self.x_prev[:] = self.x
        return self._publish()

    def update(self, t: float, u, y) -> EstimateRows:
        self._measure(y)
        du = u[:, self.iu] - self.u_trim
        matvec(self.Phi, self.z, self.a)
        matvec(self.G0, self.x_prev, self.b)
        self.a += self.b
        matvec(self.G1, self.x, self.b)
        self.a += self.b
        np.add(self.a, self.Gu * du[:, None], out=self.z)
        self.x_prev[:] = self.x
        return self._publish()


# -- scenario tables ---------------------------------------------------------------------------

def uav_composite_design(model: int, decay: float, dm=None):
    """The LMI design (memoised and cached by ``synthesis.common.lmi_design``) on the paper's
    (26), or on ``dm`` (an identified one); the ``uav_smc`` controller uses the same one."""
    from mjfault.synthesis.uav_composite import design_uav_composite

    m, p = design_model(model) if dm is None else dm, model_parameters(model)
    return design_uav_composite(m, lambda0=p["lambda0"], lambda1=p["lambda1"],
                                lambda2=p["lambda2"], gamma=p["gamma"], eta=p["eta"], decay=decay,
                                sliding_decay=p["sliding_decay"])


def _model(spec: dict, where: str) -> int:
    model = spec.get("model", 1)
    if isinstance(model, bool) or model not in (1, 2):
        raise ConfigError(f"{where}: key 'model' = {model!r}; allowed: 1, 2 (seed 003 section 5)")
    return int(model)


DESIGN_MODELS = ("paper", "identified")


def _design_model(spec: dict, where: str, model: int, identify):
    """The (26) the design is solved on: the paper's, or the plant's own linearization."""
    source = spec.get("design_model", "paper")
    if source not in DESIGN_MODELS:
        raise ConfigError(f"{where}: key 'design_model' = {source!r}; allowed: {', '.join(DESIGN_MODELS)}")
    if source == "paper":
        return source, None
    if identify is None:
        raise ConfigError(f"{where}: design_model = 'identified' needs the plant (a scenario run)")
    return source, identify("seed003", model=model)


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    variant = design_variant(spec.get("design", "auto"), plant_kind, where)
    model = _model(spec, where)
    source, dm = _design_model(spec, where, model, identify)
    return (variant if source == "paper" else f"{variant}, identified"), uav_composite_design(
        model, spec_number(spec, "decay", model_parameters(model)["decay"], where), dm)


@register_observer("uav_fdo_do", plant="uav_longitudinal",
                   keys={"model", "decay", "fault", "disturbance", "design_model"}, design=_design)
def _build(spec: dict, where: str, context) -> CompositeObserver:
    """``model`` = 1 | 2 (section 5's W, V and lambda, gamma, eta), ``decay`` (the observers'
    decay rate added to LMIs (11), (15); default 4 /s), ``fault`` / ``disturbance`` (the
    scenario's names of F and d, default "F", "d"), ``design_model`` = "paper" (the printed (26))
    | "identified" (A and B1 from the unperturbed true plant's linearization at the trim, B2, W,
    V as printed: separates the method's error from the model's)."""
    elevator = require_input(context, "elevator", where)
    variant = design_variant(spec.get("design", "auto"), context.plant_kind, where)
    model = _model(spec, where)
    decay = spec_number(spec, "decay", model_parameters(model)["decay"], where)
    names = {}
    for key, default in (("fault", "F"), ("disturbance", "d")):
        names[key] = spec.get(key, default)
        if not isinstance(names[key], str) or not names[key] or "/" in names[key]:
            raise ConfigError(f"{where}: key {key!r} = {names[key]!r}: expected a name without '/'")
    missing = [n for n in STATE_NAMES if n not in context.output_names]
    if missing:
        raise ConfigError(f"{where}: the observers of seed 003 measure the full state; the plant has no "
                          f"output(s) {', '.join(missing)}")
    source, dm = _design_model(spec, where, model, context.identify)
    tr = trim()
    observer = CompositeObserver(
        uav_composite_design(model, decay, dm), context.control_dt, tr.x_paper, tr.u_paper[1],
        [context.output_names.index(n) for n in STATE_NAMES], elevator,
        fault_name=names["fault"], disturbance_name=names["disturbance"],
        nx_plant=len(context.state_names))
    observer.design_variant = variant
    observer.units = design_units((dm or design_model(model)).linear,
                                  {names["fault"]: "F", names["disturbance"]: DISTURBANCE_INPUT})
    # the controller must use the same design
    observer.model, observer.decay, observer.design_model = model, decay, source
    return observer
