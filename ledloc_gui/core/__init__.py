"""Pure computation: detection, calibration, positioning, analysis. Never imports Qt."""
