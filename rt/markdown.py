"""Replace a marked section of a markdown file (BENCHMARKS.md), or append it under a heading."""

import re
from pathlib import Path


def write_section(path, begin, end, text, heading):
    """Put ``text`` between the markers ``begin`` and ``end`` into the file at ``path`` (replacing what was
    between them, or as a new section under ``heading``). The markers are written here, so text printed on
    a terminal carries none."""
    path = Path(path)
    text = f"{begin}\n{text}\n{end}"
    old = path.read_text() if path.exists() else "# Benchmarks\n"
    if begin in old:
        if end not in old.split(begin, 1)[1]:
            raise ValueError(f"{path}: {begin} without {end} after it: the section's end was edited away")
        new = re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: text, old, flags=re.S)
    else:
        new = old.rstrip("\n") + f"\n\n## {heading}\n\n" + text + "\n"
    path.write_text(new)
