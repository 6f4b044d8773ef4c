"""The dashboard's static files, shipped in the wheel beside the service (and its chart library, uPlot, from npm)."""
from pathlib import Path

DIR = Path(__file__).resolve().parent
CHART_LIBRARY = DIR / "node_modules" / "uplot" / "dist" / "uPlot.iife.min.js"
