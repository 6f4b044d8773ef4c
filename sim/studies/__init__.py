"""What is asked of a design and a robot, run on the floors below: simulations, the robustness estimate and
the auto-tuner, the identification fits, the limit cycle, the shadow, response metrics, the warm-up."""
