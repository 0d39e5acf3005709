# Defaults of the player detector (sportcap.detect.DetectorConfig), to be merged into
# configs/pipeline/default.yaml as its `detector` section. Metres, seconds, venue frame (ground at
# z = 0). DetectorConfig.from_dict(section, source) reads it; unknown keys and wrong types are errors.
detector:
  # 1. Crop: inside the venue's activity zone (field plus margin) and this height band.
  z_min_m: -0.3
  z_max_m: 2.6
  # 2. Ground: drop returns at most this high above the ground. The background model already
  # drops the grass, so this is low and costs only the soles of the shoes (a 0.2 m cut would lose
  # ankles and shins). The ground is the floor (z = 0) but where the lowest static returns of a
  # ground_cell_m square of the zone lie more than ground_raise_m above it (a bank, a ramp): there
  # heights are taken from them.
  ground_z_m: 0.08
  ground_cell_m: 1.0
  ground_raise_m: 0.15
  # 3. Background: per sensor, a range image of the farthest surface each beam keeps seeing,
  # learned from the log (no empty-scene capture). Moving = closer than it by margin_m. A cell with
  # no return for sky_s gets an infinite background (sky); one whose returns stay closer for
  # adopt_s takes the closer range (a player standing still that long fades into it).
  background_margin_m: 0.3
  background_adopt_s: 20.0
  background_sky_s: 0.5
  # Columns of a spinning sensor's range image: 0 = learn from its first sweep (and each ring's
  # azimuth offset); non-spinning scanners get a grid of background_bin_deg over elevation x azimuth.
  background_columns: 0
  background_bin_deg: 0.35
  # Learned from the log's first warmup_s before its first frame is detected, so players standing
  # in view at the start are found once they have moved within it.
  background_warmup_s: 5.0
  # A cell whose return, after showing its background, keeps coming back to the nearer surface it
  # showed before (a branch swaying in and out of a beam, a flag, a half-covered edge) flickers:
  # such returns are counted with decay over flicker_tau_s, and a cell above flicker_max gives no
  # foreground.
  background_flicker_tau_s: 30.0
  background_flicker_max: 2.5
  # A sensor that sees beyond its background (by the margin) with more than motion_far_share of
  # its returns (and a tenth of those off it either way) in motion_sweeps sweeps running is judged
  # moving (a vehicle, a swaying or knocked pole): from then on its returns give no foreground. A
  # still one sees beyond it only where a player it had taken for background stepped away.
  motion_far_share: 0.01
  motion_sweeps: 1
  # 4. Clustering on a bird's-eye grid: cell size, and dilation that links cells up to 2 x link_m
  # apart (a far player is a few scan lines 0.2-0.4 m apart).
  cell_m: 0.1
  link_m: 0.2
  # Splitting players in contact by height peaks: a peak is the highest cell within peak_radius_m
  # and at least peak_min_z_m high (crouching players count); two peaks are two players if they
  # are peak_min_sep_m apart and one sensor sees a dip of peak_min_dip_m between them (heads within
  # head_radius_m). Only clusters that one sensor sees with split_min_points points are split; each
  # part keeps part_min_fraction of the points and one below part_max_bottom_m (legs: a part
  # without is an arm or a shoulder). The search is bounded (a vegetated slope is one cluster of
  # thousands of points and hundreds of peaks): a cluster offers its split_max_peaks highest peaks,
  # peaks more than split_max_pair_m apart need no dip (one body reaches less far), and a frame
  # evaluates at most split_max_pairs pairs, the smallest clusters first (22 players in a corner
  # need at most about 25); a cluster beyond that budget is not split by its peaks.
  peak_split: true
  peak_radius_m: 0.25
  peak_min_z_m: 0.7
  peak_min_sep_m: 0.35
  peak_min_dip_m: 0.15
  head_radius_m: 0.15
  split_min_points: 30
  split_max_peaks: 24
  split_max_pairs: 200
  split_max_pair_m: 1.5
  part_min_fraction: 0.2
  part_max_bottom_m: 0.5
  # Tracker predictions within this distance of a cluster count as inside it; a cluster holding
  # two or more, and at least as many as its height peaks gave parts, is split by the nearest
  # prediction (a hand held out beside the head passes for a second head). Such a part needs only
  # predicted_part_min_points points and one below predicted_part_max_bottom_m: a player hidden
  # behind his partner shows a few points of his head and shoulders. The cluster must reach
  # predicted_min_extent_m along the line through the predictions: one body is about 0.5 m across,
  # and two tracks on one player would otherwise keep splitting him between them.
  predicted_radius_m: 0.3
  predicted_part_min_points: 3
  predicted_part_max_bottom_m: 1.0
  predicted_min_extent_m: 0.7
  # 5. Rejection: fewer than min_points points; top outside [min_top_m, max_top_m] (only with
  # reliable_points or more: a far player's few returns may all be below the chest; the low bound
  # keeps fallen and sliding players); wider than max_width_m across its principal axis or longer
  # than max_length_m along it (unsynchronised sensors see a runner up to 0.9 m apart in a frame);
  # long and thin (a crossbar, a net's edge). A keeper in his goal, below the near sensor's
  # view, shows 2-6 points, and four VLP-16 round a pitch see most players with 1-4 (confidence
  # at most 0.39 for one point, 0.63 for two: weak evidence, which the tracker weighs).
  min_points: 1
  reliable_points: 10
  min_top_m: 0.5
  max_top_m: 2.4
  max_width_m: 1.4
  max_length_m: 2.5
  thin_min_length_m: 1.0
  thin_max_width_m: 0.15
  # Confidence = (1 - exp(-points / confidence_points)) x height score x footprint score, in [0, 1].
  confidence_points: 2.0
