# An office floor: an L-shaped ring of 1 m corridors round an L-shaped block of rooms, the
# learner in a doorway H at the east end of the bottom corridor. Carpet and acoustic
# ceiling tiles, a higher ceiling: more absorbent than the hallway, RT60 about 0.3 s.
domain:
  kind: patrol
  name: office-patrol
  cell_size: 1.0
  slip: 0.1
  discount: 0.95
  reward:
    moved_forward: 1.0
    turned: -0.5
  patrol:
    map: |
      ##########
      #...G....#
      #.######.#
      #.#    #.#
      #.#    #.#
      #.#    #.######
      #.#    #......#
      #.#    ######.#
      #.###########.#
      #.............H
      ###############
    view_range: 5.0
room:
  height: 2.7
  absorption: 0.30
  scattering: 0.2
  ism_order: 3
  rays: 1000
  tail_step: 0.5
  mic_height: 0.30
  source_height: 0.20
