"""Would a compiled kernel speed up the E-step's factors ``D = T exp(log e - m)``?

The E-step spends its elementwise time on that fill, over ``(W, nnz)`` per epoch
(``inference.kernels``). This times, on one machine in one run (best of 5):

* numpy's ``exp`` alone, per element;
* numpy's fill as the kernels do it: subtract, exp, multiply, three passes, per entry;
* numba's ``exp`` in a compiled loop (scalar unless numba finds Intel's SVML), if numba
  is installed; and whether SVML is in use;
* numba's fused fill with an exponential written out in arithmetic that a compiler can
  vectorise without SVML (Cody-Waite reduction by ln 2, a degree-13 polynomial, the power
  of two by ``np.ldexp``), per entry, and its largest error in ulps against numpy's;
* numexpr's fused ``exp(a - m) * t`` with 1 and 2 threads, if numexpr is installed.

Neither numba nor numexpr is a dependency of rirl; install them beside it to run the
comparison (``pip install numba numexpr``).

    python benchmarks/bench_exp.py [--windows 8] [--entries 120000] [--epochs 50]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def best(fn, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--windows", type=int, default=8)
    ap.add_argument("--entries", type=int, default=120_000)
    ap.add_argument("--epochs", type=int, default=50)
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python "
          f"{platform.python_version()}, numpy {np.__version__}, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    rng = np.random.default_rng(0)
    w, nnz, length = args.windows, args.entries, args.epochs
    le = rng.normal(size=(w, length, nnz))
    shift = rng.normal(size=(w, length))
    t = rng.random(nnz)
    out = np.empty((w, nnz))
    flat = le.reshape(-1)[: 10_000_000].copy()
    flat_out = np.empty_like(flat)
    per_entry = w * nnz * length

    seconds = best(lambda: np.exp(flat, out=flat_out))
    print(f"numpy exp: {seconds / flat.size * 1e9:.2f} ns per element")

    def numpy_fill():
        for i in range(length):
            np.subtract(le[:, i], shift[:, i, None], out=out)
            np.exp(out, out=out)
            np.multiply(out, t, out=out)
    print(f"numpy fill (subtract, exp, multiply): {best(numpy_fill) / per_entry * 1e9:.2f} ns "
          "per entry")
    _numba(flat, flat_out)
    _numba_polynomial(le, shift, t, out, per_entry, numpy_fill)
    _numexpr(le, shift, t, out, per_entry)


def _numba(flat: np.ndarray, flat_out: np.ndarray) -> None:
    try:
        import numba
    except ImportError:
        print("numba: not installed")
        return

    @numba.njit(fastmath=True)
    def loop_exp(x, y):
        for i in range(x.size):
            y[i] = np.exp(x[i])

    loop_exp(flat[:10], flat_out[:10])  # compile
    seconds = best(lambda: loop_exp(flat, flat_out))
    print(f"numba {numba.__version__} exp loop: {seconds / flat.size * 1e9:.2f} ns per element "
          f"(SVML in use: {bool(getattr(numba.config, 'USING_SVML', False))})")


LOG2E, LN2_HI, LN2_LO = 1.4426950408889634, 6.93147180369123816490e-01, 1.90821492927058770002e-10


def _numba_polynomial(le, shift, t, out, per_entry: int, numpy_fill) -> None:
    try:
        import numba
    except ImportError:
        return
    import math

    c = tuple(1.0 / math.factorial(n) for n in range(14))

    @numba.njit(fastmath={"contract"}, boundscheck=False, error_model="numpy")
    def mantissa(x, m, t, p_out, k_out):  # p_out = t exp(r), k_out = k: exp(x - m) = 2^k e^r
        for j in range(x.size):
            y = max(x[j] - m, -708.0)
            k = math.floor(y * LOG2E + 0.5)
            r = (y - k * LN2_HI) - k * LN2_LO
            p = c[13]
            for n in range(12, -1, -1):
                p = p * r + c[n]
            p_out[j] = p * t[j]
            k_out[j] = k

    powers = np.empty(out.shape)

    def fill():
        for i in range(le.shape[1]):
            for w in range(le.shape[0]):
                mantissa(le[w, i], shift[w, i], t, out[w], powers[w])
            np.ldexp(out, powers.astype(np.int32), out=out)

    fill()  # compile
    seconds = best(fill)
    got = out.copy()
    numpy_fill()
    ulps = float(np.max(np.abs(got - out) / np.spacing(out)))
    asm = "".join(mantissa.inspect_asm().values())
    print(f"numba {numba.__version__} fused fill, polynomial exp: {seconds / per_entry * 1e9:.2f} "
          f"ns per entry, at most {ulps:.0f} ulps from numpy's; its loop's code uses "
          f"{asm.count('%ymm')} ymm (AVX2) and {asm.count('%zmm')} zmm (AVX-512) operands")


def _numexpr(le, shift, t, out, per_entry: int) -> None:
    try:
        import numexpr
    except ImportError:
        print("numexpr: not installed")
        return
    for threads in (1, 2):
        numexpr.set_num_threads(threads)

        def fused():
            for i in range(le.shape[1]):
                numexpr.evaluate("exp(a - m) * t", out=out,
                                 local_dict={"a": le[:, i], "m": shift[:, i, None], "t": t})
        print(f"numexpr {numexpr.__version__} fused, {threads} thread(s): "
              f"{best(fused) / per_entry * 1e9:.2f} ns per entry")


if __name__ == "__main__":
    main()
