"""Files: flight logs, trajectories (TUM), maps."""
