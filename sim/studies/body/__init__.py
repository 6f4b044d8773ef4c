"""The body identified: the robot held up by its wheels, its body swinging below the axle (swings.py)."""
