"""The paper's settings, each defined once: the loop runs at 10 Hz (one control step of 0.1 s), a goal
succeeds when its task error ends under 5 cm, and it has 30 s. Every default that means one of these (the
controller's period, a command's duration, a twin step, a sample's Δt; a goal's tolerance and budget) is
the constant here."""

CONTROL_PERIOD_S = 0.1
TOLERANCE_M = 0.05
TIME_BUDGET_S = 30.0
