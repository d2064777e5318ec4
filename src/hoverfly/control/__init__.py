"""Control: the paper's linear model (eq. 1-2), system identification, LQR and position control."""
