"""Per-physics-step plant physics, compiled, over a leading batch axis.

MuJoCo leaves some physics to the plants (tyre forces, hydraulic chambers,
aerodynamics): it runs once before every ``mj_step``. Written in Python it cost
several times MuJoCo's own step, and it is
what a batch of runs must do for all runs at once. So each plant writes it once,
as a numba kernel over arrays with a leading axis of N runs, and both engines
call the same compiled code: a single run with N = 1 (views of its own
``mjData``), the batched engine with N rows of its state and control arrays.
The loop over runs is elementwise (no reduction across runs, no fast-math, no
fused multiply-add), so run i of a batch computes, bit for bit, what the single
run computes; and with numba's ``math`` functions being the C library's, what the
Python code it replaced computed (checked over every shipped scenario).

A kernel's signature::

    kernel(qpos, qvel, act, ctrl, qfrc, xfrc, userdata, params, index)

``qpos`` (N, nq), ``qvel`` (N, nv), ``act`` (N, na), ``ctrl`` (N, nu), ``qfrc``
(N, nv) = ``qfrc_applied``, ``xfrc`` (N, 6 nbody) = ``xfrc_applied`` flattened,
``userdata`` (N, nuserdata): MuJoCo's own fields, read and written in place;
``params`` (N, P) float: the plant's numbers per run (cached from the model,
changed by parameter faults and mismatch); ``index`` (I,) int: addresses in the
model (the same for every run of one model).
"""

from __future__ import annotations

import numpy as np

from mjfault.kernels import compiled

__all__ = ["KernelParam", "physics_kernel", "new_params", "gather_state"]


def physics_kernel(fn):
    """Compile a plant kernel (:func:`mjfault.kernels.compiled`)."""
    return compiled(fn)


@compiled
def gather_state(qpos, qvel, act, index, out):
    """``out[j]`` = entry ``index[j]`` of [qpos, qvel, act] (a plant's state vector from its mjData)."""
    nq, nv = qpos.shape[0], qvel.shape[0]
    for j in range(index.shape[0]):
        k = index[j]
        out[j] = qpos[k] if k < nq else (qvel[k - nq] if k < nq + nv else act[k - nq - nv])


def new_params(count: int) -> np.ndarray:
    """The (1, count) parameter row of one plant (a batch rebinds it to its row of an (N, count) array)."""
    return np.zeros((1, count))


class KernelParam:
    """A plant attribute stored in its kernel's parameter row ``self._kp[0, index]``.

    The Python side reads and writes ``self._ci`` as before; the kernel reads the same
    number from the row, so the two can never disagree (a parameter fault, a mismatch
    knob or ``linearize()`` changing an attribute changes what the kernel computes).
    """

    def __init__(self, index: int):
        self.index = index

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        return obj._kp.item(0, self.index)

    def __set__(self, obj, value) -> None:
        if "_kp" not in obj.__dict__:  # set by a subclass before the base constructor ran
            obj._kp = new_params(type(obj).kernel_param_count)
        obj._kp[0, self.index] = value
