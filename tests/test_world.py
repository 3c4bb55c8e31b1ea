"""Ray casting in the simulated room, checked against hand-worked geometry."""

import math

import numpy as np
import pytest

from sim.physics.world import Box, paper_lab


def test_square_beam_hits_the_wall_at_the_perpendicular_distance():
    hit = paper_lab().raycast(np.array([-2.0, 0.0, -1.5]), np.array([1.0, 0.0, 0.0]))
    assert hit.plane.name == "wall"
    assert hit.range_m == pytest.approx(2.0)
    assert hit.cos_incidence == pytest.approx(1.0)


def test_oblique_beam_range_grows_as_one_over_cosine():
    yaw = math.radians(20)
    hit = paper_lab().raycast(
        np.array([-2.0, 0.0, -1.5]), np.array([math.cos(yaw), math.sin(yaw), 0])
    )
    assert hit.range_m == pytest.approx(2.0 / math.cos(yaw))
    assert hit.cos_incidence == pytest.approx(math.cos(yaw))


def test_beam_through_an_opening_sees_what_is_behind():
    window = Box((-0.5, 0.5, -3.0), (0.5, 1.5, -1.0))
    hit = paper_lab(wall_holes=(window,)).raycast(
        np.array([-2.0, 1.0, -2.0]), np.array([1.0, 0, 0])
    )
    assert hit.plane.name == "beyond_wall"
    assert hit.range_m == pytest.approx(5.0)


def test_beam_past_the_end_of_the_wall_and_away_from_it():
    world = paper_lab()
    past_end = world.raycast(np.array([-2.0, 2.2, -1.5]), np.array([1.0, 0, 0]))
    assert past_end.plane.name == "beyond_wall"
    down = world.raycast(np.array([-2.0, 0.0, -1.5]), np.array([0.0, 0, 1.0]))
    assert down.plane.name == "floor" and down.range_m == pytest.approx(1.5)
