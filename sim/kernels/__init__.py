"""The compiled kernels that run many robots or a whole run at once: the PID batch, the balancing Monte
Carlo (one robot at a time and in blocks of lanes), and the replays of recorded runs on the physics."""
