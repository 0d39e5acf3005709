# sportcap process: the default pipeline. Sections: venue (a name in configs/venues or a YAML),
# ingest (reading the log), detector (sportcap.detect.DetectorConfig), tracker
# (sportcap.track.TrackerConfig), pose (Sparkle body capture per track, sportcap.sparkle.capture),
# outputs.
# Unknown keys and wrong types are errors that name the key. The detector and tracker defaults
# and what each setting means are documented in configs/pipeline/detector.yaml and tracker.yaml;
# a section here only needs the keys it changes.
venue: football
ingest:
  # Frames decoded ahead in a thread while the other stages work on the current one (the same
  # outputs; memory holds this many frames more). 0: read in the main thread.
  read_ahead: 4
outputs:
  rrd: true          # session.rrd for rerun
  result_mcap: true  # result.mcap for Foxglove
  meshes: false      # body meshes in session.rrd: about 160 kB a body a frame (10 s of 22 players: 350 MB)
  # session.rrd ends with rerun's footer (a manifest of every chunk, for random access; rerun's
  # RrdReader.store() needs it). The writer holds the manifest in memory until the file closes:
  # up to about 2 kB a frame with 22 players, up to about 125 MB over a 90-minute match
  # (docs/measurements.md; tools/bench_rrd_memory.py). false leaves it out (rerun then reads the
  # file front to back, as its legacy format); `rerun rrd optimize session.rrd -o OUT.rrd` adds it
  # afterwards (it loads the whole recording).
  rrd_footer: true
pose:
  # Sparkle on every confirmed track's points; writes bodies.npz and skeletons in both viewers.
  # checkpoint: path/to/sparkle.pt   # default sportcap/sparkle/assets/sparkle_cpu.pt
  enabled: true
  # Frames between network windows (0: half the checkpoint's window), so each frame is in
  # window / stride windows; frames leave the stage up to a window later. 8, the shipped
  # checkpoint's window: each frame in one window, so the network and the fit run once a frame,
  # and seam_weight smooths the seams between windows. 0 (half the window): each frame in two
  # windows, blended, 2-3 mm lower errors at about half the frame rate (`--config fit`). A
  # checkpoint with another window needs its own.
  stride: 8
  # A frame's body: the mean of the windows it is in, weighted by its place in each (the middle
  # counts most; rotations by their chordal mean). false: the window it is most central in.
  blend: true
  # The bodies smoothed over time about every window-th frame (the seams between windows at the
  # stride 8 here; sparkle.smooth): 3 frames each side move, minimising this weight x their squared
  # accelerations + their squared moves (sparkle.temporal.seam_smoother). 0.25 was chosen on the
  # seed-201 session: J Err(L) 2-3 mm lower and Accel Err(L) a third lower on the three held-out
  # sessions (docs/body_fit.md); frames then leave the stage up to a window later. 0: not smoothed.
  seam_weight: 0.25
  # Points per track and frame given to the network (farthest point sampled beyond).
  max_points: 256
  # The temporal step after the network: each window's joints smoothed (acceleration weight, in
  # units of a fully confident joint's position term) and its bone lengths made constant.
  temporal: true
  accel_weight: 0.1
  # Also run each window's mirror image (left and right swapped) and average the two bodies:
  # twice the network's work for a test-time average, 5 mm lower J Err(L) on held-out windows
  # (docs/measurements.md); with stride 8 it costs what stride 4 without it does.
  mirror: true
  # Run the network's perception in bfloat16 (the solver and the fit stay float32): on a CPU with
  # bfloat16 instructions (AVX512-BF16, AMX) the pose stage is faster for the same bodies to
  # 0.1 mm; on one without them it is several times slower (docs/measurements.md), so it is off.
  bf16: false
  # The fit of each window's solved bodies to the track's points (sportcap.sparkle.fit): with it
  # J Err(L) 4-6 mm and J Err(G) 10-16 mm lower on the held-out sessions, at stride 8 faster than
  # the network alone at stride 0 (docs/body_fit.md says how each setting was chosen).
  # iterations: 0 turns it off.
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
detector:
  # 1. Crop: inside the venue's activity zone (field plus margin) and this height band.
  z_min_m: -0.3
  z_max_m: 2.6
  # 2. Ground: drop returns at most this high. The background model already drops the grass, so
  # this is low and costs only the soles of the shoes (a 0.2 m cut would lose ankles and shins).
  # A crowned or sloped pitch needs more, or a ground model.
  ground_z_m: 0.08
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
  # 4. Clustering on a bird's-eye grid: cell size, and dilation that links cells up to 2 x link_m
  # apart (a far player is a few scan lines 0.2-0.4 m apart).
  cell_m: 0.1
  link_m: 0.2
  # Splitting players in contact by height peaks: a peak is the highest cell within peak_radius_m
  # and at least peak_min_z_m high (crouching players count); two peaks are two players if they
  # are peak_min_sep_m apart and one sensor sees a dip of peak_min_dip_m between them (heads within
  # head_radius_m). Only clusters that one sensor sees with split_min_points points are split; each
  # part keeps part_min_fraction of the points and one below part_max_bottom_m (legs: a part
  # without is an arm or a shoulder).
  peak_split: true
  peak_radius_m: 0.25
  peak_min_z_m: 0.7
  peak_min_sep_m: 0.35
  peak_min_dip_m: 0.15
  head_radius_m: 0.15
  split_min_points: 30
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
  # view, shows 2-6 points; a 2-point cluster's confidence (at most 0.28) only lets it extend a track.
  min_points: 2
  reliable_points: 10
  min_top_m: 0.5
  max_top_m: 2.4
  max_width_m: 1.4
  max_length_m: 2.5
  thin_min_length_m: 1.0
  thin_max_width_m: 0.15
  # Confidence = (1 - exp(-points / confidence_points)) x height score x footprint score, in [0, 1].
  confidence_points: 6.0
