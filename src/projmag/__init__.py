"""projmag: reproduction of Yin, Guan & Liu (2021), projectile magnetometer calibration."""

__version__ = "0.1.0"
