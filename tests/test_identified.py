"""design_model = "identified" (issue 12): observers designed on the true plant's own
linearization, to tell the method's error from the model's."""

import numpy as np
import pytest

from mjfault.config import load_scenario, plant_options_for
from mjfault.errors import ConfigError
from mjfault.observers.registry import design_summaries
from mjfault.pipeline import run_and_write
from mjfault.plants import make_plant
from mjfault.design_models.car_4ws import design_model_4ws
from mjfault.design_models.uav_longitudinal import design_model
from mjfault.sim.runner import Session, identifier

UAV_IDENTIFIED = ["observers.0.design_model='identified'", "controller.design_model='identified'"]


def test_uav_identified_on_the_nominal_plant_is_the_paper_model():
    """The nominal plant is (26) itself: identification returns it (central differences of a
    linear ODE: measured 3e-12 in A, 8e-11 in B1)."""
    identified = make_plant("uav_longitudinal", "nominal", None).identified_design_model("seed003", model=1)
    paper = design_model(1)
    np.testing.assert_allclose(identified.A, paper.A, rtol=0, atol=1e-8)
    np.testing.assert_allclose(identified.B1, paper.B1, rtol=0, atol=1e-8)
    assert identified.B2.tobytes() == paper.B2.tobytes() and identified.W.tobytes() == paper.W.tobytes()


def test_uav_identified_on_mujoco_is_the_mjcfs_own_linearization():
    plant = make_plant("uav_longitudinal", "mujoco", None)
    identified = plant.identified_design_model("seed003", model=2)
    A, B = plant.linearize_paper()
    assert identified.A.tobytes() == A.tobytes() and identified.B1.tobytes() == B[:, 1:2].tobytes()
    # the short period the README documents: ~10x faster than the design model's
    assert abs(identified.A[1, 1]) > 10 * abs(design_model(2).A[1, 1])


@pytest.mark.parametrize("kind", ["mujoco", "nominal"])
def test_uav_runs_end_to_end_with_the_identified_design(kind):
    scenario = load_scenario("uav-model-1", UAV_IDENTIFIED, duration=5.0)
    session = Session(scenario, kind)
    assert session.controller.design is session.observers[0].design  # the observers' design
    _, doc, _, error = run_and_write(scenario, kind, "unused", None, record=False)
    assert error is None and doc["status"] == "ok"
    paper = design_summaries(load_scenario("uav-model-1"), kind)["fdo"]
    ident = design_summaries(scenario, kind, identifier(scenario, kind))["fdo"]
    # every recheck of the identified design holds (a value at least what is required)
    assert ident["design"] == "paper, identified"
    assert all(c["value"] >= c["required"] for c in ident["checks"].values())
    assert ident["design_hash"] != paper["design_hash"]  # solved on other matrices (nominal: round-off)


def test_uav_identified_controller_needs_the_observer():
    with pytest.raises(ConfigError, match="design_model = 'identified' takes the observer's identified design"):
        Session(load_scenario("uav-model-1", ["controller.design_model='identified'", "ftc='none'"]), "nominal")
    with pytest.raises(ConfigError, match="design_model = 'paper' but observer 'fdo' was designed with"):
        Session(load_scenario("uav-model-1", ["observers.0.design_model='identified'"]), "nominal")


def test_4ws_identified_on_mujoco_is_the_paper_model_less_phi():
    """With the roll mode condensed out the MJCF's bicycle is the paper's A, B exactly (measured
    6e-13); the identified A is that less phi's Jacobian, which the observer adds back."""
    scenario = load_scenario("car-4ws-faults-apart-dry")
    plant = make_plant("bicycle_car", "mujoco", None, **plant_options_for(scenario, "mujoco"))
    identified = plant.identified_design_model("seed002_4ws", speed_kmh=120.0, mu=0.85)
    paper = design_model_4ws(120.0 / 3.6, mu=0.85)
    g1, g2 = paper.phi_gains
    np.testing.assert_allclose(identified.A, paper.A - [[0.0, g1], [0.0, g2]], rtol=1e-8)
    np.testing.assert_allclose(identified.B, paper.B, rtol=1e-8)
    assert identified.A_bar[:2, 2:].tobytes() == identified.B.tobytes()


def test_4ws_identified_on_the_nominal_plant_knows_its_true_stiffness():
    """The nominal plant simulates k (1 + sigma N), sigma = 0.25: the identified A is A + sigma D1
    (to the central difference's round-off, measured 1e-9 relative)."""
    scenario = load_scenario("car-4ws-faults-apart-dry")
    plant = make_plant("bicycle_car", "nominal", None, **plant_options_for(scenario, "nominal"))
    identified = plant.identified_design_model("seed002_4ws", speed_kmh=120.0, mu=0.85)
    paper = design_model_4ws(120.0 / 3.6, mu=0.85)
    np.testing.assert_allclose(identified.A, paper.A + paper.sigma * paper.D1, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(identified.B, paper.B + paper.sigma * paper.D2, rtol=1e-6)


def test_an_observer_without_an_identified_model_says_so():
    with pytest.raises(ConfigError, match="unknown key 'design_model' for kind 'flexible_link_smo'"):
        Session(load_scenario("flexible-link-paper", ["observers.0.design_model='identified'"]), "nominal")
    with pytest.raises(ConfigError, match="no identified design model 'seed003'"):
        make_plant("flexible_link", "mujoco", None).identified_design_model("seed003")
