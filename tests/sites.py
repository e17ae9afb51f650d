"""Small one-vehicle sites shared by the coverage, gap and follow-up tests."""

from __future__ import annotations

SQUARE = "[[300, 300], [800, 300], [800, 700], [300, 700]]"


def one_area_site(name: str, polygon: str = SQUARE, area_id: str = "A1") -> str:
    """Scenario YAML: one multirotor at (100, 100) and one rgb area at 100 m (a 500 x 400 m square)."""
    return f"""
version: 1
name: {name}
seed: 1
origin: {{lat: 47.397742, lon: 8.545594, alt: 488}}
region: {{width: 1600, height: 1000}}
vehicles:
  - {{id: U1, airframe: multirotor-a, start: [100, 100, 100, 0]}}
areas:
  - {{id: {area_id}, polygon: {polygon}, altitude: 100, sensors: [rgb]}}
"""
