# Four Velodyne VLP-16 (16 beams, -15..+15 degrees, 10 Hz) at the corners of the 105 x 68 m pitch
# (venue: football), 6 m high, facing the centre spot and pitched 8 degrees down: a sparse,
# low-cost rig (a player far away gets a handful of points).
sensors:
  - name: vlp_north_west
    preset: vlp-16
    pose: {x: -56.5, y: 38.0, z: 6.0, yaw_deg: -33.9, pitch_deg: 8.0}
    phase_ns: 0
  - name: vlp_north_east
    preset: vlp-16
    pose: {x: 56.5, y: 38.0, z: 6.0, yaw_deg: -146.1, pitch_deg: 8.0}
    phase_ns: 24800000
  - name: vlp_south_east
    preset: vlp-16
    pose: {x: 56.5, y: -38.0, z: 6.0, yaw_deg: 146.1, pitch_deg: 8.0}
    phase_ns: 50300000
  - name: vlp_south_west
    preset: vlp-16
    pose: {x: -56.5, y: -38.0, z: 6.0, yaw_deg: 33.9, pitch_deg: 8.0}
    phase_ns: 75600000
