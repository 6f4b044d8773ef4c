"""The control laws and their design: the compiled laws (eq. (68), the PID, the balancing law), the PID's
pole placement, the balancing design and its gearbox part (balance/), the step objects over the laws, and
driving."""