tracker:
  # Detection confidence: >= high_thresh can start, extend and re-find tracks; [low_thresh, high_thresh)
  # only extends tracks matched in the previous frame; below is ignored. Confirmed and lost tracks
  # take both kinds in one assignment (not ByteTrack's cascade of passes), whose cost adds
  # confidence_weight x -ln(confidence): a track must not lose its own detection, a point short of
  # high_thresh, to a neighbour that takes it for the high-confidence one between them, nor a
  # runner's lost track his reappearing detection to the active track of the player he passed.
  high_thresh: 0.5
  low_thresh: 0.1
  confidence_weight: 3.0
  # Gates: squared Mahalanobis distance on x, y with the innovation covariance (11.83 = 99.73%
  # for 2 dof; at 9.21 = 99% the 1% of true detections left out, mostly while a player
  # accelerates hard, cost identities), and a hard distance gate that widens by
  # lost_gate_growth_mps per second a track has coasted (a hidden player may stop or turn), up to
  # lost_gate_max_m.
  chi2_gate: 11.83
  gate_m: 2.5
  lost_gate_growth_mps: 4.0
  lost_gate_max_m: 10.0
  # Life cycle: a new track is confirmed after min_hits matched frames within its first
  # confirm_window frames and deleted as soon as that is out of reach (confirm_window = min_hits:
  # deleted on its first miss). A confirmed track that misses a frame is lost; it coasts and can
  # be re-found while it has gone no more than max_lost_s without a detection.
  min_hits: 3
  confirm_window: 4
  max_lost_s: 2.0
  # Motion and measurement model: white acceleration (players accelerate at 4-6 m/s^2; at 4 the
  # filter lags behind hard accelerations enough to lose some), cluster
  # centre noise meas_sigma_m at meas_ref_points points or more (larger for sparser clusters, as
  # 1/sqrt(n)), velocity unknown at birth.
  accel_sigma_mps2: 5.0
  meas_sigma_m: 0.12
  meas_ref_points: 20.0
  init_velocity_sigma_mps: 5.0
  # Height (top of the cluster, a player's stature): measurement noise at meas_ref_points points
  # or more (larger for sparser clusters, whose head may fall between scan lines) and a slow
  # random-walk rate (m per sqrt(s)). Its negative log-likelihood is added to the association
  # cost, the squared standardised difference capped at height_chi2_cap (a jump, a crouch, a
  # missing head): players in contact differ in height more often than in position.
  height_sigma_m: 0.1
  height_rate_sigma: 0.05
  height_chi2_cap: 9.0
  # A runner seen by two sensors far apart in time can give two clusters up to a metre apart: an
  # unmatched detection inside the gates of a track matched in the frame, seen at least this much
  # earlier or later than that track's detection, starts no new track.
  duplicate_min_dt_s: 0.03
  # A detection closer than this to the detection of a confirmed or lost track matched in the
  # frame is a fragment of that player (an arm held out or raised, a leg mid-stride, cut off by
  # the head-peak split): it starts no track and feeds no tentative one. Over corner seeds
  # 101-103 and open play seed 102, 134 of 137 such would-be births within 0.55 m had the same
  # nearest player as their neighbour; a new player beside a tracked one waits until they are
  # this far apart.
  birth_min_sep_m: 0.55
  # Weight of a new detection in the exponentially smoothed size.
  size_smoothing: 0.3
  # OC-SORT: on re-finding a track, re-run its filter along the straight line from its last
  # detection, so it does not keep the velocity it had before the gap.
  oc_reupdate: true
  # Also report lost tracks (state "lost", predicted position) for this long without a detection;
  # 0 reports only tracks matched in the frame.
  report_lost_s: 0.0
