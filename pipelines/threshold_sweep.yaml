# The paper's "ILE against the Gibbs convergence threshold": robust-IRL with the Gibbs
# E-step at several thresholds (and the exact E-step as the limit), both domains, one noise.
#   rirl sweep pipelines/threshold_sweep.yaml [--jobs N] [--fast] [--out DIR]
name: threshold_sweep
description: ILE against the Gibbs convergence threshold, both domains
configs:
  - config: ../configs/corridor.yaml
    set: {learn.observation: sound}
  - config: ../configs/patrol.yaml
    set: {learn.observation: fused}
set:
  range.extent: point         # the paper's sighting model: at the cell centre (README, Results)
  learn.bootstrap: 0
  simulate.epochs: 400
  ingest.window: 40
  sound.likelihood: samples
  sound.noise_std: 0.5
axes:
  estep:                      # the exact E-step once, then Gibbs (one start) at each threshold
    - {learn.estep: exact, learn.gibbs_threshold: 0.01}
    - {learn.estep: gibbs, learn.restarts: 0, learn.gibbs_threshold: 0.1}
    - {learn.estep: gibbs, learn.restarts: 0, learn.gibbs_threshold: 0.03}
    - {learn.estep: gibbs, learn.restarts: 0, learn.gibbs_threshold: 0.01}
    - {learn.estep: gibbs, learn.restarts: 0, learn.gibbs_threshold: 0.003}
    - {learn.estep: gibbs, learn.restarts: 0, learn.gibbs_threshold: 0.001}
seeds: 10
methods: [robust]
fast:
  seeds: 2
  set: {simulate.epochs: 60, ingest.window: 20, sound.noise_std: 0.2}
  axes:
    estep:
      - {learn.estep: exact, learn.gibbs_threshold: 0.01}
      - {learn.estep: gibbs, learn.restarts: 0, learn.gibbs_threshold: 0.1}
      - {learn.estep: gibbs, learn.restarts: 0, learn.gibbs_threshold: 0.01}
point_name: "{block}-noise{sound.noise_std}-seed{seed}-{learn.estep}-{learn.observation}-{sound.likelihood}-eps{learn.gibbs_threshold}"
