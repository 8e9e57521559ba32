# Everything behind the README's figures: the three grids in one sweep (one cluster, one
# cache, logs shared), each grid's results in a folder of its name, then one report.
#   rirl sweep pipelines/paper.yaml [--jobs N] [--fast] [--out DIR]
name: paper
include:
  - noise_sweep.yaml
  - threshold_sweep.yaml
  - observation_models.yaml
