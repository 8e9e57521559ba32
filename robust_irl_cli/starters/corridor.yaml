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
  audio_reference: 4.0    # raw audio: intensity = audio_reference * mean((x / 32768)^2)
  audio_rate_hz: 16000    # raw audio: the sample rate when the messages do not say it

topics:
  sound: /rirl/sound_intensity  # std_msgs/msg/Float32 (or Float64) intensity, log time
  audio: /rirl/audio            # or raw audio: audio_common_msgs AudioStamped, AudioData or
                                # AudioDataStamped (docs/own-robot.md has their definitions)
  audio_info: /rirl/audio_info  # audio_common_msgs/msg/AudioInfo: how AudioData is coded
  ground_truth: ""

ingest:
  epoch_seconds: 2.0
  window: 40
  start: first_message
  sound_source: auto      # auto: the Float32 intensity if the log has it, else the raw audio
