import os
from pathlib import Path

# tests name configs/ and data/ relative to the repository root
os.chdir(Path(__file__).resolve().parent.parent)

os.environ.setdefault("COLUMNS", "200")
os.environ.setdefault("TERM", "dumb")
