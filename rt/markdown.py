"""Replace a marked section of a markdown file (BENCHMARKS.md), or append it under a heading."""

import re
from pathlib import Path


def write_section(path, begin, end, text, heading):
    """Put ``text`` (which starts with ``begin`` and ends with ``end``) into the file at ``path``."""
    path = Path(path)
    old = path.read_text() if path.exists() else "# Benchmarks\n"
    if begin in old:
        new = re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: text, old, flags=re.S)
    else:
        new = old.rstrip("\n") + f"\n\n## {heading}\n\n" + text + "\n"
    path.write_text(new)
