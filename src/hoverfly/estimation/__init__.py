"""State estimation: the EKF fusing scan matching with the IMU, and its state history for late corrections."""
