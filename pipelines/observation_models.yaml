# Robust-IRL's observation models against sound noise: sound with the exact samples
# likelihood, sound with the paper's params likelihood, range only, and fused sound + range
# (patrol; the corridor has no range finder, so there: both sound likelihoods).
#   rirl sweep pipelines/observation_models.yaml [--jobs N] [--fast] [--out DIR]
name: observation_models
description: the sound likelihoods, range only and fused, against sound noise
configs:
  - config: ../configs/patrol.yaml
    axes:
      model:
        - {learn.observation: sound, sound.likelihood: samples}
        - {learn.observation: sound, sound.likelihood: params}
        - {learn.observation: range, sound.likelihood: samples}
        - {learn.observation: fused, sound.likelihood: samples}
  - config: ../configs/corridor.yaml
    axes:
      model:
        - {learn.observation: sound, sound.likelihood: samples}
        - {learn.observation: sound, sound.likelihood: params}
set:
  range.extent: point         # the paper's sighting model: at the cell centre (README, Results)
  learn.bootstrap: 0
  simulate.epochs: 400
  ingest.window: 40
  learn.estep: exact
  learn.gibbs_threshold: 0.01
axes:
  sound.noise_std: [0.001, 0.1, 0.2, 0.5, 1.0]
seeds: 10
methods: [robust, mlt]
fast:
  seeds: 2
  set: {simulate.epochs: 60, ingest.window: 20}
  axes:
    sound.noise_std: [0.001, 0.5]
point_name: "{block}-noise{sound.noise_std}-seed{seed}-{learn.estep}-{learn.observation}-{sound.likelihood}-eps{learn.gibbs_threshold}"
