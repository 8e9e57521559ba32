# The drone corridor (paper: "Learning Drone Reconnaissance Routine").
# A drone patrols a straight corridor; the learner hides off its end and only hears it.
domain:
  kind: corridor
  name: drone-corridor
  cell_size: 1.0          # metres per cell
  slip: 0.1               # intended action w.p. 0.9, each other w.p. 0.05
  discount: 0.95          # for ILE / EVD
  reward:                 # the drone's true reward weights
    moved_forward: 1.0
    turned_around: -0.5
  corridor:
    length: 20            # cells
    listener: [-1.0, 1.0] # metres: hidden off the corridor's west end

learn:
  methods: [robust, mlt]  # what rirl run learns with (also: viterbi, oracle)
  observation: sound        # sound, range or fused (sound + range)
  estep: exact            # exact forward-backward, or gibbs (the paper's sampler)
  l2: 0.01                # ridge on the reward weights

run:
  logs: [../data/corridor.mcap] # relative to this file; made by the commands in data/README.md

# --- sensors and logs (rirl simulate / info / ingest); every key shows its default ---
sound:                    # microphone at the listener: k / r^2 + Gaussian noise
  k_move: 1.0             # loudness of a moving source (intensity at 1 m); also the fit's reference
  k_turn: 0.6             # loudness while turning
  k_stop: 0.3             # loudness while stationary
  sample_rate_hz: 20.0
  coverage: 0.5           # fraction of each epoch with samples
  coverage_mode: start    # start: the first part of each epoch; random: a random window
  noise_std: 0.02         # additive noise std on intensity
  raw_audio: false        # also write int16 PCM audio (audio_common_msgs/AudioStamped)
  audio_rate_hz: 16000
  audio_chunk: 512        # samples per audio message
  audio_reference: 4.0    # intensity = audio_reference * mean((x / 32768)^2)
  likelihood: samples     # learning's sound emission: samples | params
  model_noise: 0.001      # params emission: Sigma_0 = model_noise^2 I
  calibrate: false        # learn k_move, k_turn, k_stop and the noise with the reward
  calibrate_tol: 0.0001
  calibrate_max_rounds: 50
  model: ideal            # ideal: k / r^2 + additive noise; room: floor, reverberation, walls, learned
  noise_law: auto         # room model: power (log-normal) | additive | auto
  exponent: null          # room model: distance exponent; null: learned in [1, 3]
  wall_transmission: null # room model: power share through one wall; null: learned
  outliers: null          # room model: share of epochs no motion explains; null: learned; 0: off
range:                    # range finder at the listener
  enabled: true
  rate_hz: 5.0            # sightings (or scans) per second
  noise_std: 0.05         # sighting position noise, metres
  detect_prob: 0.9
  unseen: none            # learning: none | negative
  extent: cell            # learning: cell (the position anywhere in its cell) | point (the paper)
  laser_scan: false       # write sensor_msgs/LaserScan instead of PointStamped sightings
  scan_beams: 360
  scan_fov_deg: 360.0
  scan_yaw_deg: 0.0
  scan_range_min: 0.05
  scan_range_max: 5.0     # = domain.patrol.view_range: the scanner sees the field of view
  scan_noise_std: 0.005
  body_radius: 0.2        # the expert's round body, metres
  scan_min_gap: 0.3       # ingest: foreground = this much shorter than the background
  scan_min_beams: 2
  scan_cluster_gap: 0.3
  background_scans: 300   # ingest: background from the first this many scans
simulate:
  epochs: 400
  epoch_seconds: 2.0      # decision epoch duration D
  policy: optimal         # optimal | soft
  temperature: 0.5        # soft policy: pi ~ exp(Q* / temperature)
  start_state: ""         # empty: drawn from the start distribution
  seed: 0
  start_time: 1700000000.0  # log time of epoch 0 (a fixed origin, not the wall clock)
  frame_id: map
  sensor_frames: false    # true: scans and sightings in the range finder's frame + /tf_static
  sensor_frame: base_laser
  sensor_mount: [0.2, 0.1, 0.35, 90.0]  # the range finder on base_link: x, y, z, yaw (deg)
topics:                   # defaults match the simulator; an empty ground_truth writes none
  sound: /rirl/sound_intensity
  audio: /rirl/audio
  audio_info: /rirl/audio_info
  range: /rirl/range_sighting
  scan: /scan
  ground_truth: /rirl/ground_truth
  tf_static: /tf_static   # tf2_msgs/msg/TFMessage: sensor frames' poses
  tf: /tf                 # read only to say why a frame that needs it is refused
ingest:
  epoch_seconds: null     # null: the log's own (rirl metadata), else simulate.epoch_seconds
  window: 40              # epochs per learning window (H)
  start: auto             # auto: ground truth's epoch 0, else the first sensor message
  start_time: null        # seconds; overrides start
  min_samples: 8          # fewer sound samples in an epoch: no fit
  sound_source: auto      # auto | intensity | audio
  range_source: auto      # auto | sightings | scan | none
  check_clock: true       # warn when another epoch grid fits the sound clearly better
  stamp_tolerance: null   # seconds between header.stamp and log time; null: one epoch
frames:                   # learning works in the map frame (docs/frames.md)
  map_frame: map
  static: {}              # poses of frames the log's /tf_static does not place
  view_margin: 0.25       # metres: a sighting this near a viewed cell counts as in view
