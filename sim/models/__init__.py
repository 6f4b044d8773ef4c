"""The models a design is made on: the paper's chain (full Lagrange model, decoupled, reduced, linearized),
the motor-driven nxt model linearized, and their discretizations (zero-order hold, with a link delay)."""
