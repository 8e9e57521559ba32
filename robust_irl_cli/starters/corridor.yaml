# A starter config for the drone corridor (written by `rirl init --domain corridor`).
# Every key is in docs/config.md of robust-irl.
domain:
  kind: corridor
  name: my-corridor
  reward:                 # only for `rirl simulate` and for scoring
    moved_forward: 1.0
    turned_around: -0.5

learn:
  methods: [robust, mlt]
  observation: sound      # the corridor's learner only hears the drone
  l2: 0.01
  bootstrap: 100

run:
  logs: [robot.mcap]      # your logs, relative to this file

sound:
  k_move: 1.0
  k_turn: 0.6
  k_stop: 0.3
  calibrate: false        # with sound alone, loudness trades against distance

topics:
  sound: /rirl/sound_intensity
  ground_truth: ""

ingest:
  epoch_seconds: 2.0
  window: 40
  start: first_message
