"""hoverfly: laser + IMU autonomy for quadrotors indoors (after Bachrach, He and Roy)."""

__version__ = "0.1.0"
