"""The CLI runs with one BLAS thread unless the user chose otherwise (cli/_threads.py), set
before numpy loads so that it takes effect."""

import subprocess
import sys

import pytest

PROBE = ("import sys, os; import robust_irl_cli.cli; "
         "print(os.environ.get('OPENBLAS_NUM_THREADS'), 'numpy' in sys.modules)")
BEFORE = "import sys, robust_irl_cli; print('numpy' in sys.modules)"


def _run(code, env):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, check=True).stdout.split()


@pytest.mark.parametrize("user, expected", [(None, "1"), ("2", "2")])
def test_one_thread_unless_the_user_sets_it(monkeypatch, user, expected):
    import os

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if user is not None:
        env["OPENBLAS_NUM_THREADS"] = user
    assert _run(PROBE, env)[0] == expected
    assert _run(BEFORE, env) == ["False"]  # the package itself does not load numpy first
