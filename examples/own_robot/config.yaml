# The own-robot example: `rirl init examples/own_robot`, then edited for the robot that
# write_log.py plays (its topics, its 2.5 s epochs, its frames on /tf_static).
# Every key is in docs/config.md; docs/own-robot.md walks through this file.
# The map is map_server's (map.yaml + map.pgm beside this file): replace them with your
# floor's (`ros2 run nav2_map_server map_saver_cli -f map`), or delete `map_file` and keep
# `hiding_spot` and `goal` to take the map from your log's /map topic.
domain:
  kind: patrol
  name: my-patrol
  cell_size: 1.0          # metres per cell: the model moves one cell per epoch, so about
                          # the patroller's speed (0.4 m/s) x ingest.epoch_seconds (2.5 s)
  slip: 0.1               # the patroller does what it meant w.p. 0.9
  discount: 0.95
  reward:                 # only for `rirl simulate` and for scoring; your robot's is unknown
    moved_forward: 1.0
    turned: -0.5
  patrol:
    map_file: map.yaml    # relative to this file
    hiding_spot: [14.5, 1.5]  # metres in the map frame: where the learner listens
    goal: [7.5, 5.5]          # metres in the map frame: a hallway cell to reach
    view_range: 5.0       # metres from the hiding spot, in line of sight

learn:
  methods: [robust, mlt]  # robust-IRL and the most likely trajectory baseline
  observation: fused      # sound, range or fused (sound + range)
  l2: 0.01                # ridge on the reward weights
  bootstrap: 100          # refits for the intervals of the learned weights

run:
  logs: [robot.mcap]      # your logs, relative to this file: `python write_log.py robot.mcap`

sound:
  k_move: 1.0             # loudness of the moving patroller (intensity at 1 m) ...
  k_turn: 0.6             # ... turning in place ...
  k_stop: 0.3             # ... and standing still: a guess, which calibrate corrects
  calibrate: true         # learn the three gains and the noise with the reward
  noise_std: 0.02         # only for `rirl simulate`: learning estimates the noise

topics:                   # your robot's topic names
  sound: /mic/intensity         # std_msgs/msg/Float32 (or Float64) intensity, log time
  range: /tracker/position      # geometry_msgs/msg/PointStamped sightings, header.stamp
  scan: /scan                   # sensor_msgs/msg/LaserScan (used when there are no sightings)
  ground_truth: ""              # none on a real robot

ingest:
  epoch_seconds: 2.5      # how long one decision of the patroller takes, in seconds
  window: 40              # epochs per learning window
  start: first_message    # epoch 0 starts at the first sensor message (or set start_time)
