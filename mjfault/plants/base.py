"""The plant interface, and its MuJoCo implementation.

A plant is what the runner steps: it holds the true state, takes the applied
inputs with a zero-order hold over ``nsteps`` physics steps, and exposes its
clean sensor values. Two implementations share the interface:

* :class:`MujocoPlant` (this module): an MJCF model stepped by MuJoCo, read
  and written by *name* (joints, actuators, sensors), resolved once at
  construction into index arrays so the hot path only touches cached numpy
  views of ``mjData``.
* :class:`mjfault.plants.nominal.NominalPlant`: the paper's own ODE.

Plant-specific classes (one module per plant) declare their names as class
attributes and add ``disturbances()`` and, where MuJoCo alone is not enough,
``custom_physics()``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from os import PathLike

import mujoco
import numpy as np

from mjfault.errors import ConfigError, SimulationDiverged
from mjfault.kernels import gather
from mjfault.kinds import PLANT_KINDS
from mjfault.linear import LinearModel, signals
from mjfault.plants import mjc
from mjfault.plants.kernels import gather_state, new_params
from mjfault.registry import Registry

__all__ = ["Plant", "MujocoPlant", "PARAMETER_ELEMENTS", "PLANT_CLASSES", "check_physics_dt", "plants", "register_plant"]

# element -> (mjtObj used to resolve the target name, prefix of the mjModel arrays)
_MODEL_ARRAYS = {
    "joint": (mujoco.mjtObj.mjOBJ_JOINT, "jnt_"),
    "dof": (mujoco.mjtObj.mjOBJ_JOINT, "dof_"),  # dof fields addressed by their joint's name
    "body": (mujoco.mjtObj.mjOBJ_BODY, "body_"),
    "geom": (mujoco.mjtObj.mjOBJ_GEOM, "geom_"),
    "actuator": (mujoco.mjtObj.mjOBJ_ACTUATOR, "actuator_"),
    "tendon": (mujoco.mjtObj.mjOBJ_TENDON, "tendon_"),
}
PARAMETER_ELEMENTS = (*_MODEL_ARRAYS, "numeric", "option")
# mjOption fields a parameter fault may not touch: the step is the runner's
# business (physics_dt), the others are enums/flags, not physical parameters.
_OPTION_FORBIDDEN = {"timestep", "integrator", "cone", "jacobian", "solver",
                     "disableflags", "enableflags", "disableactuator"}
# Fields whose change can make a body compiled as simple (``body_simple``: its mass matrix
# diagonal, rebuilt from dof_M0) no longer simple; mj_setConst does not recompute that flag.
_SIMPLE_FRAME_FIELDS = frozenset({("body", "pos"), ("body", "quat"), ("body", "ipos"),
                                  ("body", "iquat"), ("joint", "pos"), ("joint", "axis")})
_STATE_FIELDS = ("qpos", "qvel", "act")
_WARNING_NAMES = tuple(mujoco.mjtWarning(i).name for i in range(mujoco.mjtWarning.mjNWARNING))


def _silent_warning(message: str) -> None:
    """MuJoCo's default handler prints to stdout and appends to MUJOCO_LOG.TXT in
    the working directory; every warning is read from ``data.warning`` and
    reported as SimulationDiverged instead."""


if mujoco.get_mju_user_warning() is None:  # leave a handler the user installed alone
    mujoco.set_mju_user_warning(_silent_warning)


def check_physics_dt(physics_dt, where: str) -> float:
    """``physics_dt`` as a float, or ConfigError unless it is finite and > 0."""
    try:
        value = float(physics_dt)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: physics_dt = {physics_dt!r} is not a number") from None
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f"{where}: physics_dt = {physics_dt!r}; allowed: a finite number > 0 [s]")
    return value


# (plant name, kind) -> class; filled by register_plant where each class is defined
PLANT_CLASSES = Registry("plant", "mjfault.plants")


def register_plant(name: str):
    """Class decorator: ``cls`` is plant ``name`` of its ``kind`` ("mujoco" or "nominal")."""
    def register(cls):
        if cls.kind not in PLANT_KINDS:
            raise ValueError(f"{cls.__name__}.kind = {cls.kind!r}; allowed: {', '.join(PLANT_KINDS)}")
        PLANT_CLASSES.add((name, cls.kind), cls)
        cls.plant_name = name
        return cls

    return register


def plants() -> dict[str, dict[str, type]]:
    """plant name -> {kind: class} of every registered plant, the built-in ones loaded first."""
    out: dict[str, dict[str, type]] = {}
    for (name, kind), cls in PLANT_CLASSES.load().items():
        out.setdefault(name, {})[kind] = cls
    return out


class Plant(ABC):
    """What the runner, the fault injector and the gymnasium env rely on.

    To implement (abstract): ``time``, ``reset``, ``state``, ``outputs``, ``advance``,
    ``get_parameter``, ``set_parameter``, ``linearize``; declare ``state_names``,
    ``input_names``, ``output_names``, ``units`` (every name's unit) and, if a scenario may
    drive them, ``disturbance_inputs`` with ``set_disturbance_inputs``. Optional:
    ``disturbances()`` (true values the design model leaves out), ``initial_state``.
    :class:`MujocoPlant` and :class:`~mjfault.plants.nominal.NominalPlant` implement all of it
    for an MJCF file or an ODE; register the class with :func:`register_plant`.

    State, input and output vectors are ordered as ``state_names``,
    ``input_names`` and ``output_names``. Methods that fill ``out`` write into
    the caller's preallocated array (no allocation on the hot path).
    ``reset`` restores the state only: parameters changed with
    ``set_parameter`` stay changed (the parameter faults restore them).
    """

    kind: str = ""
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    # exogenous inputs a scenario's [[disturbances]] may drive (mjfault.disturbances)
    disturbance_inputs: tuple[str, ...] = ()
    # inputs that are no actuator: where an actuator fault enters a paper's model (its E or F
    # column), held at 0 by every controller; an outside controller (the gymnasium envs) does
    # not command them
    fault_inputs: tuple[str, ...] = ()
    # name -> unit of every state, input, output and disturbance input (LinearModel's units)
    units: dict[str, str] = {}
    physics_dt: float = 0.0
    # the inputs that hold the plant at its operating point (linearize's default u0)
    u_operating_point: np.ndarray
    # what linearize() leaves out on purpose, so that its A is not the step map's ("": nothing)
    linearization_excludes: str = ""
    # name -> mjfault.mismatch.Knob: the scenario's [mismatch] table (documented in the model README)
    mismatch_knobs: dict = {}
    # knob -> why this instance's model cannot feel it (set by a plant whose options decide
    # that, e.g. a tyre model without the road's friction): such a knob is refused, not run
    inert_knobs: dict[str, str] = {}

    def input_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of each input, ``input_names`` order: the range the plant clamps a
        command to (-inf, inf where it clamps none)."""
        n = len(self.input_names)
        return np.full(n, -np.inf), np.full(n, np.inf)

    @property
    @abstractmethod
    def time(self) -> float:
        """Simulated time [s] since the last reset."""

    @abstractmethod
    def reset(self, x0: np.ndarray | None = None) -> None:
        """Go to ``x0`` (state_names order) or, if None, to the operating point; time = 0."""

    @abstractmethod
    def state(self, out: np.ndarray) -> None:
        """The true state, in state_names order, into ``out``."""

    @abstractmethod
    def outputs(self, out: np.ndarray) -> None:
        """Clean sensor values at the current state (before any sensor fault)."""

    @abstractmethod
    def advance(self, u: np.ndarray, nsteps: int) -> None:
        """Hold ``u`` (input_names order) for ``nsteps`` physics steps."""

    @abstractmethod
    def linearize(self, x0=None, u0=None, eps: float = 1e-6) -> LinearModel:
        """Continuous (A, B, C, D) at (x0, u0) (default the operating point), named."""

    def disturbances(self) -> dict[str, float]:
        """True values of the disturbances the design model leaves out.

        The dict is owned by the plant and overwritten at the next call.
        """
        return {}

    def initial_state(self, values, where: str) -> np.ndarray:
        """A state vector from a table ``{state name: value}``: the operating point
        with the named states replaced (a scenario's ``initial_state = {...}``)."""
        if not hasattr(values, "items"):
            raise ConfigError(f"{where}: initial_state = {values!r}: expected a table state name -> value")
        unknown = sorted(set(values) - set(self.state_names))
        if unknown:
            raise ConfigError(f"{where}: initial_state names unknown state {unknown[0]!r}; the plant's "
                              f"states: {', '.join(self.state_names)}")
        self.reset(None)
        x = np.zeros(len(self.state_names))
        self.state(x)
        for name, value in values.items():
            x[self.state_names.index(name)] = float(value)
        return self._state_vector(x, where)

    def set_disturbance_inputs(self, values: np.ndarray) -> None:
        """Hold ``values`` (``disturbance_inputs`` order) from the next physics step on."""
        if self.disturbance_inputs:  # pragma: no cover - a plant with inputs overrides this
            raise NotImplementedError
        raise ConfigError(f"{type(self).__name__} has no disturbance inputs")

    @abstractmethod
    def get_parameter(self, element: str, target: str | None, field: str) -> np.ndarray:
        """A model parameter (a parameter fault's target), or ConfigError naming what exists."""

    @abstractmethod
    def set_parameter(self, element: str, target: str | None, field: str, value) -> None:
        """Change a model parameter from the next physics step on; nothing changes on error."""

    def identified_design_model(self, kind: str, **params):
        """A paper's design model with the matrices this plant's own linearization gives at its
        operating point (``design_model = "identified"`` of an observer): ``kind`` names which
        paper's model. A plant that offers none says so."""
        raise ConfigError(f"{type(self).__name__}: no identified design model {kind!r} "
                          "(design_model = 'identified' is not available on this plant)")

    def linear_model(self, A, B, C, D) -> LinearModel:
        """(A, B, C, D) of ``linearize`` with the plant's names and units."""
        return LinearModel(A=A, B=B, C=C, D=D, states=signals(self.state_names, self.units),
                           inputs=signals(self.input_names, self.units),
                           outputs=signals(self.output_names, self.units))

    def _state_vector(self, x0, where: str) -> np.ndarray:
        """``x0`` checked against ``state_names``: a finite float vector of the right size."""
        try:
            x = np.array(x0, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: x0 = {x0!r} is not a vector of numbers") from None
        if x.shape[0] != len(self.state_names):
            raise ConfigError(f"{where}: x0 has {x.shape[0]} values; the plant has "
                              f"{len(self.state_names)} states ({', '.join(self.state_names)})")
        bad = [n for n, v in zip(self.state_names, x) if not math.isfinite(v)]
        if bad:
            raise ConfigError(f"{where}: x0 = {x.tolist()} is not finite in {', '.join(bad)}")
        return x


class MujocoPlant(Plant):
    """An MJCF model as the true plant.

    Subclasses declare, as class attributes,

    * ``state_spec``: ``(state_name, field, element_name)`` per state, field
      ``"qpos"`` / ``"qvel"`` of a named hinge or slide joint, or ``"act"`` of
      a named actuator with one activation;
    * ``input_names``: actuator names (ctrl order seen by the controller);
    * ``output_names``: sensor names, each of dimension 1;
    * ``keyframe``: the key ``reset(None)`` goes to (``"operating_point"``).

    Sensors: after ``mj_step`` ``data.sensordata`` belongs to the state
    *before* the last step (MuJoCo evaluates sensors inside the step's first
    ``mj_forward``). ``outputs()`` therefore runs ``mj_forward`` once, lazily,
    when the state changed since the last evaluation: one ``mj_forward`` a
    control period, a small part of the period's physics steps (the
    position+velocity stages with their sensors are no cheaper), and it never
    changes the trajectory (``mj_step`` recomputes the same quantities).

    Divergence: after every ``advance`` the final state gets MuJoCo's own
    checks (``mj_checkPos``/``mj_checkVel``: NaN, Inf or |value| > 1e10) and
    the warning counters are tested; act (which MuJoCo never checks) is
    tested for NaN/Inf. MuJoCo resets ``mjData`` when it
    meets a bad qpos/qvel/qacc, so ``advance`` keeps the state it started
    from (``mj_getState``, cheap next to a step) and on failure replays the interval one
    step at a time to report the exact time. This needs ``custom_physics`` to
    depend on ``mjData`` only (keep its integrator states in ``data.act`` or
    ``data.userdata``).
    """

    kind = "mujoco"
    # what a parameter fault's ``element`` may be; a plant with parameters of its own adds them
    parameter_elements: tuple[str, ...] = PARAMETER_ELEMENTS
    state_spec: tuple[tuple[str, str, str], ...] = ()
    keyframe: str = "operating_point"
    # the per-physics-step physics MuJoCo does not model, as a compiled kernel over a batch
    # axis (mjfault.plants.kernels; a staticmethod), its parameter row's length, and
    # kernel_index() for its model addresses
    physics_kernel = None
    kernel_param_count = 0
    # the same kernel and ``mj_step`` over a whole period in one compiled call
    # (mjfault.plants.mjc; a staticmethod calling ``advance_rows`` with physics_kernel)
    physics_advance = None

    def __init__(self, xml_path: str | PathLike, physics_dt: float | None = None):
        where = type(self).__name__
        if not isinstance(xml_path, (str, PathLike)) or not str(xml_path):
            raise ConfigError(f"{where}: key 'xml_path' = {xml_path!r}; allowed: the path of an MJCF file")
        try:
            self.model = model = mujoco.MjModel.from_xml_path(str(xml_path))
        except ValueError as exc:  # MuJoCo's XML errors span several lines: keep the first two
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()][:2]
            raise ConfigError(f"{where}: key 'xml_path' = {str(xml_path)!r}: not a loadable MJCF "
                              f"model ({'; '.join(lines)})") from None
        if physics_dt is not None:
            model.opt.timestep = check_physics_dt(physics_dt, where)
        self.physics_dt = float(model.opt.timestep)
        self.data = data = mujoco.MjData(model)
        self.xml_path = str(xml_path)

        self.state_names = tuple(name for name, _, _ in self.state_spec)
        nq, nv, na = model.nq, model.nv, model.na
        # The state is gathered from z = [qpos, qvel, act] and its derivative
        # from zdot = [qvel, qacc, act_dot]: one take() each.
        state_idx, deriv_idx = [], []
        for name, field, element in self.state_spec:
            if field == "act":
                aid = self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, element, f"{where}: state {name!r}")
                if model.actuator_actnum[aid] != 1:
                    raise ConfigError(f"{where}: state {name!r}: actuator {element!r} has "
                                      f"{model.actuator_actnum[aid]} activations; allowed: 1")
                adr = int(model.actuator_actadr[aid])
                state_idx.append(nq + nv + adr)
                deriv_idx.append(2 * nv + adr)
                continue
            if field not in ("qpos", "qvel"):
                raise ConfigError(f"{where}: state {name!r} field {field!r}; allowed: "
                                  f"{', '.join(_STATE_FIELDS)}")
            jid = self._id(mujoco.mjtObj.mjOBJ_JOINT, element, f"{where}: state {name!r}")
            jtype = int(model.jnt_type[jid])
            if jtype not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ConfigError(f"{where}: state {name!r}: joint {element!r} is "
                                  f"{mujoco.mjtJoint(jtype).name}; allowed: hinge or slide")
            qadr, dadr = int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])
            if field == "qpos":
                state_idx.append(qadr)
                deriv_idx.append(dadr)  # hinge/slide: d qpos / dt = qvel
            else:
                state_idx.append(nq + dadr)
                deriv_idx.append(nv + dadr)
        self._state_idx = np.array(state_idx, dtype=np.intp)
        self._deriv_idx = np.array(deriv_idx, dtype=np.intp)
        self._z = np.zeros(nq + nv + na)
        self._zdot = np.zeros(2 * nv + na)

        act = [self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, n, f"{where}: input") for n in self.input_names]
        self._ctrl_idx = np.array(act, dtype=np.intp)
        contiguous = len(act) > 0 and act == list(range(act[0], act[0] + len(act)))
        self._ctrl_sel = slice(act[0], act[0] + len(act)) if contiguous else self._ctrl_idx

        out_idx = []
        for n in self.output_names:
            sid = self._id(mujoco.mjtObj.mjOBJ_SENSOR, n, f"{where}: output")
            if model.sensor_dim[sid] != 1:
                raise ConfigError(f"{where}: output sensor {n!r} has dimension "
                                  f"{model.sensor_dim[sid]}; allowed: 1")
            out_idx.append(int(model.sensor_adr[sid]))
        self._out_idx = np.array(out_idx, dtype=np.intp)

        self._key_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, self.keyframe)
        if self._key_id < 0:
            raise ConfigError(f"{where}: model {self.xml_path} has no keyframe {self.keyframe!r}")
        # the inputs that hold the operating point (the keyframe's ctrl), input_names order
        self.u_operating_point = model.key_ctrl[self._key_id][self._ctrl_idx].copy()

        # Cached views: the hot path never resolves a name.
        self._qpos, self._qvel, self._act = data.qpos, data.qvel, data.act
        self._qacc, self._act_dot = data.qacc, data.act_dot
        self._ctrl, self._sensordata = data.ctrl, data.sensordata
        self._warnings = data.warning.number  # live (strided) view of the 7 warning counters
        self._no_warnings = bytes(self._warnings.nbytes)  # (a bytes compare is cheaper than any())
        self._has_act = model.na > 0
        self._save_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._saved = np.zeros(mujoco.mj_stateSize(model, self._save_spec))
        self._sensors_stale = True
        if "_kp" not in self.__dict__:
            self._kp = new_params(self.kernel_param_count)
        self._kargs = None  # the kernel's arguments, bound on first use (the subclass sets its addresses)
        self._aargs = None  # physics_advance's, likewise
        # C loop when the subclass adds no per-step physics; the kernel called directly unless a
        # subclass overrides custom_physics in Python (which then also runs in a batch, run by run)
        python_physics = type(self).custom_physics is not MujocoPlant.custom_physics
        self._custom = self.physics_kernel is not None or python_physics
        self._kernel_only = self.physics_kernel is not None and not python_physics
        self.reset()

    # -- names ---------------------------------------------------------------------------------
    def _id(self, objtype, name: str, where: str) -> int:
        i = mujoco.mj_name2id(self.model, objtype, name)
        if i < 0:
            kind = mujoco.mjtObj(objtype).name[len("mjOBJ_"):].lower()
            count = {"joint": self.model.njnt, "actuator": self.model.nu, "sensor": self.model.nsensor,
                     "body": self.model.nbody, "geom": self.model.ngeom,
                     "tendon": self.model.ntendon}.get(kind, 0)
            names = [mujoco.mj_id2name(self.model, objtype, k) for k in range(count)]
            raise ConfigError(f"{where}: no {kind} named {name!r} in {self.xml_path}; allowed: "
                              f"{', '.join(repr(n) for n in names if n) or 'none'}")
        return i

    # -- interface -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.data.time

    def input_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The actuators' ``ctrlrange`` where ``ctrllimited`` (MuJoCo clamps ``ctrl`` to it)."""
        m = self.model
        limited = m.actuator_ctrllimited[self._ctrl_idx].astype(bool)
        low = np.where(limited, m.actuator_ctrlrange[self._ctrl_idx, 0], -np.inf)
        high = np.where(limited, m.actuator_ctrlrange[self._ctrl_idx, 1], np.inf)
        return low, high

    def reset(self, x0: np.ndarray | None = None) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, self._key_id)
        if x0 is not None:
            self._write_state(self._state_vector(x0, f"{type(self).__name__}.reset"))
        mujoco.mj_forward(m, d)
        self._sensors_stale = False
        self._warnings[:] = 0

    def state(self, out: np.ndarray) -> None:
        gather_state(self._qpos, self._qvel, self._act, self._state_idx, out)

    def outputs(self, out: np.ndarray) -> None:
        if self._sensors_stale:
            mujoco.mj_forward(self.model, self.data)
            self._sensors_stale = False
        gather(self._sensordata, self._out_idx, out)

    def custom_physics(self) -> None:
        """Per-physics-step forces/states MuJoCo does not model: the plant's ``physics_kernel``
        on this run (default: none).

        Runs once before each ``mj_step`` (forces are then held over the RK4
        stages). Must depend on ``mjData`` and the kernel's parameter row only, see the
        class docstring. A plant may override it in Python instead of giving a kernel; the
        batched engine then steps that plant run by run.
        """
        if self.physics_kernel is None:
            return
        args = self._kargs
        if args is None:
            args = self._kargs = self.kernel_args()
        self.physics_kernel(*args)

    @classmethod
    def rows(cls, plants, physics):
        """The batched engine's I/O of N runs' plants on ``physics``' (N, .) state arrays
        (``mjfault.sim.batch``): an object with ``reset()``, ``outputs(alive, out)``,
        ``disturbances(out)``, ``set_disturbance_inputs(inputs)`` giving the single run's
        numbers bit for bit (:class:`MujocoRows` for outputs that are sensor readings); or why
        there is none (the batch then runs its control run by run)."""
        return f"{cls.__name__} has no batched outputs"

    def kernel_index(self) -> np.ndarray:
        """The model addresses ``physics_kernel`` reads (its ``index``): the same for every run."""
        return np.zeros(0, dtype=np.int64)

    def kernel_args(self) -> tuple:
        """``physics_kernel``'s arguments for this run alone: (1, .) views of its mjData."""
        d = self.data
        views = tuple(a.reshape(1, -1) for a in (d.qpos, d.qvel, d.act, d.ctrl, d.qfrc_applied,
                                                  d.xfrc_applied, d.userdata))
        return (*views, self._kp, self.kernel_index())

    def advance_args(self) -> tuple:
        """``physics_advance``'s arguments up to ``nsteps`` for this run alone (the addresses of its
        model, data and fields, which live as long as they do), or () where it cannot run
        (mjfault.plants.mjc)."""
        if self.physics_advance is None or mjc.FUNCTIONS is None:
            return ()
        r = mjc.Runs([self.model], [self.data])
        self._moved = np.zeros(1, dtype=bool)
        # the forward dynamics' copies go to rows of their own (this run reads its mjData)
        self._aargs_tail = (r.qacc, r.sensordata, np.zeros((1, self.model.nv)), np.zeros((1, self.model.nsensordata)))
        return (mjc.FUNCTIONS, r.ms, r.ds, r.fields, r.sizes, r.warnings, self._kp, self.kernel_index(),
                self._saved[None], int(self._save_spec), np.zeros(1, dtype=np.intp))

    def bind_params(self, row: np.ndarray) -> None:
        """Keep the kernel's parameters in ``row`` ((1, P), a batch's row for this run), with
        their current values; the plant's attributes read and write it from now on."""
        row[...] = self._kp
        self._kp = row
        self._kargs = self._aargs = None

    def advance(self, u: np.ndarray, nsteps: int) -> None:
        """Hold ``u`` for ``nsteps`` physics steps; SimulationDiverged on a bad state.

        After SimulationDiverged the data is MuJoCo's reset state: call reset().
        """
        if nsteps < 1:
            raise ConfigError(f"{type(self).__name__}.advance: nsteps = {nsteps!r}; allowed: >= 1")
        m, d = self.model, self.data
        self._ctrl[self._ctrl_sel] = u
        self._sensors_stale = True
        # MuJoCo checks qpos/qvel (NaN, Inf, |x| > 1e10) at the start of each
        # step, so only the final state is unchecked: run the same checks on it
        # (act, which MuJoCo never checks, only if the model has any).
        # Test counters, not deltas: MuJoCo's own mj_resetData on a bad state
        # zeroes them before counting the new warning; reset() zeroes them too.
        if self._kernel_only:
            aargs = self._aargs
            if aargs is None:
                aargs = self._aargs = self.advance_args()
            if aargs:  # save, steps, checks in one compiled call
                self.physics_advance(*aargs, nsteps, False, self._moved, mjc.NO_FORWARD, *self._aargs_tail)
            else:
                kernel = self.physics_kernel
                args = self._kargs
                if args is None:
                    args = self._kargs = self.kernel_args()
                mujoco.mj_getState(m, d, self._saved, self._save_spec)
                for _ in range(nsteps):
                    kernel(*args)
                    mujoco.mj_step(m, d)
                mujoco.mj_checkPos(m, d)
                mujoco.mj_checkVel(m, d)
        else:
            mujoco.mj_getState(m, d, self._saved, self._save_spec)
            if self._custom:
                for _ in range(nsteps):
                    self.custom_physics()
                    mujoco.mj_step(m, d)
            else:
                mujoco.mj_step(m, d, nsteps)
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
        if self._warnings.tobytes() != self._no_warnings or (
            self._has_act and not math.isfinite(sum(self._act.tolist()))
        ):
            self._diverged(nsteps)

    # -- divergence ----------------------------------------------------------------------------
    def _first_problem(self, seen: np.ndarray) -> tuple[str, str] | None:
        """(channel, detail) of a new MuJoCo warning or a non-finite state entry, else None."""
        m, w = self.model, self._warnings
        for i in range(len(w)):
            if w[i] != seen[i]:
                info = int(self.data.warning[i].lastinfo)
                name = _WARNING_NAMES[i]
                if name in ("mjWARN_BADQACC", "mjWARN_BADQVEL"):
                    joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.dof_jntid[info]))
                    what = f"dof {info} (joint {joint!r})"
                elif name == "mjWARN_BADQPOS":
                    jid = int(np.searchsorted(m.jnt_qposadr, info, side="right") - 1)
                    what = f"qpos {info} (joint {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, jid)!r})"
                elif name == "mjWARN_BADCTRL":
                    what = f"actuator {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, info)!r}"
                else:
                    return name, f"MuJoCo warning {name} (info {info})"
                return name, f"MuJoCo warning {name} at {what} (NaN, Inf or |value| > 1e10)"
        nq, nv = m.nq, m.nv
        z = np.concatenate([self._qpos, self._qvel, self._act])
        bad = np.flatnonzero(~np.isfinite(z))
        if bad.size:
            k = int(bad[0])
            hits = np.flatnonzero(self._state_idx == k)
            if hits.size:
                channel = self.state_names[int(hits[0])]
            else:
                channel = "qpos" if k < nq else ("qvel" if k < nq + nv else "act")
            return channel, f"non-finite value {z[k]} in {channel}"
        return None

    def _diverged(self, nsteps: int) -> None:
        m, d = self.model, self.data
        first_seen = self._warnings.copy()
        mujoco.mj_setState(m, d, self._saved, self._save_spec)
        t0 = d.time
        t1 = t0 + nsteps * self.physics_dt
        where = f"{type(self).__name__} ({self.xml_path})"
        zero = np.zeros_like(first_seen)
        for k in range(nsteps):
            self._warnings[:] = 0
            t_step = d.time
            if self._custom:
                self.custom_physics()
            mujoco.mj_step(m, d)
            # a warning raised inside the step concerns the state at t_step ...
            problem, t = self._first_problem(zero), t_step
            if problem is None:
                # ... the checks of the step's result, the state at its end
                mujoco.mj_checkPos(m, d)
                mujoco.mj_checkVel(m, d)
                problem, t = self._first_problem(zero), t_step + self.physics_dt
            if problem is not None:
                channel, detail = problem
                raise SimulationDiverged(
                    f"{where}: simulation diverged at t = {t:.6g} s (physics step {k + 1} of "
                    f"{nsteps} in [{t0:.6g}, {t1:.6g}] s), channel {channel}: {detail}",
                    time=t, channel=channel)
        # Not reproduced on replay (custom physics with state outside mjData):
        # report the interval and what the first pass saw.
        self._warnings[:] = first_seen
        channel, detail = self._first_problem(zero) or ("unknown", "not reproduced")
        raise SimulationDiverged(
            f"{where}: simulation diverged in [{t0:.6g}, {t1:.6g}] s, channel {channel}: "
            f"{detail} (the replay did not reproduce it)", time=t1, channel=channel)

    # -- state access --------------------------------------------------------------------------
    def _write_state(self, x: np.ndarray) -> None:
        m, d, z = self.model, self.data, self._z
        nq, nv = m.nq, m.nv
        z[:nq] = d.qpos
        z[nq:nq + nv] = d.qvel
        z[nq + nv:] = d.act
        z[self._state_idx] = x
        d.qpos[:] = z[:nq]
        d.qvel[:] = z[nq:nq + nv]
        d.act[:] = z[nq + nv:]
        self._sensors_stale = True

    def _derivative(self, fout: np.ndarray, yout: np.ndarray) -> None:
        m, d, zd = self.model, self.data, self._zdot
        nv = m.nv
        self.custom_physics()
        mujoco.mj_forward(m, d)
        zd[:nv] = d.qvel
        zd[nv:2 * nv] = d.qacc
        zd[2 * nv:] = d.act_dot
        np.take(zd, self._deriv_idx, out=fout)
        self._outputs_after_forward(yout)

    def _outputs_after_forward(self, yout: np.ndarray) -> None:
        """The outputs at the state ``mj_forward`` just evaluated (``linearize``'s C, D).
        A plant whose outputs are computed rather than MuJoCo sensors overrides it."""
        np.take(self.data.sensordata, self._out_idx, out=yout)

    def linearize(self, x0=None, u0=None, eps: float = 1e-6):
        """Continuous-time (A, B, C, D) at (x0, u0), by central differences, as a LinearModel.

        x' = A dx + B du, y = C dx + D du, states in ``state_names`` order,
        inputs ``input_names``, outputs ``output_names``. Each column is
        ``(f(x + h_i e_i) - f(x - h_i e_i)) / (2 h_i)``, ``h_i = eps max(1, |x_i|)`` (relative
        for large coordinates: a 5 MPa pressure moved by 1e-6 Pa loses its digits), of qvel/qacc/act_dot and
        sensordata evaluated by ``mj_forward`` (``mjd_transitionFD`` is discrete
        and refuses RK4). ``x0``/``u0`` default to the keyframe. The simulation
        state is restored afterwards.
        """
        m, d = self.model, self.data
        where = f"{type(self).__name__}.linearize"
        nx, nu, ny = len(self.state_names), len(self.input_names), len(self.output_names)
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        saved = np.zeros(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, saved, spec)
        warnings = self._warnings.copy()
        try:
            if x0 is None or u0 is None:
                mujoco.mj_resetDataKeyframe(m, d, self._key_id)
            x = np.empty(nx)
            self.state(x)
            if x0 is not None:
                x = self._state_vector(x0, where)
            u = d.ctrl[self._ctrl_idx].copy()
            if u0 is not None:
                u = np.array(u0, dtype=float).reshape(-1)
                if u.shape[0] != nu:
                    raise ConfigError(f"{where}: u0 has {u.shape[0]} values; inputs: "
                                      f"{', '.join(self.input_names)}")
            eps = float(eps)
            if not (math.isfinite(eps) and eps > 0):
                raise ConfigError(f"{where}: eps = {eps!r}; allowed: a finite number > 0")
            fp, fm, yp, ym = np.empty(nx), np.empty(nx), np.empty(ny), np.empty(ny)

            def evaluate(xv, uv, f, y):
                self._write_state(xv)
                d.ctrl[self._ctrl_idx] = uv
                self._derivative(f, y)

            A, C = np.empty((nx, nx)), np.empty((ny, nx))
            for i in range(nx):
                dx = np.zeros(nx)
                dx[i] = step = eps * max(1.0, abs(x[i]))
                evaluate(x + dx, u, fp, yp)
                evaluate(x - dx, u, fm, ym)
                A[:, i] = (fp - fm) / (2 * step)
                C[:, i] = (yp - ym) / (2 * step)
            B, D = np.empty((nx, nu)), np.empty((ny, nu))
            for j in range(nu):
                du = np.zeros(nu)
                du[j] = step = eps * max(1.0, abs(u[j]))
                evaluate(x, u + du, fp, yp)
                evaluate(x, u - du, fm, ym)
                B[:, j] = (fp - fm) / (2 * step)
                D[:, j] = (yp - ym) / (2 * step)
        finally:
            mujoco.mj_setState(m, d, saved, spec)
            mujoco.mj_forward(m, d)
            self._sensors_stale = False
            self._warnings[:] = warnings
        return self.linear_model(A, B, C, D)

    # -- parameters ----------------------------------------------------------------------------
    def _parameter_slot(self, element: str, target: str | None, field: str):
        """(array, index) addressing one named element's field, or ConfigError."""
        m = self.model
        here = f"{type(self).__name__}: parameter element={element!r} target={target!r} field={field!r}"
        if element == "option":
            if target not in (None, ""):
                raise ConfigError(f"{here}: element 'option' takes no target (mjOption has no "
                                  f"named instances); got target {target!r}")
            allowed = sorted(f for f in dir(m.opt) if not f.startswith("_")
                             and f not in _OPTION_FORBIDDEN
                             and isinstance(getattr(m.opt, f), (float, np.ndarray)))
            if field not in allowed:
                hint = " (set the step with physics_dt)" if field == "timestep" else ""
                raise ConfigError(f"{here}: unknown or read-only option field{hint}; allowed: "
                                  f"{', '.join(allowed)}")
            return m.opt, field
        if element == "numeric":  # an MJCF <numeric>: its data, addressed by name
            oid = self._id(mujoco.mjtObj.mjOBJ_NUMERIC, target, here) if isinstance(target, str) else -1
            if oid < 0:
                raise ConfigError(f"{here}: target must be the name of a numeric")
            if field != "data":
                raise ConfigError(f"{here}: unknown field; allowed: data")
            adr = int(m.numeric_adr[oid])
            return m.numeric_data, slice(adr, adr + int(m.numeric_size[oid]))
        if element not in _MODEL_ARRAYS:
            raise ConfigError(f"{here}: unknown element; allowed: {', '.join(self.parameter_elements)}")
        objtype, prefix = _MODEL_ARRAYS[element]
        oid = self._id(objtype, target, here) if isinstance(target, str) else -1
        if oid < 0:
            raise ConfigError(f"{here}: target must be the name of a {element if element != 'dof' else 'joint'}")
        if element == "dof":
            start = int(m.jnt_dofadr[oid])
            ndof = {int(mujoco.mjtJoint.mjJNT_FREE): 6,
                    int(mujoco.mjtJoint.mjJNT_BALL): 3}.get(int(m.jnt_type[oid]), 1)
            rows, count = slice(start, start + ndof), m.nv
        else:
            rows = oid
            count = {"joint": m.njnt, "body": m.nbody, "geom": m.ngeom, "actuator": m.nu,
                     "tendon": m.ntendon}[element]
        allowed = sorted(
            a[len(prefix):] for a in dir(m) if a.startswith(prefix)
            and isinstance(getattr(m, a), np.ndarray) and getattr(m, a).shape[:1] == (count,)
        )
        if field not in allowed:
            hint = ""
            if element == "joint" and f"dof_{field}" in dir(m):
                hint = f" ({field!r} is a dof field: use element 'dof' with the joint's name)"
            raise ConfigError(f"{here}: unknown field{hint}; allowed: {', '.join(allowed)}")
        return getattr(m, prefix + field), rows

    def get_parameter(self, element: str, target: str | None, field: str) -> np.ndarray:
        """A copy of a model field of a named element, flattened (e.g. gear -> 6 values)."""
        owner, key = self._parameter_slot(element, target, field)
        value = getattr(owner, key) if element == "option" else owner[key]
        return np.array(value, copy=True).reshape(-1)

    # Physical ranges of the fields a parameter fault may write (issue 10): a mass or an
    # inertia that was positive stays positive, friction, damping, stiffness and the like
    # stay >= 0. Fields not listed (positions, gears, solver parameters) take any finite value.
    _POSITIVE_FIELDS = frozenset({"mass", "inertia", "timestep"})
    _NONNEGATIVE_FIELDS = frozenset({"friction", "damping", "frictionloss", "armature", "stiffness",
                                     "density", "viscosity"})

    @classmethod
    def _check_range(cls, here: str, field: str, new: np.ndarray, current: np.ndarray) -> None:
        if field in cls._POSITIVE_FIELDS and np.any((new <= 0) & (current > 0)):
            raise ConfigError(f"{here}: value {new.tolist()}; allowed: > 0 (a physical {field})")
        if field in cls._NONNEGATIVE_FIELDS and np.any(new < 0):
            raise ConfigError(f"{here}: value {new.tolist()}; allowed: >= 0 (a physical {field})")

    def check_parameter(self, element: str, target: str | None, field: str, value) -> None:
        """Raise ConfigError if ``set_parameter`` would refuse ``value`` (nothing is written)."""
        self._checked_parameter(element, target, field, value)

    def set_parameter(self, element: str, target: str | None, field: str, value) -> None:
        """Write a model field of a named element; ``value`` has the size ``get_parameter`` returns.

        Takes effect at the next physics step, on the dynamics: after a write to a model array
        the constants MuJoCo derives from the model at compile time are recomputed
        (``mj_setConst``: the joint-space inertia ``dof_M0`` of bodies compiled as simple, which
        their mass matrix is built from, subtree masses, ``*_invweight0``, ``actuator_acc0``,
        ...). It runs on a scratch ``mjData`` of its own, so the run's state is untouched, and
        only when the value changed, so writing a field's own value is exactly nothing.
        """
        owner, key, current, new = self._checked_parameter(element, target, field, value)
        if np.array_equal(new, current.reshape(-1)):
            return
        if element == "option":
            if current.ndim == 0:
                setattr(owner, key, float(new[0]))
            else:
                getattr(owner, key)[:] = new.reshape(current.shape)
        else:
            owner[key] = new.reshape(current.shape)
            if element != "numeric":  # (a <numeric> is the plant's own data, not MuJoCo's)
                self._set_constants()
        self._sensors_stale = True

    def _set_constants(self) -> None:
        """``mj_setConst`` on a scratch ``mjData`` (it evaluates the model at qpos0 and would
        overwrite the state of the data it is given)."""
        scratch = getattr(self, "_const_data", None)
        if scratch is None:
            scratch = self._const_data = mujoco.MjData(self.model)
        mujoco.mj_setConst(self.model, scratch)

    def _checked_parameter(self, element: str, target: str | None, field: str, value):
        """(owner, key, current, new): the slot of a model field and ``value`` as it would be
        written, or ConfigError naming what is wrong (dtype, size, finiteness, range)."""
        owner, key = self._parameter_slot(element, target, field)
        here = f"{type(self).__name__}: parameter element={element!r} target={target!r} field={field!r}"
        current = np.asarray(getattr(owner, key) if element == "option" else owner[key])
        if not np.issubdtype(current.dtype, np.floating):
            raise ConfigError(f"{here}: field is {current.dtype} (an index/flag), not settable")
        try:
            new = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ConfigError(f"{here}: value {value!r} is not numeric") from None
        if new.size != current.size:
            raise ConfigError(f"{here}: value {new.tolist()} has {new.size} entries; the field has "
                              f"{current.size} (now {current.reshape(-1).tolist()})")
        if not np.all(np.isfinite(new)):
            raise ConfigError(f"{here}: value {new.tolist()} is not finite")
        self._check_range(here, field, new, current.reshape(-1))
        if (element, field) in _SIMPLE_FRAME_FIELDS and not np.array_equal(new, current.reshape(-1)):
            oid = self._id(_MODEL_ARRAYS[element][0], target, here)
            body = oid if element == "body" else int(self.model.jnt_bodyid[oid])
            if self.model.body_simple[body]:
                raise ConfigError(
                    f"{here}: MuJoCo compiled body {mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, body)!r} as "
                    "simple (a diagonal mass matrix from constants it keeps), which a moved frame "
                    f"or axis would invalidate; allowed: its mass, inertia and the fields other than "
                    f"{', '.join(sorted(f for e, f in _SIMPLE_FRAME_FIELDS if e == element))}")
        return owner, key, current, new


class MujocoRows:
    """Batched I/O of plants whose outputs are MuJoCo sensor readings (``MujocoPlant.outputs``):
    every run's forward dynamics in one call, then the same readings. A plant with
    disturbances or disturbance inputs fills ``disturbances`` / ``set_disturbance_inputs``."""

    def __init__(self, plants, physics):
        self.plants, self.physics = plants, physics
        self.out_idx = plants[0]._out_idx

    # what the compiled engine's periods end with (mjfault.plants.mjc): these outputs' forward dynamics
    forward_after_period = mjc.FORWARD_ONLY

    def reset(self) -> None:
        pass

    def outputs(self, alive, out: np.ndarray) -> None:
        if not self.physics.outputs_current():
            self.physics.forward(alive)
        np.take(self.physics.sensordata, self.out_idx, axis=1, out=out)

    def disturbances(self, out: np.ndarray) -> None:  # pragma: no cover - the plants with some override it
        raise NotImplementedError

    def set_disturbance_inputs(self, inputs: np.ndarray) -> None:  # pragma: no cover - as above
        raise NotImplementedError
