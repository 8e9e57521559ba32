"""One BLAS thread per rirl process unless the user sets it (imported before numpy is).

rirl's arrays are small, and OpenBLAS's threads spin on them: scipy's L-BFGS-B took 54 ms a
2-D minimise with threaded BLAS on this project's 2-core machine, 1 ms without
(``benchmarks/bench_blas_threads.py`` times whole commands both ways). The setting must be
made before numpy loads; worker processes (``--jobs``, Dask's local workers) inherit it.
"""

import os

for _name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
