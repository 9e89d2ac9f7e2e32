"""MuJoCo's step functions called from compiled code, for plants with per-step physics.

A plant whose physics MuJoCo does not model (tyre forces, chamber pressures,
aerodynamics) runs its kernel (:mod:`mjfault.plants.kernels`) before every
``mj_step``. From Python that is two calls per physics step, and their dispatch
costs about a third of MuJoCo's own step (py-spy of a car run: the kernel's line
7.8 % of the run, ``mj_step``'s 23.7 %). Here a whole control period -- the state
saved for a divergence replay, ``nsteps`` times the kernel then ``mj_step``, MuJoCo's
end-of-period checks -- is one compiled call that calls MuJoCo's C functions itself.

They are the functions the Python bindings call, in the same shared library: it is
opened with ``RTLD_NOLOAD``, so only the copy the bindings already loaded can be
found, never a second one. Same functions on the same ``mjData`` in the same order:
the numbers are those of the Python loop, bit for bit (``tests/test_mjc.py``).
Where the library cannot be found so (another platform, another build of the
bindings), :data:`FUNCTIONS` is None and the plants keep the Python loop.

A MuJoCo *error* inside these calls (``mju_error``: an internal limit such as an
arena too small, never a bad state, which MuJoCo reports as a warning) would end the
process instead of raising; the models shipped here use a fixed, small arena of
constraints and have never raised one.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["FUNCTIONS", "Runs", "advance_rows", "no_forces"]

# the order of FUNCTIONS' addresses
_NAMES = ("mj_step", "mj_getState", "mj_setState", "mj_checkPos", "mj_checkVel", "mj_forward")
STEP, GET_STATE, SET_STATE, CHECK_POS, CHECK_VEL, FORWARD = range(len(_NAMES))
NWARNING = int(mujoco.mjtWarning.mjNWARNING)
BOUND = float(mujoco.mjMAXVAL)  # MuJoCo's bound on qpos / qvel in its own checks (the runner's too)


def _functions() -> np.ndarray | None:
    """The addresses of _NAMES in the MuJoCo library the bindings loaded, or None."""
    noload = getattr(os, "RTLD_NOLOAD", None)
    if noload is None:
        return None
    here = os.path.dirname(mujoco.__file__)
    for path in sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib"))):
        try:
            lib = ctypes.CDLL(path, mode=noload | os.RTLD_LAZY)
        except OSError:
            continue
        try:
            return np.array([ctypes.cast(getattr(lib, n), ctypes.c_void_p).value for n in _NAMES], dtype=np.intp)
        except AttributeError:
            return None
    return None


FUNCTIONS = _functions()


class Runs:
    """The C addresses :func:`advance_rows` needs for some runs' MjModel / MjData (which must
    outlive this object): ``ms``, ``ds`` (N,), each run's kernel fields ``fields`` (N, 7: qpos,
    qvel, act, ctrl, qfrc_applied, xfrc_applied, userdata) and their lengths ``sizes`` (7,),
    ``qacc`` / ``sensordata`` (N,), ``warnings`` (N,): its warning counters."""

    FIELDS = ("qpos", "qvel", "act", "ctrl", "qfrc_applied", "xfrc_applied", "userdata")

    def __init__(self, models, datas):
        self.ms = np.array([m._address for m in models], dtype=np.intp)
        self.ds = np.array([d._address for d in datas], dtype=np.intp)
        self.fields = np.array([[getattr(d, f).ctypes.data for f in self.FIELDS] for d in datas], dtype=np.intp)
        self.sizes = np.array([getattr(datas[0], f).size for f in self.FIELDS], dtype=np.intp)
        self.qacc = np.array([d.qacc.ctypes.data for d in datas], dtype=np.intp)
        self.sensordata = np.array([d.sensordata.ctypes.data for d in datas], dtype=np.intp)
        self.warnings = np.array([d.warning.number.ctypes.data for d in datas], dtype=np.intp)


_i8p = ir.IntType(8).as_pointer()


@intrinsic
def _call_md(typingctx, fn, m, d):
    """``fn(m, d)``: a ``void f(const mjModel*, mjData*)`` at address fn."""
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_i8p, _i8p])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _i8p), builder.inttoptr(args[2], _i8p)])
        return context.get_dummy_value()
    return types.void(types.intp, types.intp, types.intp), codegen


@intrinsic
def _call_state(typingctx, fn, m, d, state, spec):
    """``fn(m, d, state, spec)``: ``mj_getState`` / ``mj_setState`` at address fn."""
    def codegen(context, builder, signature, args):
        dp = ir.DoubleType().as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [_i8p, _i8p, dp, ir.IntType(32)])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _i8p), builder.inttoptr(args[2], _i8p),
                         builder.inttoptr(args[3], dp), builder.trunc(args[4], ir.IntType(32))])
        return context.get_dummy_value()
    return types.void(types.intp, types.intp, types.intp, types.intp, types.intp), codegen


@intrinsic
def _doubles(typingctx, address):
    """The float64 buffer at address (for ``numba.carray``)."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))
    return types.CPointer(types.float64)(types.intp), codegen


