"""Issue 9, point 3: fragility of the shipped designs shows on this machine.

Every LMI design of every shipped scenario (both plant kinds) is re-solved several ways:
Clarabel at its defaults, with tightened (1e-9) and loosened (1e-7) tolerances, SCS, and
with the design data perturbed by 1e-9 relative (two seeds). Each re-solve must pass every
numpy recheck of its design (``Design.checks``), and the gains it gives must reproduce the
headline scenario metrics within the tolerances the scenario tests document
(``HEADLINES`` below). A design that passes only on one solver's exact floating-point path
(say ``P >> I`` imposed without a margin and rechecked to its sign) fails here on every
machine: its recheck has no room above the solver's accuracy.

SCS, a first-order solver, does not reach 1e-6 on four of the nine designs within 1e5
iterations (measured, statuses "optimal_inaccurate"): the hydraulic UIO (70)-(71) (eig(Phi)
-0.38 and -1464 in one LMI), both 4WS designs' (26) (gains of 1e6 beside Lyapunov entries of
1e-3), and seed 001's (34) (lambda^2 ~ 1e4 beside entries of 1e-2). For those the test asserts
that the helper refuses the inaccurate solve (InfeasibleDesign) instead of using it, on a
shortened iteration budget; the other five are solved and checked in full.
"""

from __future__ import annotations

import numpy as np
import pytest

from mjfault.config import load_scenario, scenario_names
from mjfault.errors import InfeasibleDesign
from mjfault.metrics import metrics_for
from mjfault.observers.registry import design_summaries
from mjfault.sim import run_scenario
from mjfault.synthesis.common import SOLVER_VARIANTS, SolverSettings, clear_memo, solver_settings

pytestmark = pytest.mark.slow

VARIANTS = [("clarabel", 0.0, 0), ("clarabel-tight", 0.0, 0), ("clarabel-loose", 0.0, 0),
            ("clarabel", 1e-9, 1), ("clarabel", 1e-9, 2), ("scs", 0.0, 0)]
SCS_UNSOLVED = {"hydraulic_uio", "car_4ws_hinf", "car_lane_keeping"}

# (scenario, plant) -> {fault estimate: (NRMSE, relative tolerance)}: the headline figures
# of the scenario tests, with their tolerances (wide enough for another solver path).
HEADLINES = {
    ("flexible-link-paper", "nominal"): {"smo/fa": (0.0443, 0.05), "smo/fs": (0.517, 0.05)},
    ("flexible-link-paper", "mujoco"): {"smo/fa": (0.205, 0.05), "smo/fs": (1.754, 0.05)},
    ("hydraulic-slider-combined", "nominal"): {"smo/fa": (0.0316, 0.05), "uio/fp": (0.0388, 0.05),
                                               "uio/fv": (0.0169, 0.05)},
    ("uav-model-1", "nominal"): {"fdo/F": (0.0040, 0.05)},
    ("uav-model-2", "nominal"): {"fdo/F": (0.0681, 0.05)},
    ("car-4ws-faults-apart-dry", "nominal"): {"hinf/f_front": (0.0698, 0.05),
                                              "hinf/f_rear": (0.0635, 0.05)},
    ("car-4ws-faults-together-wet", "nominal"): {"hinf/f_front": (0.0966, 0.05),
                                                 "hinf/f_rear": (0.0616, 0.05)},
    ("car-lane-keeping-sensor-faults", "nominal"): {"lk/f_psiL": (0.0027, 0.05),
                                                    "lk/f_yL": (0.0107, 0.05)},
}
# which observer kinds each headline scenario exercises (for the SCS exclusions)
KINDS = {name: {spec["kind"] for spec in load_scenario(name)["observers"]}
         for name in {n for n, _ in HEADLINES}}


def _all_designs():
    """Every (scenario, plant) whose observers have LMI designs."""
    return [(name, kind) for name in scenario_names() for kind in ("nominal", "mujoco")]


@pytest.fixture(scope="module", params=VARIANTS, ids=lambda v: f"{v[0]}-perturb{v[1]:g}-seed{v[2]}")
def variant(request):
    name, perturb, seed = request.param
    clear_memo()
    with solver_settings(name, perturb=perturb, seed=seed, cache=False) as settings:
        yield settings
    clear_memo()


def test_every_shipped_design_rechecks(variant):
    seen = {}
    for name, kind in _all_designs():
        scenario = load_scenario(name)
        for spec in scenario["observers"]:
            if variant.solver == "SCS" and spec["kind"] in SCS_UNSOLVED:
                continue
            summary = design_summaries({**scenario, "observers": [spec]}, kind)[spec["name"]]
            if summary.get("lmi", True) is None:
                continue  # the EKF baseline has no LMI design
            assert summary["solver_status"] == "optimal"
            for check_name, check in summary["checks"].items():
                assert check["value"] >= check["required"], (name, kind, check_name, check)
            assert summary["solves"] and all(s["variant"] == variant.name for s in summary["solves"])
            assert summary["fallback"] is None
            seen[summary["design_hash"]] = (name, kind, spec["kind"])
    kinds = {k for _, _, k in seen.values()}
    expected = {"flexible_link_smo", "hydraulic_smo", "uav_fdo_do"}
    if variant.solver != "SCS":
        expected |= SCS_UNSOLVED
    assert kinds == expected
    # nine distinct designs (paper/motor, SMO, UIO, UAV 1/2, 4WS dry/wet, seed 001)
    assert len(seen) == (9 if variant.solver != "SCS" else 5)


def test_scs_refuses_what_it_cannot_solve():
    """The four designs SCS does not solve to its tolerance are refused, not used."""
    scs = SOLVER_VARIANTS["scs"]
    short = SolverSettings("scs-short", "SCS", tuple((k, 5000 if k == "max_iters" else v)
                                                     for k, v in scs.options), scs.accuracy)
    refused = set()
    for name, kind in (("hydraulic-slider-combined", "nominal"),
                       ("car-4ws-faults-apart-dry", "nominal"),
                       ("car-lane-keeping-sensor-faults", "nominal")):
        scenario = load_scenario(name)
        for spec in scenario["observers"]:
            if spec["kind"] not in SCS_UNSOLVED:
                continue
            clear_memo()
            with solver_settings(short, cache=False):
                with pytest.raises(InfeasibleDesign, match=r"solver SCS status '\w+_inaccurate'"):
                    design_summaries({**scenario, "observers": [spec]}, kind)
            refused.add(spec["kind"])
    clear_memo()
    assert refused == SCS_UNSOLVED


@pytest.mark.parametrize("case", sorted(HEADLINES), ids=lambda c: f"{c[0]}-{c[1]}")
def test_headline_metrics_hold_with_the_resolved_gains(variant, case):
    name, kind = case
    if variant.solver == "SCS" and KINDS[name] & SCS_UNSOLVED:
        pytest.skip("SCS does not solve this scenario's design (module docstring; "
                    "test_scs_refuses_what_it_cannot_solve)")
    metrics = metrics_for(run_scenario(load_scenario(name), kind))
    for estimate, (value, rel) in HEADLINES[case].items():
        got = metrics["faults"][estimate]["nrmse"]
        assert got == pytest.approx(value, rel=rel), (variant.name, variant.perturb, case, estimate)
        assert np.isfinite(got)
