"""ledloc: station software of an LED-chip visual localization system."""

__version__ = "0.1.0"
