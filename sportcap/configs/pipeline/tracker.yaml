# Defaults of the ground-plane player tracker (sportcap.track.TrackerConfig), to be merged into
# configs/pipeline/default.yaml as its `tracker` section. Metres, seconds, venue frame.
tracker:
  # Detection confidence: >= high_thresh can start, extend and re-find tracks; [low_thresh, high_thresh)
  # only extends tracks matched in the previous frame or lost for at most lost_low_s (a sparse
  # rig, four VLP-16 round a pitch, sees most players with 1-4 points, some frames none); below
  # is ignored. Confirmed and lost tracks
  # take both kinds in one assignment (not ByteTrack's cascade of passes), whose cost adds
  # confidence_weight x -ln(confidence): a track must not lose its own detection, a point short of
  # high_thresh, to a neighbour that takes it for the high-confidence one between them, nor a
  # runner's lost track his reappearing detection to the active track of the player he passed.
  high_thresh: 0.3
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
  lost_low_s: 1.0
  # Motion and measurement model: white acceleration (players accelerate at 4-6 m/s^2; at 4 the
  # filter lags behind hard accelerations enough to lose some), cluster
  # centre noise meas_sigma_m at meas_ref_points points or more (larger for sparser clusters, as
  # 1/sqrt(n)), velocity unknown at birth.
  accel_sigma_mps2: 5.0
  meas_sigma_m: 0.12
  meas_ref_points: 5.0
  init_velocity_sigma_mps: 5.0
  # Height (top of the cluster, a player's stature): measurement noise at meas_ref_points points
  # or more (larger for sparser clusters, whose head may fall between scan lines) and a slow
  # random-walk rate (m per sqrt(s)). Its negative log-likelihood is added to the association
  # cost, the squared standardised difference capped at height_chi2_cap (a jump, a crouch, a
  # missing head): players in contact differ in height more often than in position.
  height_sigma_m: 0.1
  height_rate_sigma: 0.05
  height_chi2_cap: 9.0
  # Kit and skin: each track's log median intensity (reflectivity), learned slowly (exponential
  # smoothing intensity_smoothing) from detections of its own, not while a track within
  # appearance_min_sep_m of it has none in the frame (a cluster of two players in contact mixes
  # their kits). The squared difference over its spread plus intensity_sigma^2, capped at
  # intensity_chi2_cap, is added to the cost: opponents in contact wear different kits.
  intensity_sigma: 0.1
  intensity_chi2_cap: 9.0
  intensity_smoothing: 0.1
  appearance_min_sep_m: 1.0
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
  # Also report lost tracks (state "lost", predicted position) for this long without a detection
  # (a sparse rig misses a far player in one frame in eight); 0 reports only tracks matched in the
  # frame.
  report_lost_s: 0.7
  # The offline pass (sportcap.track.offline; `sportcap process --offline`): the output held
  # offline_lag_s back; a spell of contact between two tracks exchanges their identities when
  # their looks (median log intensity, sigma offline_intensity_sigma, and top, sigma
  # offline_height_sigma_m, over offline_window_s each side, from uncrowded frames) fit each
  # other's better than their own by offline_margin (chi-square); a track that ended continues as
  # one started at most offline_link_max_s later, within a metre plus offline_link_speed_mps x the
  # gap, that looks like it.
  offline: false
  offline_lag_s: 12.0
  offline_window_s: 3.0
  offline_contact_m: 1.0
  offline_margin: 6.0
  offline_intensity_sigma: 0.08
  offline_height_sigma_m: 0.1
  offline_link_max_s: 4.0
  offline_link_speed_mps: 7.0
