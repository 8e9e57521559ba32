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
