# Four Ouster OS1-128 (1024 columns, 10 Hz) on 6 m poles 4 m outside each corner of the
# 105 x 68 m pitch (venue: football), yawed towards the centre spot and pitched 8 degrees down
# (positive pitch = nose down) so that the upper beams reach the far half instead of the sky.
# Poses are in the venue frame: x along the length (east), y across (north), z up, metres.
# phase_ns staggers the sweep starts: the units are not synchronised.
sensors:
  - name: os1_north_west
    preset: os1-128-1024
    pose: {x: -56.5, y: 38.0, z: 6.0, yaw_deg: -33.9, pitch_deg: 8.0}
    phase_ns: 0
  - name: os1_north_east
    preset: os1-128-1024
    pose: {x: 56.5, y: 38.0, z: 6.0, yaw_deg: -146.1, pitch_deg: 8.0}
    phase_ns: 26100000
  - name: os1_south_east
    preset: os1-128-1024
    pose: {x: 56.5, y: -38.0, z: 6.0, yaw_deg: 146.1, pitch_deg: 8.0}
    phase_ns: 51700000
  - name: os1_south_west
    preset: os1-128-1024
    pose: {x: -56.5, y: -38.0, z: 6.0, yaw_deg: 33.9, pitch_deg: 8.0}
    phase_ns: 77300000
