"""The papers' design models: all that observers, syntheses and controllers know of a plant.

One module per paper's model, each importing numpy, the linear-model type
(:mod:`mjfault.linear`), the units helper and the errors only, never a true plant or MuJoCo:

* :mod:`.hydraulic_slider`: seed 000's (8)-(9);
* :mod:`.lane_keeping`: seed 001's Takagi-Sugeno lateral + vision model (13);
* :mod:`.car_4ws`: seed 002's 4WS model (10)-(11), augmented (15);
* :mod:`.uav_longitudinal`: seed 003's Table 1, (25) (trim, analytic linearisation) and (26);
* :mod:`.flexible_link`: seed 004's (28)-(29);
* :mod:`.vehicle`: the car both seed 001 and seed 002 design for (parameter sets, tyres).

The true plants (:mod:`mjfault.plants`) are built on these numbers and add what the papers'
models leave out; that is what the mismatch knobs and the MuJoCo physics perturb. The wall is
checked: ``tests/test_wall.py`` reads the imports of ``observers/``, ``synthesis/``, ``control/``
and this package and refuses any path to a true plant or to mujoco, and every Session checks at
build that nothing handed to an observer or a controller reaches a plant, an ``MjModel`` or an
``MjData`` (:mod:`mjfault.sim.wall`).
"""
