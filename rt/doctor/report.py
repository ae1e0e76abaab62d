"""One line of rt-doctor's report, and the report printed as text or JSON."""

from dataclasses import dataclass, field

OK, WARN, FAIL = "OK", "WARN", "FAIL"
RANK = {OK: 0, WARN: 1, FAIL: 2}


@dataclass(frozen=True)
class Finding:
    """``check``: a short name (``kernel``, ``isolation``, ...); ``status``: OK, WARN or FAIL; ``finding``:
    what was found, one sentence; ``fix``: what to change ("" when OK); ``data``: the values read (JSON)."""

    check: str
    status: str
    finding: str
    fix: str = ""
    data: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.status not in RANK:
            raise ValueError(f"Finding status must be one of {sorted(RANK)}, got {self.status!r}")

    def as_dict(self):
        return {"check": self.check, "status": self.status, "finding": self.finding, "fix": self.fix,
                "data": self.data}


def worst(findings):
    """The worst status among ``findings`` (OK for none)."""
    return max((f.status for f in findings), key=RANK.__getitem__, default=OK)


def text(findings, heading):
    """The report as lines: the heading, one line per finding (status, check, finding), its fix indented
    below, and a closing count."""
    lines = [heading]
    for f in findings:
        lines.append(f"{f.status:<5} {f.check:<15} {f.finding}")
        if f.fix:
            lines.append(f"{'':<22}fix: {f.fix}")
    counts = {status: sum(1 for f in findings if f.status == status) for status in (WARN, FAIL)}
    verdict = {OK: "ready", WARN: "the loop runs; the WARN lines cost latency or robustness",
               FAIL: "not ready: fix the FAIL lines first"}[worst(findings)]
    lines.append(f"{counts[WARN]} WARN, {counts[FAIL]} FAIL: {verdict} (docs/deployment.md explains each check)")
    return "\n".join(lines) + "\n"
