"""The deck's plan shape from its side edges when one edge is not seen over the length."""
import numpy as np

from bridgetwin_core.fit.slab import _side_parabola


def _edges(rng, far_curvature: float, far_scatter: float):
    u = np.linspace(-12.0, 12.0, 25)
    near = 8.0 + rng.normal(0.0, 0.002, u.size)              # a straight, well-seen fascia
    far = -8.0 + far_curvature * u * u + rng.normal(0.0, far_scatter, u.size)
    cu = np.concatenate([u, u])
    cv = np.concatenate([near, far])
    side = np.concatenate([np.full(u.size, 0.5), np.full(u.size, -0.5)])
    return cu, cv, side


def test_an_unseen_far_edge_does_not_bend_a_straight_deck():
    rng = np.random.default_rng(3)
    cu, cv, side = _edges(rng, far_curvature=0.03, far_scatter=0.3)
    a, b, c = _side_parabola(cu, cv, side, scale=12.0)
    # the far 'edge' alone says R ~ 17 m; the seen edge says straight
    assert abs(a) < 1.0 / (2 * 2000.0)
    assert abs(b) < 0.01


def test_two_agreeing_curved_edges_keep_their_curve():
    rng = np.random.default_rng(4)
    u = np.linspace(-40.0, 40.0, 60)
    k = 1.0 / (2 * 250.0)                                   # R 250 m
    cu = np.concatenate([u, u])
    cv = np.concatenate([5.0 + k * u * u * (250 / 245), -5.0 + k * u * u * (250 / 255)])
    cv = cv + rng.normal(0.0, 0.003, cv.size)
    side = np.concatenate([np.full(u.size, 0.5), np.full(u.size, -0.5)])
    a, _, _ = _side_parabola(cu, cv, side, scale=40.0)
    assert 1.0 / (2 * abs(a)) == __import__("pytest").approx(250.0, rel=0.05)
