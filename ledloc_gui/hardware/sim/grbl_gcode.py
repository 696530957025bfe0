"""G-code block parsing for the simulated GRBL controller (the documented subset only).

Supported: G0 G1 G4 G17 G20 G21 G53 G54 G90 G91 G94, words X Y Z F P N. Anything else is
answered with the error code GRBL documents for it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

LINE_MAX = 80          # GRBL's line buffer: longer lines get error:11
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)")
_COMMENT = re.compile(r"\([^)]*\)")

# modal group of each supported G code; group 0 is non-modal
_GROUPS = {0: "motion", 1: "motion", 4: "nonmodal", 53: "nonmodal", 17: "plane", 20: "units",
           21: "units", 54: "wcs", 90: "distance", 91: "distance", 94: "feedmode"}
_JOG_G = {20, 21, 53, 90, 91}
_WORDS = set("XYZFPN")
_GRBL_LETTERS = set("GMXYZFPNIJKRSTL")


class GcodeError(Exception):
    def __init__(self, code: int):
        super().__init__(f"error:{code}")
        self.code = code


@dataclass
class Block:
    g: set[int] = field(default_factory=set)
    words: dict[str, float] = field(default_factory=dict)

    def group(self, name: str) -> int | None:
        for g in self.g:
            if _GROUPS[g] == name:
                return g
        return None

    @property
    def axes(self) -> dict[str, float]:
        return {k: v for k, v in self.words.items() if k in "XYZ"}


def clean(line: str) -> str:
    """GRBL's pre-parser: comments and spaces removed, letters upper-cased."""
    line = line.split(";", 1)[0]
    line = _COMMENT.sub("", line)
    return "".join(line.split()).upper()


def parse_block(text: str, jog: bool = False) -> Block:
    """Parse a cleaned block; raise GcodeError with GRBL's code for what is wrong."""
    b = Block()
    i, n = 0, len(text)
    while i < n:
        letter = text[i]
        if not letter.isalpha():
            raise GcodeError(1)
        m = _NUMBER.match(text, i + 1)
        if not m:
            raise GcodeError(2)
        value = float(m.group())
        i = m.end()
        if not math.isfinite(value):
            raise GcodeError(2)
        if letter == "G":
            code = int(value)
            if value != code or code not in _GROUPS or (jog and code not in _JOG_G):
                raise GcodeError(16 if jog else 20)
            if code in b.g:
                raise GcodeError(25)
            if b.group(_GROUPS[code]) is not None:
                raise GcodeError(21)
            b.g.add(code)
        elif letter in _WORDS and not (jog and letter == "P"):
            if letter in b.words:
                raise GcodeError(25)
            b.words[letter] = value
        elif jog:
            raise GcodeError(16)
        elif letter in _GRBL_LETTERS:
            raise GcodeError(20)   # a word GRBL knows that this table does not support
        else:
            raise GcodeError(20)
    if "N" in b.words and not (0 <= b.words["N"] <= 9_999_999 and b.words["N"] == int(b.words["N"])):
        raise GcodeError(27)
    if "F" in b.words and b.words["F"] < 0:
        raise GcodeError(4)
    if 4 in b.g:
        if "P" not in b.words:
            raise GcodeError(28)
        if b.words["P"] < 0:
            raise GcodeError(4)
        if b.axes:
            raise GcodeError(31)
    elif "P" in b.words:
        raise GcodeError(36)
    if jog:
        if not b.axes:
            raise GcodeError(26)
        if "F" not in b.words or b.words["F"] <= 0:
            raise GcodeError(22)
    return b
