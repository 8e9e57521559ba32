# The paper's ILE-against-noise figures: both domains, sound noise from negligible to where
# the baseline fails, robust-IRL (exact and Gibbs E-steps), the most likely trajectory
# baseline and the oracle, 10 seeds per point.
#   rirl sweep pipelines/noise_sweep.yaml [--jobs N] [--fast] [--out DIR]
name: noise_sweep
description: ILE against sound noise, both domains, exact and Gibbs E-steps
configs:
  - config: ../configs/corridor.yaml
    set: {learn.observation: sound}   # the corridor has no range finder
  - config: ../configs/patrol.yaml
    set: {learn.observation: fused}
set:
  range.extent: point         # the paper's sighting model: at the cell centre (README, Results)
  learn.bootstrap: 0          # no bootstrap per point: the intervals are over seeds
  simulate.epochs: 400
  ingest.window: 40
  sound.likelihood: samples
  learn.gibbs_threshold: 0.01
axes:
  sound.noise_std: [0.001, 0.05, 0.1, 0.2, 0.5, 1.0]
  estep:                      # the exact E-step as rirl learn runs it (four restarts); the
    - {learn.estep: exact}    # paper's Gibbs EM from one start, as the paper runs it (restarts
    - {learn.estep: gibbs, learn.restarts: 0}  # would make the sweep's largest cost 5x)
seeds: 10
methods: [robust, mlt, oracle]
fast:                         # a smoke version of a minute or two (CI runs it)
  seeds: 2
  set: {simulate.epochs: 60, ingest.window: 20}
  axes:
    sound.noise_std: [0.001, 0.5]
point_name: "{block}-noise{sound.noise_std}-seed{seed}-{learn.estep}-{learn.observation}-{sound.likelihood}-eps{learn.gibbs_threshold}"
