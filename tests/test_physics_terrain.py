"""terrain.geojson: validation, point in polygon (checked against hand-placed points and a
brute-force ray-crossing count), and cone index / soil per second in compute_power."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mobility import physics as ph
from mobility.config import parse_mission
from mobility.errors import InputError
from mobility.terrain import load_terrain, points_in_ring, terrain_from_geojson

SQUARE = [[-84.0, 35.0], [-83.0, 35.0], [-83.0, 36.0], [-84.0, 36.0], [-84.0, 35.0]]
HOLE = [[-83.6, 35.4], [-83.4, 35.4], [-83.4, 35.6], [-83.6, 35.6], [-83.6, 35.4]]
PATCH = [[-83.9, 35.1], [-83.8, 35.1], [-83.8, 35.2], [-83.9, 35.2]]  # unclosed ring is closed


def fc(*features):
    return {"type": "FeatureCollection", "features": list(features)}


def feat(rings, ci, soil="fine", multi=False):
    geom = {"type": "MultiPolygon", "coordinates": [rings]} if multi else {"type": "Polygon", "coordinates": rings}
    return {"type": "Feature", "properties": {"ci_kpa": ci, "soil": soil}, "geometry": geom}


def test_lookup_inside_outside_hole_and_overlap(tmp_path):
    p = tmp_path / "terrain.geojson"
    p.write_text(json.dumps(fc(feat([SQUARE, HOLE], 1536, "coarse"), feat([PATCH], 900, multi=True))))
    t = load_terrain(p)
    lat = np.array([35.9, 35.5, 35.15, 37.0, np.nan])
    lon = np.array([-83.1, -83.5, -83.85, -83.5, -83.5])
    ci, soil = t.lookup(lat, lon)
    np.testing.assert_array_equal(ci[:2], [1536, np.nan])
    assert ci[2] == 900  # later feature drawn on top
    assert np.isnan(ci[3]) and np.isnan(ci[4])
    assert soil.tolist() == ["coarse", None, "fine", None, None]


def test_point_in_ring_against_brute_force():
    rng = np.random.default_rng(1)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 12))
    rad = rng.uniform(0.5, 1.0, 12)
    ring = np.c_[rad * np.cos(ang), rad * np.sin(ang)]
    ring = np.vstack([ring, ring[:1]])
    x, y = rng.uniform(-1, 1, 500), rng.uniform(-1, 1, 500)
    got = points_in_ring(x, y, ring)
    for i in range(0, 500, 7):  # scalar crossing count, point by point
        c = 0
        for (xa, ya), (xb, yb) in zip(ring[:-1], ring[1:]):
            if (ya > y[i]) != (yb > y[i]) and x[i] < xa + (y[i] - ya) * (xb - xa) / (yb - ya):
                c += 1
        assert got[i] == (c % 2 == 1)
    assert points_in_ring(np.array([0.0]), np.array([0.0]), ring)[0]  # star-shaped about 0


@pytest.mark.parametrize("doc, msg", [
    ({"type": "Feature"}, "FeatureCollection"),
    (fc({"type": "Feature", "properties": {"soil": "fine"},
         "geometry": {"type": "Polygon", "coordinates": [SQUARE]}}), "feature 0: properties.ci_kpa"),
    (fc(feat([SQUARE], 100), feat([SQUARE], 100, "clay")), "feature 1: properties.soil"),
    (fc({"type": "Feature", "properties": {"ci_kpa": 5},
         "geometry": {"type": "Point", "coordinates": [0, 0]}}), "feature 0: geometry must be Polygon"),
    (fc(feat([[[0, 0], [1, 1]]], 100)), "at least 3"),
    (fc(feat([[[35.0, -84.0], [35.0, -183.0], [36.0, -84.0]]], 100)), "lon, lat"),
])
def test_bad_geojson_names_feature(doc, msg):
    with pytest.raises(InputError, match=msg):
        terrain_from_geojson(doc, "terrain.geojson")


def test_bad_file(tmp_path):
    p = tmp_path / "terrain.geojson"
    p.write_text("{not json")
    with pytest.raises(InputError, match="terrain.geojson: not valid GeoJSON"):
        load_terrain(p)


def test_compute_power_uses_terrain_ci_and_soil(make_frames):
    t = terrain_from_geojson(fc(feat([SQUARE], 1536, "coarse"), feat([PATCH], 1970)))
    f = make_frames(np.full(3, 5.0), lat_deg=[35.5, 35.15, 40.0], lon_deg=[-83.5, -83.85, -83.5])
    cfg = parse_mission({"vehicle": "stryker-icv", "ci_kpa": 4137})
    out = ph.compute_power(f, cfg, t)
    assert out["ci_kpa"].to_list() == [1536.0, 1970.0, 4137.0]
    assert out["soil"].to_list() == ["coarse", "fine", "fine"]
    assert out["mr_flag"].to_list() == ["coarse-brixius", None, None]
    # lower CI, more motion resistance (fine-grained rows)
    assert out["p_mr_kw"][1] > out["p_mr_kw"][2]
