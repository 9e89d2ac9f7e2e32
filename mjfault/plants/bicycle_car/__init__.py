r"""Bicycle-model car, lateral dynamics (seeds 001_c599f710974b27ab.txt and 002_836f6228d3cfd55a.txt).

Seed 001 (Boukhari, Chaibet, Boukhnifer, Glaser, SSD 2016): the lateral and
vision model (1)-(4), the magic-formula tyres (5)-(7), the Takagi-Sugeno
model (9)-(13) and Table I. Seed 002 (4WS actuator-fault diagnosis): the
two-input (front, rear steering) model (1)-(11) and the vehicle of section 4
(m = 1274 kg, Iz = 1523 kg m^2, a = 1.016 m, b = 1.562 m). This package holds, one module each,

* :mod:`.road`: the road geometry (:class:`Road`, :func:`straight_road`,
  :func:`double_lane_change`) and seed 001's vision outputs (:func:`vision_outputs`);
* :mod:`.mujoco_plant`: the MuJoCo plant :class:`BicycleCarMujoco`;
* :mod:`.nominal_plant`: the nominal plant :class:`BicycleCarNominal` (the linear bicycle +
  lane model, or seed 002's model, as an ODE);
* :mod:`.common`: the timestep, the speed floor and the road geom both plants share.

The papers' car (parameter sets, tyres, signal names: :mod:`mjfault.design_models.vehicle`) and
the observers' design models (:mod:`mjfault.design_models.lane_keeping`, seed 001's TS model
(13); :mod:`mjfault.design_models.car_4ws`, seed 002's (10)-(11), augmented (15)) live below the
plants, where the observers can see them without seeing a plant.

Every public name is re-exported here (``from mjfault.plants.bicycle_car import ...``).

The model, with axle forces (seed 001 writes ``2 F`` for two tyres per axle;
here ``F_f``, ``F_r`` are axle forces) and rear steering (seed 002):

.. math::

    \dot\beta &= \frac{F_f\cos\delta_f + F_r\cos\delta_r + F_v}{m V} - r, \qquad
    \dot r = \frac{a F_f\cos\delta_f - b F_r\cos\delta_r + l_w F_v}{J} \\
    \dot\psi_L &= r - V\rho_{ref}, \qquad
    \dot y_L = V\beta + l_s r + V\psi_L - l_s V \rho_{ref} \\
    F_i &= D_i \sin\big(C_i \arctan(B_i\alpha_i - E_i(B_i\alpha_i - \arctan B_i\alpha_i))\big), \\
    \alpha_f &= \delta_f - \beta - \frac{a r}{V}, \qquad \alpha_r = \delta_r - \beta + \frac{b r}{V}

(seed 001 eqs. 4-7; ``a = l_f``, ``b = l_r``, ``J = I_z``). Units are SI and
radians everywhere (seed 002 states its claims in deg and deg/s: multiply
by :data:`DEG`). Sign conventions: x forward, y left, yaw and beta positive
to the left (counter-clockwise seen from above); a positive slip angle gives
a force to the left. Seed 002 writes ``alpha_1 = beta + a r / v - delta_1``
and negative stiffnesses ``k_1, k_2``: the same model (README "Signs").
"""

from __future__ import annotations

from .common import *  # noqa: F401,F403
from .road import *  # noqa: F401,F403
from .mujoco_plant import *  # noqa: F401,F403
from .nominal_plant import *  # noqa: F401,F403
