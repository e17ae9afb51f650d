# Ten different faults, one each; `comap-gcs validate` must report all ten with their paths.
version: 1
name: ten-faults
region: {width: 4000, height: 3000}
vehicles:
  - id: U1
    airframe: fixed-wing-a
    start: [300, 200, 120, 45]
    speed: -3                                   # 1: vehicles[0].speed must be > 0
  - id: U2
    airframe: multirotor-a
    start: [450, 150, 100, 30]
    sped: 12                                    # 2: vehicles[1].sped unknown key
    pitch_limits: [5, 30]                       # 3: vehicles[1].pitch_limits not min < 0 < max
  - id: U3
    airframe: fixed-wing-z                      # 4: vehicles[2].airframe unknown airframe
    start: [3700, 200, 110, 135]
    sensors: [rgb]
  - id: U4
    airframe: multirotor-b
    start: [4500, 150, 90, 150]                 # 5: vehicles[3].start outside the region
areas:
  - id: A1
    polygon: [[400, 300], [900, 300], [600, 450], [900, 700], [400, 700]]   # non-convex: accepted
    holes: [[[300, 350], [500, 350], [500, 450]]]   # 6: areas[0].holes[0] reaches outside the polygon
    altitude: 120
    sensors: [rgb]
  - id: A2
    polygon: [[1300, 480], [1750, 420], [1850, 700], [1600, 900]]
    altitude: 120
    sensors: [rgb]
    overlap: 1.2                                # 7: areas[1].overlap outside [0, 1)
  - id: A3
    polygon: [[2200, 380], [2800, 380], [2700, 760], [2300, 760]]
    altitude: 130
    sensors: [hyperspectral]                    # 8: areas[2].sensors no vehicle carries it
key_targets:
  - id: D1
    position: [1100, 3200, 0]                   # 9: key_targets[0].position outside the region
    sensors: [rgb]
obstacles:
  - id: O1
    center: [2050, 1500, 0]
    radius: .nan                                # 10: obstacles[0].radius not a finite number
    height: 250
