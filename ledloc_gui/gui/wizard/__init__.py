"""The guided recalibration after a wafer swap."""

from .wizard import PAGES, CalibrationWizard

__all__ = ["CalibrationWizard", "PAGES"]
