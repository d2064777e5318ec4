"""The real-time loop: simulated clock, rate scheduler, latency model, mission wiring."""
