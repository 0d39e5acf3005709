"""LiDAR simulation: the static venue, the sensors and their scan patterns, and exact ray casting.

`venue.load_venue` builds a football pitch or basketball court as triangle meshes in the venue
frame (centre of the field on the ground, z up, metres, x along the length); `sensors.load_rig`
reads a rig of sensors with their poses and unsynchronised sweep phases; `raycast.Raycaster`
casts their rays against the venue and the moving bodies with warp (CPU, or CUDA when present).
"""
