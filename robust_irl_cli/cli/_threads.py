"""One BLAS thread per rirl process unless the user sets it (imported before numpy is).

rirl's arrays are small, and OpenBLAS's threads spin on them rather than help
(``benchmarks/bench_blas_threads.py`` times whole commands both ways, wall and user CPU).
The setting must be made before numpy loads; worker processes (``--jobs``, Dask's local
workers) inherit it.
"""

import os

for _name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
