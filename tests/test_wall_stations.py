"""Facet means of wall-station values: a facet's mean is its force over its length."""
import numpy as np
import pytest

from hopper_fenicsx.model.measures import _arc_lengths, _facet_means


def p2_wall(n_facets: int = 4, length: float = 1.0):
    """Stations of a straight sloping P2 wall (vertices and mid-sides) and its facets."""
    direction = np.array([0.6, -0.8])
    s = np.linspace(0.0, length, 2 * n_facets + 1)
    points = s[:, None] * direction
    ends = points[::2]
    segments = _arc_lengths(np.hstack([ends[:-1], ends[1:]]))
    return s, points, segments


def test_mode_without_resultant_is_removed():
    """Vertices +1, mid-sides -1/2: every facet's Simpson mean is zero."""
    s, points, segments = p2_wall()
    nodal = np.where(np.arange(len(s)) % 2 == 0, 1.0, -0.5)[:, None]
    assert np.abs(_facet_means(points, nodal, segments)).max() < 1e-14


def test_linear_field_is_kept():
    s, points, segments = p2_wall()
    nodal = np.column_stack([3.0 + 2.0 * s, np.full_like(s, 7.0)])
    means = _facet_means(points, nodal, segments)
    assert means[1::2, 0] == pytest.approx(nodal[1::2, 0], abs=1e-12)  # mid-sides
    assert means[2:-2:2, 0] == pytest.approx(nodal[2:-2:2, 0], abs=1e-12)  # inner vertices
    assert means[:, 1] == pytest.approx(7.0, abs=1e-12)


def test_p1_wall_uses_the_trapezoid():
    _, points, segments = p2_wall()
    vertices = points[::2]
    nodal = np.array([[0.0], [2.0], [0.0], [2.0], [0.0]])
    means = _facet_means(vertices, nodal, segments)
    assert means[:, 0] == pytest.approx([1.0, 1.0, 1.0, 1.0, 1.0])
