"""robot/scene.py's per-process prototypes: controller plants and scene models are clones, each
its own system, answering exactly as a model parsed afresh does."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import add_scene, build_scene_model, make_controller_plant, scene_key


def _signed_distances(query_object) -> list[tuple[float, float]]:
    pairs = query_object.ComputeSignedDistancePairwiseClosestPoints(0.5)
    return sorted((float(p.distance), float(np.sum(p.p_ACa) + np.sum(p.p_BCb))) for p in pairs)


def test_controller_plants_are_independent_clones():
    scenario = load_scenario("cup_on_table")
    a, b = make_controller_plant(scenario), make_controller_plant(scenario)
    assert a is not b and a.is_finalized() and b.is_finalized()
    assert a.num_positions() == b.num_positions() == 15
    q = np.linspace(-0.3, 0.3, 15)
    a.SetDefaultPositions(q)
    np.testing.assert_array_equal(a.GetPositions(a.CreateDefaultContext()), q)
    np.testing.assert_array_equal(b.GetPositions(b.CreateDefaultContext()), np.zeros(15))


def test_scene_model_clone_answers_as_a_fresh_model():
    scenario = load_scenario("cup_on_table")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_scene(plant, scenario)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    first, second = build_scene_model(scenario), build_scene_model(scenario)
    assert first.diagram is not second.diagram
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = scenario.initial_q() + rng.uniform(-0.4, 0.4, 15)
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q)
        expected = _signed_distances(scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context)))
        first.set_positions(q)
        assert _signed_distances(first.query_object()) == expected
        assert len(expected) > 0
    # The second clone was not moved by the first's positions.
    second.set_positions(scenario.initial_q())
    assert _signed_distances(second.query_object()) != _signed_distances(first.query_object())


def test_scene_key_names_what_the_scene_is_built_from():
    velocity, torque = load_scenario("cup_on_table"), load_scenario("cup_on_table_torque")
    assert scene_key(velocity) == scene_key(velocity.replace(duration=velocity.duration + 1.0))
    assert scene_key(velocity) != scene_key(velocity, time_step=0.002)
    assert scene_key(velocity) != scene_key(velocity.replace(cup=None))
    assert isinstance(scene_key(torque), str)
