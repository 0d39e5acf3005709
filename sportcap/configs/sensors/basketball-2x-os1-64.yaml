# Two Ouster OS1-64 (1024 columns, 10 Hz) at 4 m on either side line of the 28 x 15 m court
# (venue: basketball), 1.5 m outside the lines and staggered along the length (x = -7 / +7) so
# that each sees the far half of the court head-on; facing across the court, pitched 15 degrees
# down (positive pitch = nose down).
sensors:
  - name: os1_north
    preset: os1-64-1024
    pose: {x: -7.0, y: 9.0, z: 4.0, yaw_deg: -90.0, pitch_deg: 15.0}
    phase_ns: 0
  - name: os1_south
    preset: os1-64-1024
    pose: {x: 7.0, y: -9.0, z: 4.0, yaw_deg: 90.0, pitch_deg: 15.0}
    phase_ns: 48700000
