"""The control period, once: the paper's loop runs at 10 Hz, one control step of 0.1 s. Every default that
means "one control step" (the controller's period, a command's duration, a twin step, a collected
sample's Δt) is this."""

CONTROL_PERIOD_S = 0.1
