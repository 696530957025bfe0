"""Words for counts and lists in messages."""


def plural(n: int, word: str) -> str:
    """'1 frame', '3 frames'."""
    return f"{n} {word}" + ("" if n == 1 else "s")


def listing(items) -> str:
    """'a', 'a and b', 'a, b and c'."""
    items = [str(i) for i in items]
    return " and ".join(items) if len(items) < 3 else ", ".join(items[:-1]) + " and " + items[-1]


def sentence(text) -> str:
    """text (or an exception's words) as one sentence: stripped, with its first letter capital
    and a full stop at the end, once."""
    t = str(text).strip()
    if not t:
        return ""
    t = t[:1].upper() + t[1:]
    return t if t.endswith((".", "!", "?")) else t + "."
