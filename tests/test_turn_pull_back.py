"""A turn that cannot keep out of a no-fly zone beside an area: a fixed wing's loop turns (lines 68 m
apart, closer than two turn radii) swing ~200 m past the lines' ends, and one end of the area is 60 m
from a no-fly zone's outline (its keep-out 72 m further out reaches inside the loops). No route round
the keep-out joins those two line ends; the turn is flown from ends pulled back along the lines."""

from __future__ import annotations

from common.coverage import PULL_BACK_RADII, layout_alternatives
from common.keepout import keep_out_for
from common.scenario import parse_scenario

SCENARIO = {
    "version": 1, "name": "pull-back", "region": {"width": 2000, "height": 2600},
    "vehicles": [{"id": "U1", "airframe": "fixed-wing-b", "start": [100, 100, 120, 0], "speed": 18.4,
                  "swath_width": 84.2}],
    "areas": [{"id": "A", "polygon": [[258, 1960], [432, 1666], [739, 1847], [565, 2142]], "altitude": 126,
               "sensors": ["rgb"], "overlap": 0.2}],
    "no_fly": [{"id": "NF",
                "polygon": [[800.7, 2045.6], [1065.3, 1634.9], [1197.7, 1720.2], [933.2, 2130.9]]}],
}


def test_a_turn_with_no_way_round_a_no_fly_zone_is_flown_from_pulled_back_line_ends() -> None:
    sc = parse_scenario(SCENARIO)
    v, area = sc.vehicles[0], sc.areas[0]
    keep = keep_out_for(sc, v)
    assert keep is not None
    laid = layout_alternatives(area, v, keep_out=keep)
    free = layout_alternatives(area, v)  # the same area, no zone
    assert len(laid) == len(free) >= 2
    for la, fr in zip(laid, free, strict=True):
        for ln in la.lines:
            assert not keep.touches_path(ln.points()), (la.entry, ln.kind)
        # the same lines, some shortened at the end towards the zone, by at most the largest pull-back
        assert len(la.mapping_lines) == len(fr.mapping_lines)
        pairs = zip(la.mapping_lines, fr.mapping_lines, strict=True)
        short = [fr_ln.length_m - ln.length_m for ln, fr_ln in pairs]
        assert any(s > 1.0 for s in short)
        assert all(-1e-6 <= s <= 2.0 * max(PULL_BACK_RADII) * v.turn_radius_m for s in short)
        # most of the ground is still mapped
        kept = sum(ln.length_m for ln in la.mapping_lines)
        assert kept > 0.85 * sum(ln.length_m for ln in fr.mapping_lines)
