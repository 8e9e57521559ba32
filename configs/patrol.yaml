# The hallway patrol (paper: "Penetrating a Patrol").
# A Turtlebot patrols a ring-shaped hallway that passes the goal G; the learner hides in
# the doorway H at the end of the bottom hallway, hears the patroller everywhere and sees it with its range finder when in view.
domain:
  kind: patrol
  name: hallway-patrol
  cell_size: 1.0          # metres per cell
  slip: 0.1               # intended action w.p. 0.9, each other w.p. 0.1/3
  discount: 0.95
  reward:
    moved_forward: 1.0
    turned: -0.5
  patrol:
    # '#' or ' ' wall, '.' hallway, 'G' goal, 'H' hiding spot. North is up.
    map: |
      ###############
      #......G......#
      #.###########.#
      #.#         #.#
      #.###########.#
      #.............H
      ###############
    view_range: 5.0       # metres from H, in line of sight

learn:
  methods: [robust, mlt]  # what rirl run learns with (also: viterbi, oracle)
  observation: fused        # sound, range or fused (sound + range)
  estep: exact            # exact forward-backward, or gibbs (the paper's sampler)
  l2: 0.01                # ridge on the reward weights

run:
  logs: [../data/patrol.mcap] # relative to this file; made by the commands in data/README.md
