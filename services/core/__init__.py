"""The functional core: pure pieces more than one service, the harness and the replay use (geometry, speed
bounds, the rig's limits, the pose servo). Imports no bus, no CLI and no service."""
