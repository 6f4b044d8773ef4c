"""The robot's physics: its parameters and profile, the equations of body, wheels and drivetrain (play, dry
friction, battery), the NXT's sensor and actuator chain, and the plants built of them (no controller here)."""
