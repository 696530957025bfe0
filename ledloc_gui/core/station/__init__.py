"""What the station does all day: positioning, calibration flow, error analysis, drift watch.

It sees devices only through the Camera and Stage interfaces, so it runs the same on the
simulated station and on hardware.
"""
