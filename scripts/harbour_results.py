"""The held-out tests of docs/harbour-wide.md: one row per shipped pose test (docs/results/harbour/tests/*.json,
each the JSON of ``berth eval RUN --starts 200`` or ``berth nmpc --starts 200``), written between the
page's harbour-table markers.

    python scripts/harbour_results.py            # rewrites the table of docs/harbour-wide.md
    python scripts/harbour_results.py --check    # exit 1 if the page's table differs
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fmu.files import atomic_write  # noqa: E402

TESTS = ROOT / "docs" / "results" / "harbour" / "tests"
PAGE = ROOT / "docs" / "harbour-wide.md"
BEGIN, END = "<!-- harbour-table -->", "<!-- /harbour-table -->"
ORDER = ("specialist", "learned", "known", "greybox", "nmpc")  # the rows' order by file-name prefix


def row(name: str, d: dict) -> str:
    low, high = d["success_interval_95"]
    wins = round(d["success_rate"] * d["poses"])
    failures = {k: v for k, v in d["reasons"].items() if k != "success" and v}
    reasons = ", ".join(f"{k} {v}" for k, v in sorted(failures.items(), key=lambda kv: -kv[1])) or "-"
    compute = f"{d['solve_ms_median'] * 1e3:,.0f}" if "solve_ms_median" in d else "3.5 (the exported FMU)"
    episodes = d.get("trained_episodes", "-")
    return (f"| {name} | {episodes} | {wins}/{d['poses']} ({100 * d['success_rate']:.0f} %) "
            f"| {100 * low:.0f}-{100 * high:.0f} % | {d['berthed_rate'] * d['poses']:.0f} "
            f"| {d['median_final_position_error']:.3f} | {d['max_yaw_rate_deg_s']:.2f} | {reasons} | {compute} |")


def table() -> str:
    labels = {"specialist": "SGAC, the shipped case-1 specialist (trained from case 1 only)",
              "learned": "SGAC from the region, learned f_hat", "known": "SGAC from the region, the vessel's own model",
              "greybox": "SGAC from the region, grey-box model", "nmpc": "NMPC (CasADi/IPOPT, known model)"}
    files = sorted(TESTS.glob("*.json"), key=lambda p: (ORDER.index(p.stem.split("-")[0]), p.stem))
    lines = ["| controller | episodes | success | 95 % interval | berthed | median final position error (m) "
             "| max yaw rate (deg/s) | failures | compute per step (us) |", "|---|---|---|---|---|---|---|---|---|"]
    for path in files:
        kind = path.stem.split("-")[0]
        seed = path.stem.rsplit("-seed", 1)[-1] if "-seed" in path.stem else None
        name = labels[kind] + (f", seed {seed}" if seed else "")
        lines.append(row(name, json.loads(path.read_text())))
    return "\n".join(lines)


def main() -> int:
    text = PAGE.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new = f"{head}{BEGIN}\n{table()}\n{END}{tail}"
    if "--check" in sys.argv[1:]:  # exit 1 if the page's table is not what the shipped tests give
        return 0 if new == text else 1
    atomic_write(PAGE, new)
    print(table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
