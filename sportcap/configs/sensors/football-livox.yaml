# Four Livox-Avia-like solid-state sensors (70 degree circular field of view, non-repetitive
# rosette, 24,000 points per 10 Hz frame) at the corners of the 105 x 68 m pitch (venue: football),
# 6 m high, looking at the centre spot and pitched 15 degrees down (positive pitch = nose down)
# so that the field of view spans from the near corner to the far half.
sensors:
  - name: livox_north_west
    preset: livox-avia-like
    pose: {x: -56.5, y: 38.0, z: 6.0, yaw_deg: -33.9, pitch_deg: 15.0}
    phase_ns: 0
  - name: livox_north_east
    preset: livox-avia-like
    pose: {x: 56.5, y: 38.0, z: 6.0, yaw_deg: -146.1, pitch_deg: 15.0}
    phase_ns: 25400000
  - name: livox_south_east
    preset: livox-avia-like
    pose: {x: 56.5, y: -38.0, z: 6.0, yaw_deg: 146.1, pitch_deg: 15.0}
    phase_ns: 50900000
  - name: livox_south_west
    preset: livox-avia-like
    pose: {x: -56.5, y: -38.0, z: 6.0, yaw_deg: 33.9, pitch_deg: 15.0}
    phase_ns: 76200000
