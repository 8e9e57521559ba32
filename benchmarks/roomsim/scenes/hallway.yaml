# The bundled hallway patrol (configs/patrol.yaml): a ring of 1 m hallway round a central
# block, the learner in the doorway H at the east end of the bottom hallway. Painted block
# walls, a vinyl floor, a plaster ceiling: hard surfaces, RT60 about 0.35 s.
domain_config: ../../../configs/patrol.yaml   # relative to this file
room:
  height: 2.5             # metres, floor to ceiling (the map extruded)
  absorption: 0.22        # energy absorption of every surface (one broadband coefficient)
  scattering: 0.15        # share of reflected energy scattered diffusely (ray tracing)
  ism_order: 3            # image sources up to this order, exact for each chunk's position
  rays: 1000              # ray tracing for the late reverberation (the tail bank)
  tail_step: 0.5          # metres: the tail bank's lattice
  mic_height: 0.30        # the learner's microphone, metres above the floor
  source_height: 0.20     # the patroller's drive motors
