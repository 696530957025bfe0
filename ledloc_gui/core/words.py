"""Words for counts in messages."""


def plural(n: int, word: str) -> str:
    """'1 frame', '3 frames'."""
    return f"{n} {word}" + ("" if n == 1 else "s")
