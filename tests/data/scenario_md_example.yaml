# The scenario contract's own example, verbatim: it must validate.
version: 1
name: paper-4x12-k6
seed: 7                              # every random choice of a run derives from it
origin: {lat: 22.53, lon: 113.93, alt: 0.0}   # WGS84 of local (0,0,0); optional
region: {width: 4000, height: 3000}  # x in [0,width], y in [0,height]
vehicles:
  - id: U1
    airframe: fixed-wing-a           # optional: defaults from deploy/airframes/<name>.yaml
    start: [200, 150, 100, 45]       # x, y, z, heading (deg): the mission's start pose; see below
    speed: 18                        # V_i, m/s
    max_turn_rate: 12                # deg/s
    max_pitch_rate: 8                # deg/s
    pitch_limits: [-15, 20]          # deg
    sensing_range: 250               # R^p
    comm_range: 1200                 # R^c
    safety_radius: 60                # R^s
    swath_width: 180                 # mapping footprint across track
    sensors: [rgb]                   # capability tags
    endurance: 5400                  # s
areas:
  - id: A1
    polygon: [[400, 300], [900, 300], [900, 700], [400, 700]]   # convex, either winding
    altitude: 120
    sensors: [rgb]                   # any vehicle with one of these may map it
    overlap: 0.2                     # side overlap: line spacing = swath_width * (1 - overlap)
key_targets:                         # hidden truth: planners learn of one only by sensing it
  - id: D1
    position: [1500, 1200, 0]
    sensors: [rgb]
    survey_radius: 80                # close-in measurement: an orbit of this radius
    survey_time: 60                  # s spent on the orbit
obstacles:                           # hidden truth, sensed within R^p
  - id: O1
    center: [2100, 1400, 100]
    radius: 80                       # sphere; add `height: H` for a vertical cylinder 0..H
