# Four Ouster OS1-128 (1024 columns, 10 Hz) on 6 m poles 4 m behind the middle of each line of
# the 105 x 68 m pitch (venue: football): behind both goals and at both ends of the halfway line.
# Points on a body fall with the square of the distance, so mid-line poles (no player farther
# than about 60 m from the nearest two) see far more of everyone than corner poles (about 67 m to
# the centre spot from every pole). Each looks at the centre spot, pitched 8 degrees down
# (positive pitch = nose down). Poses are in the venue frame: x along the length, y across, z up.
# phase_ns staggers the sweep starts: the units are not synchronised.
sensors:
  - name: os1_west
    preset: os1-128-1024
    pose: {x: -56.5, y: 0.0, z: 6.0, yaw_deg: 0.0, pitch_deg: 8.0}
    phase_ns: 0
  - name: os1_north
    preset: os1-128-1024
    pose: {x: 0.0, y: 38.0, z: 6.0, yaw_deg: -90.0, pitch_deg: 8.0}
    phase_ns: 26100000
  - name: os1_east
    preset: os1-128-1024
    pose: {x: 56.5, y: 0.0, z: 6.0, yaw_deg: 180.0, pitch_deg: 8.0}
    phase_ns: 51700000
  - name: os1_south
    preset: os1-128-1024
    pose: {x: 0.0, y: -38.0, z: 6.0, yaw_deg: 90.0, pitch_deg: 8.0}
    phase_ns: 77300000
