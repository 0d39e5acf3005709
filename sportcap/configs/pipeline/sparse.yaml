# sportcap process --config sparse: the default pipeline for a sparse rig, four VLP-16 round a
# pitch (configs/sensors/football-4x-vlp16.yaml), which sees most players with 1-4 points and some
# frames none. A single point is a detection, weighed by its count (confidence at most 0.39 for
# one point, 0.63 for two), and a detection of 0.3 or more starts, confirms, extends and re-finds
# tracks.
# On a dense rig these settings gain nothing and a static scene's few-point clutter passes for
# players; docs/tracking.md has the numbers both ways and the commands. Every key not given
# here is the default's (configs/pipeline/default.yaml). The tracks' predictions split merged
# players among them as they are: a player of a few points has no upper body to centre them on.
detector:
  min_points: 1
  confidence_points: 2.0
  predicted_refine: 0
tracker:
  high_thresh: 0.3
  weak_min_hits: 0  # weak hits confirm no track here: single points of clutter kept tentative ones going
  # A lost track here is mostly a far player unseen for a few frames, not one hidden in contact:
  # he runs on as he was (decaying his velocity cost IDF1 0.965 -> 0.955 on the held-out rig).
  lost_velocity_tau_s: 0
