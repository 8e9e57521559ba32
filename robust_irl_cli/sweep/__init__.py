"""Sweeps: a grid of experiment points run on a Dask distributed cluster (``rirl sweep``).

- ``grid``: the grid file's frozen, self-validating record and its expansion to points
  (pure: no files, no Dask);
- ``gridfile``: reading a grid file (and the grids it includes) from disk;
- ``plan``: each point's config, simulated log and Dask keys, from the grid (reads configs);
- ``points``: what a worker runs for a point: simulate, ingest, learn, in-process, through
  the content-addressed cache;
- ``engine``: the Dask side: the cluster (local, an address, a scheduler file, TLS), the
  tasks with their retries, the results as they come;
- ``records``: the sweep's own output folder (per-point results, ``sweep.json``).

Layering: the sweep runs the stages; no stage imports it, and only ``engine`` and
``points`` import Dask.
"""
