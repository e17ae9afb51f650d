# Two airframes from deploy/airframes, launched from the farm yard south of the fields.
name: flevoland-farm
seed: 3
vehicles:
  - id: U1
    airframe: fixed-wing-a
    start_lonlat: [5.7030, 52.5115, 100, 0]    # lon, lat, height above the origin (m), heading (deg)
  - id: U2
    airframe: multirotor-a
    start_lonlat: [5.7070, 52.5115, 60, 0]
