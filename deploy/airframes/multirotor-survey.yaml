# Multirotor survey: a quad with a DJI Phantom 4 Pro class camera. See docs/scenario.md.
# No swath_width: the swath is the camera's footprint at the altitude of the areas it maps
# (at 72.96 m: 2 cm/px, 109.44 x 72.96 m per photo).
kind: multirotor
description: multirotor, RGB survey camera (1 inch, 20 MP, 8.8 mm), turn radius ~23 m
speed: 12                 # m/s
max_turn_rate: 30         # deg/s  -> turn radius 23 m
max_pitch_rate: 20        # deg/s
pitch_limits: [-30, 30]   # deg
sensing_range: 200        # m
comm_range: 1000          # m
safety_radius: 30         # m
sensors: [rgb]
endurance: 1800           # s
camera:
  name: DJI Phantom 4 Pro
  sensor_width: 13.2      # mm
  sensor_height: 8.8      # mm
  image_width: 5472       # px
  image_height: 3648      # px
  focal_length: 8.8       # mm
  orientation: landscape
  front_overlap: 0.75
