"""The fenced code blocks of README.md and docs/*.md, and which of them are commands to run.

A *command block* is a fenced block (no info string, or ``sh``) whose first line
that is not a comment starts with a command: an installed script of
pyproject.toml, ``python tools/``, ``python3 -m venv`` or ``cat >`` (a file the
next lines use). A ``python`` block is a Python example. An ``output`` block is
what the command block right before it prints: every line of it must appear in
what that block's commands print (stdout and stderr), except lines that start
with ``...`` (status lines, printed when the terminal happens to be sampled).
"""

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
COMMAND_START = re.compile(r"^(?:\.venv/bin/)?(?:" + "|".join(map(re.escape, SCRIPTS)) +
                           r")\b|^python tools/|^python3 -m venv |^cat > ")


@dataclass(frozen=True)
class Block:
    path: Path           # the markdown file
    line: int            # line number of the opening fence
    info: str            # the fence's info string ("" for none)
    lines: tuple         # the block's lines, fences excluded
    output: tuple = ()   # the lines of the ``output`` block that follows, if any

    @property
    def where(self):
        return f"{self.path.relative_to(ROOT)}:{self.line}"

    @property
    def text(self):
        return "\n".join(self.lines) + "\n"

    @property
    def is_command(self):
        if self.info not in ("", "sh"):
            return False
        first = next((line.strip() for line in self.lines if line.strip() and not line.lstrip().startswith("#")), "")
        return bool(COMMAND_START.match(first))


def fenced_blocks(path):
    """Every fenced block of ``path`` in order, each command block with the ``output`` block after it."""
    blocks, current = [], None
    for number, raw in enumerate(path.read_text().splitlines(), start=1):
        if raw.startswith("```"):
            if current is None:
                current = (number, raw[3:].strip(), [])
            else:
                blocks.append(Block(path, current[0], current[1], tuple(current[2])))
                current = None
        elif current is not None:
            current[2].append(raw)
    if current is not None:
        raise ValueError(f"{path}:{current[0]}: a code block is never closed")
    joined = []
    for block in blocks:
        if block.info == "output":
            if not joined or not joined[-1].is_command or joined[-1].output:
                raise ValueError(f"{block.where}: an output block must follow a command block")
            joined[-1] = Block(joined[-1].path, joined[-1].line, joined[-1].info, joined[-1].lines, block.lines)
        else:
            joined.append(block)
    return joined


def prose(path):
    """The text of ``path`` with every fenced block's lines (fences included) blanked: line numbers kept."""
    kept, inside = [], False
    for raw in path.read_text().splitlines():
        if raw.startswith("```"):
            inside = not inside
            kept.append("")
        else:
            kept.append("" if inside else raw)
    return "\n".join(kept)


def all_blocks():
    return [block for path in DOCS for block in fenced_blocks(path)]
