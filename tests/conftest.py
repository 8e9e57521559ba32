import os

from paths import ROOT

# Tests build every path from tests/paths.py (ROOT, CONFIGS, DATA, ...), never from the working
# directory, and run rirl as paths.RIRL (this interpreter), never the `rirl` on PATH.

os.environ.setdefault("COLUMNS", "200")
os.environ.setdefault("TERM", "dumb")

try:
    from hypothesis.configuration import set_hypothesis_home_dir
except ImportError:  # hypothesis is optional: its tests skip
    pass
else:
    # its example database lives in the repository, not in the directory pytest started in
    set_hypothesis_home_dir(ROOT / ".hypothesis")
