"""The simulator: quadrotor truth dynamics and sensors.  Only sim/ and eval/ import sim/."""
