"""The dashboard's static files, shipped in the wheel beside the service, with its chart library (uPlot,
vendored in vendor/uplot/: the npm package's built file and licence, byte for byte, tests/test_packaging.py)."""
from pathlib import Path

DIR = Path(__file__).resolve().parent
