"""The dlo services: vision, estimator, controller, robot_io, recorder, and the bus layer they share."""

from services.kernels import pin_kernels

pin_kernels()  # before anything here loads numpy or torch (services/kernels.py says why)