@intrinsic
def _ints(typingctx, address):
    """The int32 buffer at address."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.int32)))
    return types.CPointer(types.int32)(types.intp), codegen


@numba.njit(nogil=True)
def _rows(address, size):
    return numba.carray(_doubles(address), (1, size))


@numba.njit(nogil=True)
def _warning_count(address):
    """The sum of an mjData's warning counters (``number`` of each mjWarningStat, 8 bytes apart)."""
    w = numba.carray(_ints(address), (2 * NWARNING - 1,))
    total = 0
    for j in range(NWARNING):
        total += w[2 * j]
    return total


# what a batch's period ends with, for the outputs of the next instant
NO_FORWARD, FORWARD_ONLY, FORCES_FORWARD = 0, 1, 2


# Inlined into each plant's own cached function (``<plant>_advance``), which names its kernels:
# called across a function boundary, a kernel would be a Python object at run time, and
# numba cannot cache code that holds one.
@numba.njit(nogil=True, error_model="numpy", inline="always")
def advance_rows(kernel, forces, fns, ms, ds, fields, sizes, warnings, params, index, states, spec, runs,
                 nsteps, batch, moved, forward, qacc_at, sensordata_at, qacc, sensordata):
    """One control period of each run i in ``runs``: ``nsteps`` times ``kernel`` on its fields
    ((1, size) views, its ``params[i]`` row) then ``mj_step``. ``states`` (N, mj_stateSize(spec)):
    ``batch`` false (a single run), the state before the period is saved into states[i] (a
    replay's start) and MuJoCo's checks of the final qpos / qvel follow; ``batch`` true, the
    run starts from states[i] (what the batch's vectorised control wrote) and leaves its final
    state there, and ``moved[i]`` says whether MuJoCo raised a warning during the period or the
    final qpos, qvel, act are past ``BOUND``. ``nsteps`` = 0: no period (a single run saves and
    checks nothing; a batch's rows are loaded and saved), only what ``forward`` asks for.
    Then, for the outputs, ``forward``: ``FORCES_FORWARD`` the plant's ``forces`` of the
    final state (before the state is saved) and ``mj_forward``, ``FORWARD_ONLY`` the latter, each
    run's qacc and sensordata copied into those rows; ``NO_FORWARD`` neither."""
    row = states.strides[0]
    base = states.ctypes.data
    nv, ns = qacc.shape[1], sensordata.shape[1]
    for j in range(runs.shape[0]):
        i = runs[j]
        m, d = ms[i], ds[i]
        qpos = _rows(fields[i, 0], sizes[0])
        qvel = _rows(fields[i, 1], sizes[1])
        act = _rows(fields[i, 2], sizes[2])
        ctrl = _rows(fields[i, 3], sizes[3])
        qfrc = _rows(fields[i, 4], sizes[4])
        xfrc = _rows(fields[i, 5], sizes[5])
        userdata = _rows(fields[i, 6], sizes[6])
        p = params[i:i + 1]
        state = base + i * row
        if batch:
            _call_state(fns[SET_STATE], m, d, state, spec)
        elif nsteps > 0:
            _call_state(fns[GET_STATE], m, d, state, spec)
        before = _warning_count(warnings[i])
        for _ in range(nsteps):
            kernel(qpos, qvel, act, ctrl, qfrc, xfrc, userdata, p, index)
            _call_md(fns[STEP], m, d)
        moved[i] = _warning_count(warnings[i]) != before
        if batch:  # also a state past the bound (NaN, Inf, |x| > BOUND), which a warning may not mark
            moved[i] = moved[i] or _past(qpos[0]) or _past(qvel[0]) or _past(act[0])
        if not batch and nsteps > 0:
            _call_md(fns[CHECK_POS], m, d)
            _call_md(fns[CHECK_VEL], m, d)
        if forward == FORCES_FORWARD:
            forces(qpos, qvel, act, ctrl, qfrc, xfrc, userdata, p, index)
        if batch:
            _call_state(fns[GET_STATE], m, d, state, spec)
        if forward != NO_FORWARD:
            _forward(fns, m, d, qacc_at[i], sensordata_at[i], qacc[i], sensordata[i], nv, ns)


@numba.njit(nogil=True)
def _past(x):
    for v in x:
        if not abs(v) <= BOUND:
            return True
    return False


@numba.njit(nogil=True)
def _forward(fns, m, d, qacc_at, sensordata_at, qacc, sensordata, nv, ns):
    _call_md(fns[FORWARD], m, d)
    a = numba.carray(_doubles(qacc_at), (nv,))
    for k in range(nv):
        qacc[k] = a[k]
    sd = numba.carray(_doubles(sensordata_at), (ns,))
    for k in range(ns):
        sensordata[k] = sd[k]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def no_forces(qpos, qvel, act, ctrl, qfrc, xfrc, userdata, params, index):
    """The ``forces`` of a plant whose outputs need none (``advance_rows``)."""
