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
