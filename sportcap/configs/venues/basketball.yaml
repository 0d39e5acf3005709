# A FIBA basketball court in an arena. Venue frame: centre of the court on the floor, z up,
# metres, x along the length (hoops at the ends, x = +-14).
name: basketball
sport: basketball
field: {length_m: 28.0, width_m: 15.0}
activity_margin_m: 2.0
walls: {distance_m: 5.0, height_m: 6.0}   # arena walls, measured from the lines
hoop:
  ring_height_m: 3.05
  ring_inner_diameter_m: 0.45
  ring_rod_diameter_m: 0.02
  ring_centre_from_baseline_m: 1.575
  backboard_from_baseline_m: 1.2  # front face of the board
  backboard_width_m: 1.8
  backboard_height_m: 1.05
  backboard_bottom_m: 2.9
  backboard_thickness_m: 0.03
  support_from_baseline_m: 2.0    # the stand's column behind the end line
reflectivity:
  ground: 0.45                  # varnished wood
  wall: 0.5
  hoop: 0.3                     # orange steel
  backboard: 0.1                # glass: most light passes or reflects away
  stand: 0.4
