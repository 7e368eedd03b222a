"""The dlo services: vision, estimator, controller, robot_io, recorder, and the bus layer they share."""
