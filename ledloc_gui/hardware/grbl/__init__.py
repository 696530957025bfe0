"""GRBL 1.1 / grblHAL motion controller over serial: reply parsing, the link, the Stage driver."""

from .driver import GrblStage  # noqa: F401
