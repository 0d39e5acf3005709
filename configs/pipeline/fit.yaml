# sportcap process --config fit: the default pipeline plus the fit of each body to its points
# (sportcap.sparkle.fit), for offline analysis: better bodies at about 60 % of the default's
# frame rate (README, Body capture, has the numbers). Every key not given here is the default's
# (configs/pipeline/default.yaml).
pose:
  fit:
    # Gauss-Newton iterations per window (0: no fit), and iterations between searches for each
    # point's vertex.
    iterations: 5
    refresh: 1
    # Temporal basis functions of each correction over the window: polynomials of degree below
    # this (the window's 8 or more: a correction per frame, a solve six times the size).
    basis: 5
    # Geman-McClure scale: a point this far from the body counts half, a far one at most 1.
    sigma_m: 0.08
    # Weight of the point-to-point distance beside the point-to-plane one.
    tangent_weight: 0.1
    # Deviation from the network's rotation (radians) / pelvis (metres) that costs as much as
    # two points at sigma_m.
    prior_rad: 0.5
    prior_m: 0.1
    # Weight of the corrections' squared accelerations over the window, relative to the prior.
    accel_weight: 4.0
    # Body vertices fitted (farthest point sampled on the template) and points per player and
    # frame (farthest point sampled beyond).
    vertices: 512
    points: 64
