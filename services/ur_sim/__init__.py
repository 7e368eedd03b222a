"""A stand-in for a UR controller that the unmodified ur-rtde library drives: `dlo ur-sim --host 127.0.0.2`.

kinematics.py (UR5/UR5e forward and inverse kinematics), arm.py (the arm model: speedL at the controller
rate, limits, stops, the status RTDE reports), rtde.py (RTDE package formats), script.py (the register
handshake of ur-rtde's control script), server.py (dashboard 29999, scripts 30002/30003, RTDE 30004 and the
stand-in's own fault port), cli.py (`dlo ur-sim`).
"""
