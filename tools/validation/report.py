"""Validation rows, the printed table and the JSON file."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path


@dataclass
class Row:
    """One checked number: the seed's value, ours, and how close they must be (absolute)."""

    scenario: str
    quantity: str
    seed: float
    sim: float
    tolerance: float

    @property
    def report_only(self) -> bool:
        """A figure we report next to the seed's (tolerance ∞), not a check."""
        return math.isinf(self.tolerance)

    @property
    def passed(self) -> bool:
        if self.report_only:
            return True
        return bool(math.isfinite(self.sim) and abs(self.sim - self.seed) <= self.tolerance)

    def as_dict(self) -> dict:
        d = {k: (float(v) if k in ("seed", "sim", "tolerance") else v) for k, v in asdict(self).items()}
        d["tolerance"] = None if self.report_only else d["tolerance"]  # JSON has no ∞: null means "reported"
        d["pass"] = self.passed
        return d


@dataclass
class Trace:
    """Time series of one scenario, for its plot."""

    scenario: str
    title: str
    time_s: list[float]
    series: dict[str, list[float]] = field(default_factory=dict)
    ylabel: str = ""


def format_table(rows: list[Row]) -> str:
    headers = ("scenario", "quantity", "seed", "sim", "tolerance", "pass")
    cells = [(r.scenario, r.quantity, f"{r.seed:.6g}", f"{r.sim:.6g}",
              "report" if r.report_only else f"±{r.tolerance:.3g}",
              "-" if r.report_only else "PASS" if r.passed else "FAIL") for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(headers)]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.ljust(w) for c, w in zip(cell, widths)) for cell in cells]
    checked = [r for r in rows if not r.report_only]
    passed = sum(r.passed for r in checked)
    out.append(f"{passed}/{len(checked)} rows pass ({len(rows) - len(checked)} reported only)")
    return "\n".join(out)


def write_json(rows: list[Row], path: Path) -> None:
    path.write_text(json.dumps([r.as_dict() for r in rows], indent=2))


def write_plots(traces: list[Trace], directory: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for tr in traces:
        fig, ax = plt.subplots(figsize=(7, 4))
        for label, values in tr.series.items():
            ax.plot(tr.time_s, values, label=label)
        ax.set_title(tr.title)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(tr.ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = directory / f"{tr.scenario}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths
