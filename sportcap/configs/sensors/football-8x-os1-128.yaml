# Eight Ouster OS1-128 (1024 columns, 10 Hz) on 6 m poles around the 105 x 68 m pitch
# (venue: football): the four corners of football-4x-os1-128 plus both ends of the halfway line
# and behind both goals, all facing the centre spot and pitched 8 degrees down.
sensors:
  - name: os1_north_west
    preset: os1-128-1024
    pose: {x: -56.5, y: 38.0, z: 6.0, yaw_deg: -33.9, pitch_deg: 8.0}
    phase_ns: 0
  - name: os1_north
    preset: os1-128-1024
    pose: {x: 0.0, y: 38.0, z: 6.0, yaw_deg: -90.0, pitch_deg: 8.0}
    phase_ns: 12900000
  - name: os1_north_east
    preset: os1-128-1024
    pose: {x: 56.5, y: 38.0, z: 6.0, yaw_deg: -146.1, pitch_deg: 8.0}
    phase_ns: 24300000
  - name: os1_east
    preset: os1-128-1024
    pose: {x: 58.5, y: 0.0, z: 6.0, yaw_deg: 180.0, pitch_deg: 8.0}
    phase_ns: 37100000
  - name: os1_south_east
    preset: os1-128-1024
    pose: {x: 56.5, y: -38.0, z: 6.0, yaw_deg: 146.1, pitch_deg: 8.0}
    phase_ns: 49800000
  - name: os1_south
    preset: os1-128-1024
    pose: {x: 0.0, y: -38.0, z: 6.0, yaw_deg: 90.0, pitch_deg: 8.0}
    phase_ns: 62600000
  - name: os1_south_west
    preset: os1-128-1024
    pose: {x: -56.5, y: -38.0, z: 6.0, yaw_deg: 33.9, pitch_deg: 8.0}
    phase_ns: 74900000
  - name: os1_west
    preset: os1-128-1024
    pose: {x: -58.5, y: 0.0, z: 6.0, yaw_deg: 0.0, pitch_deg: 8.0}
    phase_ns: 87400000
