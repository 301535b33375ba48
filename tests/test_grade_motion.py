"""mobility.grade: distance travelled, height segments and the grade over distance, closed form."""
from __future__ import annotations

import numpy as np
import pytest

from mobility import grade as G


def test_distance_advances_only_while_moving():
    t = np.arange(10.0)
    v = np.array([0, 0, 2, 4, 4, 4, 0.05, 0.04, 0.06, 0.05])
    moving = np.array([0, 0, 1, 1, 1, 1, 0, 0, 0, 0], bool)
    seg = np.zeros(10, int)
    x = G.along_track_distance_m(t, v, moving, seg)
    # trapezoids 0→2: 1, 2→4: 3, 4→4: 4, 4: 4, 4→0.05: 2.025, then standing: nothing
    np.testing.assert_allclose(x, [0, 0, 1, 4, 8, 12, 14.025, 14.025, 14.025, 14.025])


def test_distance_restarts_at_each_segment():
    t = np.arange(6.0)
    v = np.full(6, 2.0)
    x = G.along_track_distance_m(t, v, np.ones(6, bool), np.array([0, 0, 0, 1, 1, 1]))
    np.testing.assert_allclose(x, [0, 2, 4, 0, 2, 4])


def test_grade_of_a_linear_road_is_exact_whatever_the_speed():
    rng = np.random.default_rng(1)
    v = rng.uniform(0.6, 25.0, 300)
    t = np.arange(300.0)
    x = G.along_track_distance_m(t, v, np.ones(300, bool), np.zeros(300, int))
    h = 250.0 + 0.043 * x
    g = G.grade_over_distance(x, h, np.zeros(300, int), np.ones(300, bool))
    ok = np.isfinite(g)
    assert ok.mean() > 0.95
    np.testing.assert_allclose(g[ok], 0.043, rtol=1e-9)


def test_grade_ignores_standing_rows_and_needs_a_span():
    x = np.array([0, 10, 20, 30, 30, 30, 30, 40, 50, 60.0])
    h = 100 + 0.05 * x
    h[3:7] += np.array([0.0, 4.0, -3.0, 0.0])  # altitude wander while standing (not used)
    use = np.array([1, 1, 1, 1, 0, 0, 1, 1, 1, 1], bool)
    g = G.grade_over_distance(x, h, np.zeros(10, int), use, window_m=50.0)
    np.testing.assert_allclose(g[use], 0.05, rtol=1e-12)
    assert np.isnan(g[~use]).all()
    short = G.grade_over_distance(np.array([0, 4, 8.0]), np.array([0, 1, 2.0]), np.zeros(3, int),
                                  np.ones(3, bool), window_m=50.0)
    assert np.isnan(short).all()  # 8 m of road: less than the 10 m a grade needs


def test_height_segments_after_fix_loss_steps_and_stops():
    n = 200
    t = np.arange(float(n))
    seg = np.zeros(n, int)
    has_fix = np.ones(n, bool)
    no_fix = np.zeros(n, bool)
    moving = np.ones(n, bool)
    h = 100 + 0.1 * t
    has_fix[50:55] = False
    no_fix[50:55] = True  # epochs without a usable fix
    h[55:] += 9.0  # ... regained 9 m higher
    h[120:] += 5.0  # a step between consecutive fixes that its neighbours do not share
    moving[150:185] = False  # 35 s standing
    hs, why = G.height_segments(t, seg, has_fix, no_fix, h, moving, jump_m=3.0, stop_split_s=30.0)
    assert why == {"segments": 4, "after_no_fix": 1, "altitude_step": 1, "after_stop": 1}
    assert (hs[50:55] == -1).all()
    assert hs[49] == 0 and hs[55] == 1 and hs[119] == 1 and hs[120] == 2 and hs[184] == 2 and hs[185] == 3


@pytest.mark.parametrize("grade", [0.02, 0.3])
def test_a_steady_climb_is_not_a_step(grade):
    """Consecutive fixes 20 m apart on a 30 % road rise 6 m each: steady, not a jump."""
    n = 60
    t = np.arange(float(n))
    h = 100 + grade * 20.0 * t
    hs, why = G.height_segments(t, np.zeros(n, int), np.ones(n, bool), np.zeros(n, bool), h,
                                np.ones(n, bool))
    assert why["segments"] == 1 and (hs == 0).all()
