# rirl config for office-s1-intensity.mcap (benchmarks/roomsim, scene office, seed 1).
# The map comes from the log's /map; the reward is the true one, for scoring only.
domain:
  kind: patrol
  name: office-roomsim
  cell_size: 1.0
  slip: 0.1
  discount: 0.95
  reward:
    moved_forward: 1.0
    turned: -0.5
  patrol:
    hiding_spot:
    - 14.5
    - 1.5
    goal:
    - 4.5
    - 9.5
    view_range: 5.0
learn:
  methods:
  - robust
  - mlt
  observation: fused
run:
  logs:
  - office-s1-intensity.mcap
sound:
  calibrate: true
range:
  laser_scan: true
  body_radius: 0.18
  scan_range_max: 5.0
topics:
  scan: /scan
  tf_static: /tf_static
  ground_truth: ''
  sound: /sound_level
ingest:
  epoch_seconds: 2.0
  window: 40
  start: first_message
  range_source: scan
  sound_source: intensity
