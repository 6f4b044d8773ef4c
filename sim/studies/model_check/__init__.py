"""The model beside the robot: a free-running copy of the loop, the picture the dashboard draws (shadow.py), and
how much of a run the model cannot explain, against what an exact one leaves (trust.py)."""
