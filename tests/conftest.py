"""Test session settings: headless plotting (the "human" render mode falls back to Agg)."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
