"""The simulator: quadrotor truth dynamics and sensors.  runtime/ never imports it; hoverfly.harness wires the two."""
