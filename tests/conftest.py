import os

from paths import ROOT

# Tests build every path from tests/paths.py (ROOT, CONFIGS, DATA, ...), never from the working
# directory, and run rirl as paths.RIRL (this interpreter), never the `rirl` on PATH.

os.environ.setdefault("COLUMNS", "200")
os.environ.setdefault("TERM", "dumb")

try:
    from hypothesis import settings
    from hypothesis.configuration import set_hypothesis_home_dir
except ImportError:  # hypothesis is optional: its tests skip
    pass
else:
    # its example database lives in the repository, not in the directory pytest started in
    set_hypothesis_home_dir(ROOT / ".hypothesis")
    # the same examples on every run and machine: a clean clone's CI draws what a
    # developer's run drew (a float32 overflow once showed up in CI alone)
    settings.register_profile("rirl", derandomize=True)
    settings.load_profile("rirl")
