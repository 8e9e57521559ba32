import os

os.environ.setdefault("COLUMNS", "200")
os.environ.setdefault("TERM", "dumb")
