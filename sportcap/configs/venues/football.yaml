# A FIFA-size football pitch. Venue frame: centre spot on the ground, z up, metres, x along the
# length (goals at x = +-52.5). Geometry is built by sportcap.venue from these dimensions.
name: football
sport: football
field: {length_m: 105.0, width_m: 68.0}
activity_margin_m: 5.0          # players warm up and take throw-ins outside the lines
ground: {length_m: 160.0, width_m: 110.0}
goal:
  width_m: 7.32                 # between the posts
  height_m: 2.44                # to the underside of the crossbar
  post_diameter_m: 0.12
  depth_top_m: 0.8              # net supports behind the crossbar
  depth_bottom_m: 2.0           # ground frame behind the goal line
  frame_diameter_m: 0.04
corner_flag: {height_m: 1.5, pole_diameter_m: 0.03, flag_width_m: 0.45, flag_height_m: 0.35}
reflectivity:                   # diffuse reflectivity at 865 nm, drives simulated intensity
  ground: 0.25                  # grass
  goal: 0.8                     # white paint
  flag: 0.6
