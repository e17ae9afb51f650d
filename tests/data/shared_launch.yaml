# shared-launch-4x12: paper-4x12 with the whole fleet launched from one field in the south-west
# corner: U1 (fixed wing), U2 (multirotor), U3 (fixed wing) and U4 (multirotor) start 8-55 m apart,
# closer than their safety radii (25-60 m), so they share a launch site (common.launch) and take off
# one after another. Everything else (areas, key targets, obstacles) is paper-4x12's.
version: 1
name: shared-launch-4x12
seed: 7
origin: {lat: 22.53, lon: 113.93, alt: 0.0}
region: {width: 4000, height: 3000}

vehicles:
  - id: U1
    airframe: fixed-wing-a            # 20 m/s, turn radius 95 m, rgb + lidar
    start: [300, 200, 100, 45]
  - id: U2
    airframe: multirotor-a            # 12 m/s, turn radius 23 m, rgb + multispectral
    start: [308, 200, 100, 45]
  - id: U3
    airframe: fixed-wing-b            # 18 m/s, turn radius 103 m, rgb, long-range radio
    start: [300, 240, 100, 45]
  - id: U4
    airframe: multirotor-b            # 10 m/s, turn radius 16 m, rgb + thermal
    start: [338, 240, 100, 45]
    comm_range: 1100                  # a better radio than the profile's

areas:
  # bottom row
  - {id: A1, polygon: [[350, 450], [900, 450], [900, 850], [350, 850]], altitude: 120, sensors: [rgb],
     overlap: 0.2}
  - {id: A2, polygon: [[1300, 480], [1750, 420], [1850, 700], [1600, 900], [1320, 820]], altitude: 120,
     sensors: [rgb], overlap: 0.2}
  - {id: A3, polygon: [[2200, 380], [2800, 380], [2700, 760], [2300, 760]], altitude: 130,
     sensors: [rgb, multispectral], overlap: 0.2}
  - {id: A4, polygon: [[3200, 500], [3700, 550], [3650, 950], [3250, 900]], altitude: 110,
     sensors: [rgb], overlap: 0.2}
  # middle row
  - {id: A5, polygon: [[400, 1300], [950, 1250], [1000, 1700], [450, 1750]], altitude: 150,
     sensors: [lidar], overlap: 0.3}
  - {id: A6, polygon: [[1900, 1550], [1750, 1810], [1450, 1810], [1300, 1550], [1450, 1290], [1750, 1290]],
     altitude: 120, sensors: [rgb], overlap: 0.2}
  - {id: A7, polygon: [[2200, 1300], [2800, 1350], [2750, 1750], [2250, 1700]], altitude: 120,
     sensors: [rgb], overlap: 0.2}
  - {id: A8, polygon: [[3150, 1300], [3750, 1300], [3750, 1650], [3150, 1650]], altitude: 110,
     sensors: [rgb, thermal], overlap: 0.2}
  # top row
  - {id: A9, polygon: [[350, 2200], [850, 2150], [900, 2650], [400, 2700]], altitude: 100,
     sensors: [multispectral], overlap: 0.3}
  - {id: A10, polygon: [[1300, 2200], [1900, 2250], [1800, 2700], [1350, 2650]], altitude: 120,
     sensors: [rgb], overlap: 0.2}
  - {id: A11, polygon: [[2250, 2250], [2850, 2200], [2900, 2600], [2300, 2700]], altitude: 130,
     sensors: [rgb], overlap: 0.2}
  - {id: A12, polygon: [[3150, 2200], [3700, 2250], [3800, 2550], [3500, 2800], [3200, 2650]],
     altitude: 120, sensors: [rgb], overlap: 0.2}

key_targets:                          # in the gaps between areas; D6 needs the thermal camera (U4)
  - {id: D1, position: [1100, 1050, 0], sensors: [rgb], survey_radius: 120, survey_time: 60}
  - {id: D2, position: [2000, 1000, 0], sensors: [rgb], survey_radius: 120, survey_time: 60}
  - {id: D3, position: [2940, 1080, 0], sensors: [rgb], survey_radius: 120, survey_time: 60}  # 200-250 m off U1's route
  - {id: D4, position: [1100, 2000, 0], sensors: [rgb], survey_radius: 120, survey_time: 60}
  - {id: D5, position: [2050, 1950, 0], sensors: [rgb], survey_radius: 120, survey_time: 60}
  - {id: D6, position: [3000, 2000, 0], sensors: [thermal], survey_radius: 120, survey_time: 60}

obstacles:                            # spheres at mapping altitude, cylinders (towers) from the ground
  - {id: O1, center: [1100, 650, 120], radius: 70}                 # between A1 and A2
  - {id: O2, center: [2050, 1500, 0], radius: 80, height: 250}     # between A6 and A7
  - {id: O3, center: [3000, 1500, 0], radius: 60, height: 200}     # between A7 and A8
  - {id: O4, center: [1600, 2000, 130], radius: 90}                # between A6 and A10
