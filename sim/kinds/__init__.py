"""The controller kinds the service holds: the one interface every kind implements (control_law), the
paper's PID and the balancing controller behind it, and the registry of which kinds exist."""
