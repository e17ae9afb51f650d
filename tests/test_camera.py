"""The camera model: GSD, altitude for a GSD, footprint, line spacing and trigger distance of two real
cameras, against numbers worked out by hand from their datasheets."""

from __future__ import annotations

import math

import pytest

from common.camera import Camera, CameraError

# Sony RX1R II: full-frame 35.9 x 24.0 mm, 7952 x 5304 px, 35 mm lens
RX1R2 = Camera(35.9, 24.0, 7952, 5304, 35.0, name="Sony RX1R II")
# DJI Phantom 4 Pro: 1" 13.2 x 8.8 mm, 5472 x 3648 px, 8.8 mm lens
P4P = Camera(13.2, 8.8, 5472, 3648, 8.8, name="DJI Phantom 4 Pro")


def test_sony_rx1r_ii_at_100_m_landscape() -> None:
    # GSD = 35.9 * 100 * 100 / (35 * 7952) = 359000 / 278320 = 1.289882 cm/px
    assert RX1R2.gsd_cm_px(100.0) == pytest.approx(1.289882, abs=1e-6)
    fp = RX1R2.footprint(100.0)
    # across: 1.289882 cm * 7952 px = 102.571 m (the image's width); along: * 5304 px = 68.415 m
    assert fp.across_m == pytest.approx(102.5714, abs=1e-4)
    assert fp.along_m == pytest.approx(68.4153, abs=1e-4)
    # 70 % side overlap: 102.5714 * 0.3 = 30.771 m between lines; 80 % front: 68.4153 * 0.2 = 13.683 m
    assert RX1R2.line_spacing_m(100.0, 0.7) == pytest.approx(30.7714, abs=1e-4)
    assert RX1R2.trigger_distance_m(100.0, 0.8) == pytest.approx(13.6831, abs=1e-4)


def test_phantom_4_pro_for_a_target_gsd_of_2_cm() -> None:
    # altitude = 2.0 * 8.8 * 5472 / (13.2 * 100) = 96307.2 / 1320 = 72.96 m
    alt = P4P.altitude_for_gsd_m(2.0)
    assert alt == pytest.approx(72.96, abs=1e-9)
    assert P4P.gsd_cm_px(alt) == pytest.approx(2.0, abs=1e-12)
    fp = P4P.footprint(alt)
    assert (fp.across_m, fp.along_m) == (pytest.approx(109.44), pytest.approx(72.96))  # 2 cm x 5472, 3648
    assert P4P.line_spacing_m(alt, 0.7) == pytest.approx(32.832)  # 109.44 * 0.3
    assert P4P.trigger_distance_m(alt, 0.75) == pytest.approx(18.24)  # 72.96 * 0.25
    # at 100 m: 13.2 * 100 * 100 / (8.8 * 5472) = 132000 / 48153.6 = 2.741228 cm/px
    assert P4P.gsd_cm_px(100.0) == pytest.approx(2.741228, abs=1e-6)


def test_portrait_puts_the_images_height_across_the_track() -> None:
    portrait = Camera(13.2, 8.8, 5472, 3648, 8.8, orientation="portrait")
    alt = portrait.altitude_for_gsd_m(2.0)
    fp = portrait.footprint(alt)
    assert (fp.across_m, fp.along_m) == (pytest.approx(72.96), pytest.approx(109.44))
    # closer lines, fewer photos along them, the same GSD
    assert portrait.line_spacing_m(alt, 0.7) < P4P.line_spacing_m(alt, 0.7)
    assert portrait.trigger_distance_m(alt, 0.75) > P4P.trigger_distance_m(alt, 0.75)
    assert portrait.gsd_cm_px(alt) == P4P.gsd_cm_px(alt)


def test_gsd_grows_with_altitude_and_the_two_directions_agree() -> None:
    alts = [10.0, 50.0, 120.0, 400.0]
    gsds = [RX1R2.gsd_cm_px(a) for a in alts]
    assert gsds == sorted(gsds) and gsds[1] == pytest.approx(5 * gsds[0])
    for a in alts:
        assert RX1R2.altitude_for_gsd_m(RX1R2.gsd_cm_px(a)) == pytest.approx(a)


def test_photos_along_a_line_one_at_its_start_then_one_per_trigger_distance() -> None:
    d = P4P.trigger_distance_m(72.96, 0.75)  # 18.24 m
    assert P4P.images_per_line(0.0, 72.96, 0.75) == 1
    assert P4P.images_per_line(d * 10, 72.96, 0.75) == 11
    assert P4P.images_per_line(d * 10 - 0.01, 72.96, 0.75) == 10


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"sensor_width_mm": 0.0}, "sensor_width_mm"),
    ({"sensor_height_mm": math.nan}, "sensor_height_mm"),
    ({"focal_length_mm": -8.8}, "focal_length_mm"),
    ({"image_width_px": 5472.5}, "image_width_px"),
    ({"image_height_px": 0}, "image_height_px"),
    ({"orientation": "diagonal"}, "orientation"),
])
def test_a_bad_datasheet_value_is_refused_naming_the_field(kwargs: dict[str, object], field: str) -> None:
    base: dict[str, object] = {"sensor_width_mm": 13.2, "sensor_height_mm": 8.8, "image_width_px": 5472,
                               "image_height_px": 3648, "focal_length_mm": 8.8}
    with pytest.raises(CameraError, match=f"^{field}: "):
        Camera(**{**base, **kwargs})  # type: ignore[arg-type]


@pytest.mark.parametrize(("call", "field"), [
    (lambda: P4P.gsd_cm_px(0.0), "altitude_m"),
    (lambda: P4P.altitude_for_gsd_m(-1.0), "gsd_cm_px"),
    (lambda: P4P.line_spacing_m(100.0, 1.0), "side_overlap"),
    (lambda: P4P.trigger_distance_m(100.0, -0.1), "front_overlap"),
    (lambda: P4P.images_per_line(math.inf, 100.0, 0.7), "line_length_m"),
])
def test_a_bad_survey_value_is_refused_naming_it(call: object, field: str) -> None:
    with pytest.raises(CameraError, match=f"^{field}: "):
        call()  # type: ignore[operator]
