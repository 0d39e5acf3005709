# sportcap analytics: the physical, body and team metrics of a processed session (players.csv,
# team.csv, report.html). docs/analytics.md defines every metric; a file needs only the keys it
# changes (the rest keep these values).
kinematics:
  # How speed is derived from the tracks: savgol (Savitzky-Golay fit of a polynomial of degree
  # polyorder to window_s of positions, differentiated), rts (constant-velocity Kalman filter and
  # Rauch-Tung-Striebel smoother, filterpy; accel_sigma_mps2 and pos_sigma_m), tracker (the
  # tracker's own filtered velocities) or raw (central differences). savgol 0.9 s / 2: within
  # 1 % of the best speed RMSE against the simulator's true speed, with lower distance and
  # top-speed errors than the others that close (docs/analytics.md, tools/kinematics_study.py).
  filter: savgol
  window_s: 0.9
  polyorder: 2
  accel_sigma_mps2: 3.0
  pos_sigma_m: 0.1
  # A track's rows further apart than this split it into segments: gaps up to it are bridged by
  # a straight line, longer ones count no time and no distance.
  max_gap_s: 1.0
  # Artefacts: speeds above max_speed_mps (36 km/h) and accelerations beyond max_accel_mps2 are
  # capped to them and counted (speed_spikes, accel_spikes).
  max_speed_mps: 10.0
  max_accel_mps2: 9.0
physical:
  # Lower edges of the speed bands (km/h); the last band is open. players.csv: band1_m ... bandN_m.
  speed_bands_kmh: [0.0, 7.0, 15.0, 20.0, 25.0]
  # A sprint: speed at least sprint_kmh held at least sprint_min_s.
  sprint_kmh: 25.0
  sprint_min_s: 1.0
  # A high-intensity acceleration (deceleration): at least accel_mps2 (at most -accel_mps2)
  # held at least accel_min_s.
  accel_mps2: 3.0
  accel_min_s: 0.5
  # Distance covered above this metabolic power (di Prampero) is high_power_distance_m.
  high_power_wkg: 20.0
body:
  # A step: the ankles' separation along the body's forward axis changes sign, past
  # step_hysteresis_m either side. Cadence and stride use steps at most max_step_interval_s apart.
  step_hysteresis_m: 0.08
  max_step_interval_s: 1.0
  # A jump: the lower foot at least jump_clearance_m above its ground level for jump_min_s,
  # the pelvis rising at least jump_min_height_m.
  jump_clearance_m: 0.15
  jump_min_s: 0.2
  jump_min_height_m: 0.1
  # Body lean is averaged over the frames at this speed or faster (sprints).
  lean_min_kmh: 25.0
teams:
  # The team standing in this half (left: -x) at the first kick-off formation is home.
  home_side: left
  players_per_team: 11
  # A kick-off formation: at least kickoff_min_tracks tracks, kickoff_still_fraction of them
  # under kickoff_max_speed_mps, for kickoff_hold_s; each half holds at most players_per_team
  # + 1 (a referee) of those on the pitch (tracks outside the touchlines are officials: other).
  kickoff_min_tracks: 10
  kickoff_still_fraction: 0.8
  kickoff_max_speed_mps: 1.0
  kickoff_hold_s: 0.5
  # A track first seen at most this long after a formation, continuing no other, counts as in
  # it, in the half where it was first seen (the tracker confirms far players late).
  kickoff_grace_s: 3.0
  # A track born later inherits the team, jersey and name of a track that ended at most
  # inherit_max_gap_s before, within inherit_radius_m + inherit_speed_mps x the gap of its
  # birth place (the nearest such); one that continues none joins the team with fewer than
  # players_per_team tracks on the pitch then (both: the team of the nearest ended track).
  inherit_max_gap_s: 10.0
  inherit_radius_m: 2.0
  inherit_speed_mps: 6.0
shape:
  # Shape values leave the keeper out (a team's player nearest its own goal); the outfield
  # players sorted from the back form lines in these proportions (4-4-2).
  exclude_keeper: true
  lines: [4, 4, 2]
report:
  # Heatmap cells along the pitch's length and width; players drawn: at most max_players, each
  # on the pitch at least min_time_s.
  heatmap_bins: [21, 14]
  max_players: 40
  min_time_s: 10.0
