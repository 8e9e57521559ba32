# A starter config for learning your own patroller's reward (written by `rirl init`).
# Every key is in docs/config.md of robust-irl; docs/own-robot.md walks through this file.
# The map is map_server's (map.yaml + map.pgm beside this file): replace them with your
# floor's (`ros2 run nav2_map_server map_saver_cli -f map`), or delete `map_file` and keep
# `hiding_spot` and `goal` to take the map from your log's /map topic
# (`rirl init DIR --from LOG` fills a config from a log instead: topics, frames, the map).
domain:
  kind: patrol
  name: my-patrol
  cell_size: 1.0          # metres per cell: the model moves one cell per epoch, so about
                          # the patroller's speed (m/s) x ingest.epoch_seconds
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
  logs: [robot.mcap]      # your logs, relative to this file

sound:
  k_move: 1.0             # loudness of the moving patroller (intensity at 1 m) ...
  k_turn: 0.6             # ... turning in place ...
  k_stop: 0.3             # ... and standing still: a guess, which calibrate corrects
  calibrate: true         # learn the three gains and the noise with the reward
  noise_std: 0.02         # only for `rirl simulate`: learning estimates the noise
  audio_reference: 4.0    # raw audio: intensity = audio_reference * mean((x / 32768)^2)
  audio_rate_hz: 16000    # raw audio: the sample rate when the messages do not say it

topics:                   # your robot's topic names
  sound: /rirl/sound_intensity  # std_msgs/msg/Float32 (or Float64) intensity, log time
  audio: /rirl/audio            # or raw audio: audio_common_msgs AudioStamped, AudioData or
                                # AudioDataStamped (docs/own-robot.md has their definitions)
  audio_info: /rirl/audio_info  # audio_common_msgs/msg/AudioInfo: how AudioData is coded
  range: /rirl/range_sighting   # geometry_msgs/msg/PointStamped sightings, header.stamp
  scan: /scan                   # sensor_msgs/msg/LaserScan (used when there are no sightings)
  ground_truth: ""              # none on a real robot

ingest:
  epoch_seconds: 2.0      # how long one decision of the patroller takes, in seconds
  window: 40              # epochs per learning window
  start: first_message    # epoch 0 starts at the first sensor message (or set start_time)
  sound_source: auto      # auto: the Float32 intensity if the log has it, else the raw audio
  range_source: auto      # auto: the sightings if the log has them, else the LaserScans
